"""Structure studies: the gradient of the predicted error with respect to the design dimensions
against central differences, a vmapped design map, and the constrained optax optimisation."""

import jax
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
