"""Structure studies: the gradient of the predicted error with respect to the design dimensions
against central differences, a vmapped design map, and the constrained optax optimisation."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcal
from jaxcal import design

from conftest import run_cli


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
    assert not result.plan_moved and np.array_equal(np.asarray(result.tasks), np.asarray(tasks))

    # Jointly: the plan moves with the dimensions, stays on the output range, and every pose is
    # reached inside the stroke of the optimised geometry.
    joint = design.optimise_structure(problem, tasks, steps=8, move_plan=True)
    assert joint.plan_moved and joint.tasks.shape == tasks.shape
    lower, upper = (np.asarray(b) for b in robot.output_range_bounds)
    moved = np.asarray(joint.tasks)
    assert np.all((moved >= lower) & (moved <= upper)) and not np.allclose(moved, np.asarray(tasks))
    np.testing.assert_allclose(joint.history[0], result.nominal_loss, rtol=1e-12)  # the same start
    assert float(joint.optimised_loss) < float(joint.nominal_loss)
    assert float(joint.optimised_condition) <= float(joint.condition_bound)
    built = design.with_dimensions(robot, joint.names, joint.optimised)
    ik = jaxcal.inverse_kinematics(built, built.nominal_parameters(), joint.tasks)
    assert np.all(np.asarray(ik.converged & ik.within_stroke))


def test_optimise_structure_refuses_bad_arguments_by_name():
    robot = jaxcal.get_model("3prs")
    problem = design.design_problem(robot, dof=5, points_per_axis=3)
    tasks = np.zeros((10, 3))
    for kwargs, message in (({"move_plan": "yes"}, "move_plan must be True or False"),
                            ({"steps": -1}, r"steps must be a whole number in \[0, 100000\]"),
                            ({"steps": 10**6}, r"steps must be a whole number in \[0, 100000\]"),
                            ({"learning_rate": 0.0}, "learning_rate must be a positive number")):
        with pytest.raises(jaxcal.JaxcalInputError, match=message):
            design.optimise_structure(problem, tasks, **kwargs)
    with pytest.raises(jaxcal.JaxcalInputError, match=r"tasks must have shape \(N, 3\), got \(10, 2\)"):
        design.optimise_structure(problem, np.zeros((10, 2)))
    with pytest.raises(jaxcal.JaxcalInputError, match=r"pose 1 of the plan \(10 in all\) is not reached"):
        design.optimise_structure(problem, tasks, move_plan=True)  # z = 0: far above the platform's reach


def test_the_hexapods_design_dimensions_are_differentiable():
    # Its nominal geometry is a JAX function of the dimensions (base and platform radii, the
    # pairs' angles in deg): forward-mode derivatives of every nominal parameter agree with
    # central differences.
    robot = jaxcal.get_model("hexapod")
    names = design.design_dimensions(robot)
    values = np.array([getattr(robot, n) for n in names], dtype=np.float64)

    def flat(v):
        return jaxcal.internal.flatten_parameters(design.with_dimensions(robot, names, v).nominal_parameters())[0]

    derivative = np.asarray(jax.jacfwd(flat)(jnp.asarray(values)))
    for i in range(len(names)):
        step = np.zeros_like(values)
        step[i] = 1e-6 * max(abs(values[i]), 1.0)
        central = (np.asarray(flat(values + step)) - np.asarray(flat(values - step))) / (2 * step[i])
        np.testing.assert_allclose(derivative[:, i], central, rtol=1e-6, atol=1e-9)
    assert np.any(derivative != 0.0, axis=0).all()


def test_design_structure_command_moves_the_plan_with_the_dimensions(capsys):
    # The API test's shapes (3-PRS, 5-DOF, 27 targets, 10 poses, 8 steps): the same programs.
    code, out, err = run_cli(capsys, "design", "structure", "--model", "3prs", "--dof", 5, "--poses", 10,
                             "--plan-steps", 0, "--steps", 8, "--points-per-axis", 3, "--jointly", "--json")
    assert code == 0, err
    payload = json.loads(out)
    assert payload["jointly"] is True and payload["targets"] == 27
    assert payload["units"] == ["m", "m", "m", "rad"]
    assert max(payload["relative_error"]) < 1e-5
    assert np.asarray(payload["plan"]).shape == (10, 3)
    assert payload["optimised_predicted_mean_position_error_m"] < payload["predicted_mean_position_error_m"]


def test_every_design_dimension_has_a_unit():
    for model, names in design.DESIGN_DIMENSIONS.items():
        robot = jaxcal.get_model(model)
        for name in names:
            assert design.DIMENSION_UNITS[name] in ("m", "rad", "deg"), (model, name)
            assert hasattr(robot, name)
    assert [design.DIMENSION_UNITS[n] for n in design.DESIGN_DIMENSIONS["hexapod"]] == ["m", "m", "deg", "deg"]
