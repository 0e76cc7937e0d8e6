"""Structure studies: the gradient of the predicted error with respect to the design dimensions
against central differences, a vmapped design map, and the constrained optax optimisation."""

import jax
import jax.numpy as jnp
import numpy as np

import jaxcal
from jaxcal import design


def test_structure_gradient_map_and_optimisation():
    robot = jaxcal.get_model("3prs")
    problem = design.design_problem(robot, dof=5, points_per_axis=3)
    tasks = jaxcal.sample_tasks(robot, jax.random.PRNGKey(2), 10)
    gradient = design.structure_gradient(problem, tasks)
    assert gradient.names == ("base_radius", "platform_radius", "link_length", "rail_spacing")
    assert np.all(np.asarray(gradient.relative_error) < 1e-5), gradient.relative_error
    assert np.all(np.abs(np.asarray(gradient.gradient)) > 0)
    first, second = np.linspace(0.22, 0.28, 3), np.linspace(0.13, 0.17, 2)
    grid = design.design_map(problem, tasks, ("base_radius", "platform_radius"), first, second)
    assert grid.loss.shape == (3, 2) and np.all(np.asarray(grid.reached))
    np.testing.assert_allclose(
        grid.loss[1, 0], design.structure_loss(problem, tasks, gradient.names, np.array([0.25, 0.13, 0.40, robot.rail_spacing])),
        rtol=1e-10)
    result = design.optimise_structure(problem, tasks, steps=8)
    assert float(result.optimised_loss) < float(result.nominal_loss)
    assert float(result.optimised_condition) <= float(result.condition_bound)


def test_the_hexapods_design_dimensions_are_differentiable():
    # Its nominal geometry is a JAX function of the dimensions (base and platform radii, the
    # pairs' angles in deg): forward-mode derivatives of every nominal parameter agree with
    # central differences.
    robot = jaxcal.get_model("hexapod")
    names = design.design_dimensions(robot)
    values = np.array([getattr(robot, n) for n in names], dtype=np.float64)

    def flat(v):
        return jaxcal.flatten_parameters(design.with_dimensions(robot, names, v).nominal_parameters())[0]

    derivative = np.asarray(jax.jacfwd(flat)(jnp.asarray(values)))
    for i in range(len(names)):
        step = np.zeros_like(values)
        step[i] = 1e-6 * max(abs(values[i]), 1.0)
        central = (np.asarray(flat(values + step)) - np.asarray(flat(values - step))) / (2 * step[i])
        np.testing.assert_allclose(derivative[:, i], central, rtol=1e-6, atol=1e-9)
    assert np.any(derivative != 0.0, axis=0).all()
