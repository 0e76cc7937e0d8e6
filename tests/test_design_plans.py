"""Plan optimisation (projected Adam from the exchange plan and K random plans, in one call) and
the discrete baseline (greedy + exchange from a candidate grid): better than random plans, never
worse than the exchange plan, never infeasible."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcal
from jaxcal import design


@pytest.fixture(scope="module")
def problem():
    return design.design_problem(jaxcal.get_model("3prs"), dof=5, points_per_axis=3)


def _feasible(robot, tasks):
    ik = jaxcal.inverse_kinematics(robot, robot.nominal_parameters(), tasks)
    return bool(jnp.all(jaxcal.internal.within_output_range(robot, tasks) & ik.converged & ik.within_stroke))


@pytest.mark.parametrize("criterion", ["o1", "error"])
def test_optimised_plan_beats_random_plans(problem, criterion):
    robot = problem.manipulator
    result = design.optimise_plan(problem, 8, criterion, steps=25, starts=3, key=jax.random.PRNGKey(1))
    # The exchange plan and the three random ones.
    assert result.start_tasks.shape == (4, 8, 3) and result.plans.shape == (4, 8, 3)
    assert result.history.shape == (26, 4) and np.all(np.isfinite(result.history))
    np.testing.assert_array_equal(result.start_tasks[0], design.exchange_plan(problem, 8, criterion).tasks)
    sign = 1.0 if result.higher_is_better else -1.0
    assert sign * float(result.value) > sign * float(result.random_best)
    assert sign * float(result.value) >= sign * float(result.exchange_value) * (1 - 1e-12 * sign)
    # Every start improved on itself, and the reported value is the plan's.
    assert np.all(sign * np.asarray(result.values) >= sign * np.asarray(result.start_values) - 1e-12)
    np.testing.assert_allclose(result.value, design.plan_criterion(problem, criterion, result.tasks), rtol=1e-10)
    for plan in result.plans:
        assert _feasible(robot, plan)
    ik = jaxcal.inverse_kinematics(robot, robot.nominal_parameters(), result.tasks)
    np.testing.assert_allclose(result.actuators, ik.actuators, atol=1e-12)


def test_projected_steps_keep_poses_on_the_limits(problem):
    # The exchange plan of the 3-PRS has most coordinates on a limit of the output range: the
    # projection keeps the optimised plan inside the range, with poses still on its limits
    # (a sigmoid could only approach them).
    robot = problem.manipulator
    lower, upper = (np.asarray(b) for b in robot.output_range_bounds)
    result = design.optimise_plan(problem, 8, "d", steps=25, starts=0)
    tasks = np.asarray(result.tasks)
    assert np.all(tasks >= lower) and np.all(tasks <= upper)
    assert np.mean((tasks == lower) | (tasks == upper)) > 0.5
    assert float(result.value) >= float(result.exchange_value) - 1e-12


def test_no_steps_is_the_best_start(problem):
    result = design.optimise_plan(problem, 8, "d", steps=0, starts=2, key=jax.random.PRNGKey(3))
    assert result.history.shape == (1, 3)
    np.testing.assert_allclose(result.value, np.max(result.start_values), rtol=0)
    np.testing.assert_allclose(result.value, design.plan_criterion(problem, "d", result.tasks), rtol=1e-10)


def test_rows_in_chunks_are_the_plan_jacobian(problem):
    # More poses than the problem has targets (27): three chunks of one program, the last
    # padded, give the rows and indices a single evaluation of the plan gives.
    robot = problem.manipulator
    tasks = jaxcal.sample_tasks(robot, jax.random.PRNGKey(2), 61)
    rows = design.pose_rows(problem, tasks.reshape(1, 61, 3))
    assert rows.blocks.shape == (1, 61, 5, problem.n_identified) and rows.reached.shape == (1, 61)
    assert bool(np.all(rows.reached))
    np.testing.assert_allclose(rows.blocks[0].reshape(-1, problem.n_identified), design.plan_jacobian(problem, tasks),
                               rtol=1e-12, atol=1e-12)
    ik = jaxcal.inverse_kinematics(robot, robot.nominal_parameters(), tasks)
    np.testing.assert_allclose(rows.actuators[0], ik.actuators, atol=1e-12)
    chunked = design.indices_of_rows(problem, rows.blocks)
    whole = design.plan_indices(problem, tasks)
    for name in ("o1", "o3", "d", "a", "error"):
        np.testing.assert_allclose(chunked.value(name)[0], whole.value(name), rtol=1e-10)


def test_exchange_plan_is_a_local_optimum_of_d(problem):
    # No single swap of a plan pose for a candidate outside the plan increases log det(J^T J),
    # checked by brute force (NumPy) against the determinant lemma the exchange ranks with.
    selection = design.exchange_plan(problem, 8, "d")
    blocks = design.pose_rows(problem, problem.targets).blocks
    information = np.einsum("cri,crj->cij", blocks, blocks)
    chosen = [int(i) for i in np.asarray(selection.indices)]
    total = information[chosen].sum(axis=0)
    best = np.linalg.slogdet(total)[1]
    # log det of J^T J squares the condition number (J's SVD gives the reported value): 1e-9.
    np.testing.assert_allclose(best, selection.value, rtol=1e-8)
    for i in chosen:
        for c in set(range(len(information))) - set(chosen):
            assert np.linalg.slogdet(total - information[i] + information[c])[1] <= best + 1e-8 * abs(best)


def test_exchange_plan_from_the_grid(problem):
    robot = problem.manipulator
    selection = design.exchange_plan(problem, 8, "o1")
    assert selection.tasks.shape == (8, 3) and len(set(np.asarray(selection.indices).tolist())) == 8
    assert float(selection.value) >= float(selection.greedy_value)
    random_best = max(float(design.plan_criterion(problem, "o1", t))
                      for t in design.random_plans(robot, jax.random.PRNGKey(1), 3, 8))
    assert float(selection.value) > random_best
    assert _feasible(robot, selection.tasks)


def test_bad_arguments(problem):
    with pytest.raises(jaxcal.JaxcalInputError, match="at least 7 poses"):
        design.optimise_plan(problem, 6, "o1")
    with pytest.raises(jaxcal.JaxcalInputError, match="unknown criterion"):
        design.optimise_plan(problem, 8, "o9")
    with pytest.raises(jaxcal.JaxcalInputError, match="at least 7 poses"):
        design.exchange_plan(problem, 3, "d")


def test_random_starts_need_a_key(problem):
    with pytest.raises(jaxcal.JaxcalInputError, match="key"):
        design.optimise_plan(problem, 8, "d", steps=0, starts=2)


def test_the_plan_obeys_a_campaigns_constraints(problem):
    # A home pose to include, a stroke margin, a minimum separation and a line of sight: the
    # exchange plan contains the home pose first, and every other pose keeps the margin, the
    # separation and the sight; a plan without them is better on D (the constraints bind).
    robot = problem.manipulator
    home = np.array([[-0.33, 0.0, 0.0]])
    lower, upper = (np.asarray(b) for b in robot.stroke_bounds)
    low, high = (np.asarray(b) for b in robot.output_range_bounds)

    def visible(poses):  # only poses whose tool tilts towards +x (beta >= 0)
        assert poses.shape[1] == 6
        return poses[:, 4] >= -1e-12

    free = design.exchange_plan(problem, 8, "d")
    bound = design.exchange_plan(problem, 8, "d", include=home, stroke_margin=0.02, min_separation=0.4,
                                 visible=visible)
    tasks = np.asarray(bound.tasks)
    np.testing.assert_array_equal(tasks[0], home[0])
    rows = design.pose_rows(problem, tasks)
    assert np.all(rows.actuators[1:] >= lower + 0.02) and np.all(rows.actuators[1:] <= upper - 0.02)
    assert np.all(visible(rows.poses[1:]))
    fractions = (tasks - low) / (high - low)
    apart = np.max(np.abs(fractions[:, None] - fractions[None]), axis=-1) + np.eye(8)
    assert np.all(apart >= 0.4 - 1e-12)
    assert float(bound.value) < float(free.value)
    # The same through optimise_plan (no gradient steps with these constraints).
    result = design.optimise_plan(problem, 8, "d", steps=0, starts=0, include=home, stroke_margin=0.02,
                                  min_separation=0.4, visible=visible)
    np.testing.assert_array_equal(result.tasks, tasks)
    with pytest.raises(jaxcal.JaxcalInputError, match="steps=0"):
        design.optimise_plan(problem, 8, "d", steps=5, starts=0, min_separation=0.4)
    with pytest.raises(jaxcal.JaxcalInputError, match="constraints leave"):
        design.exchange_plan(problem, 8, "d", stroke_margin=0.2)
    with pytest.raises(jaxcal.JaxcalInputError, match="min_separation"):
        design.exchange_plan(problem, 9, "d", min_separation=0.9)  # only the 8 corners are 0.9 apart
    with pytest.raises(jaxcal.JaxcalInputError, match="visibility function"):
        design.exchange_plan(problem, 8, "d", visible=lambda poses: poses[:, 0])


def test_included_poses_stay_through_the_gradient_steps(problem):
    home = np.array([[-0.33, 0.0, 0.0], [-0.31, 0.1, -0.1]])
    result = design.optimise_plan(problem, 8, "d", steps=10, starts=1, key=jax.random.PRNGKey(4), include=home)
    for plan in (result.plans, result.start_tasks):
        np.testing.assert_array_equal(np.asarray(plan)[:, :2], np.broadcast_to(home, (2, 2, 3)))
    assert float(result.value) >= float(result.exchange_value) - 1e-12


def test_the_next_poses_add_more_than_random_ones(problem):
    # Six poses measured so far; the next four chosen by exchange with those six held add more
    # to D than any of 16 random sets of four (a vmapped batch), and the plan starts with them.
    robot = problem.manipulator
    measured = jaxcal.sample_tasks(robot, jax.random.PRNGKey(11), 6)
    commands = jaxcal.inverse_kinematics(robot, robot.nominal_parameters(), measured).actuators
    result = design.next_poses(problem, commands, 4, "d")
    assert result.tasks.shape == (4, 3) and result.actuators.shape == (4, 3)
    np.testing.assert_allclose(result.measured_tasks, measured, atol=1e-10)
    np.testing.assert_allclose(np.asarray(result.plan.tasks)[:6], measured, atol=1e-10)
    assert not np.isfinite(float(result.measured_indices.d_optimality)) or float(
        result.measured_indices.d_optimality) < float(result.plan.value)
    extra = design.random_plans(robot, jax.random.PRNGKey(12), 16, 4)
    plans = np.concatenate([np.broadcast_to(np.asarray(measured), (16, 6, 3)), np.asarray(extra)], axis=1)
    random_d = np.asarray(design.indices_of_rows(problem, design.pose_rows(problem, plans).blocks).d_optimality)
    assert float(result.plan.value) > np.max(random_d)
    with pytest.raises(jaxcal.JaxcalInputError, match="include"):
        design.next_poses(problem, commands, 4, "d", include=measured)


def test_exchange_plan_is_a_local_optimum_of_the_predicted_error(problem):
    # The Woodbury ranking of the exchange for the predicted error: no single swap lowers the
    # max over the targets of the position error's RMS, by brute force in NumPy.
    selection = design.exchange_plan(problem, 8, "error")
    blocks = design.pose_rows(problem, problem.targets).blocks
    information = np.einsum("cri,crj->cij", blocks, blocks)
    position = (np.asarray(problem.target_jacobian) / np.asarray(problem.column_scale))[:, :3]

    def max_error(m):
        covariance = np.linalg.inv(m)
        return np.sqrt(np.max(np.einsum("tki,ij,tkj->t", position, covariance, position)))

    chosen = [int(i) for i in np.asarray(selection.indices)]
    total = information[chosen].sum(axis=0)
    best = max_error(total)
    np.testing.assert_allclose(best, selection.value, rtol=1e-7)
    for i in chosen:
        for c in set(range(len(information))) - set(chosen):
            assert max_error(total - information[i] + information[c]) >= best * (1 - 1e-7)


def test_held_out_poses_are_interior_and_away_from_the_plan(problem):
    robot = problem.manipulator
    low, high = (np.asarray(b) for b in robot.output_range_bounds)
    plan = np.asarray(design.exchange_plan(problem, 8, "d").tasks)
    held, actuators = design.holdout_poses(problem, plan, 4, interior=0.2, stroke_margin=0.01)
    assert held.shape == (4, 3) and actuators.shape == (4, 3)
    fractions = (held - low) / (high - low)
    assert np.all(fractions >= 0.2 - 1e-12) and np.all(fractions <= 0.8 + 1e-12)
    planned = (plan - low) / (high - low)
    assert np.min(np.max(np.abs(fractions[:, None] - planned[None]), axis=-1)) > 0.1
    assert len({tuple(p) for p in np.round(held, 12)}) == 4
    lower, upper = (np.asarray(b) for b in robot.stroke_bounds)
    assert np.all(actuators >= lower + 0.01) and np.all(actuators <= upper - 0.01)
    ik = jaxcal.inverse_kinematics(robot, robot.nominal_parameters(), held)
    np.testing.assert_allclose(actuators, ik.actuators, atol=1e-12)
    with pytest.raises(jaxcal.JaxcalInputError, match="interior"):
        design.holdout_poses(problem, plan, 4, interior=0.5)
