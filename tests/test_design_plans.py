"""Plan optimisation (optax, K starts in one call) and the discrete baseline (greedy + exchange
from a candidate grid): better than random plans, and never infeasible."""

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
    return bool(jnp.all(jaxcal.within_output_range(robot, tasks) & ik.converged & ik.within_stroke))


@pytest.mark.parametrize("criterion", ["o1", "error"])
def test_optimised_plan_beats_random_plans(problem, criterion):
    robot = problem.manipulator
    result = design.optimise_plan(problem, 8, criterion, steps=25, starts=3, key=jax.random.PRNGKey(1))
    assert result.start_tasks.shape == (3, 8, 3) and result.plans.shape == (3, 8, 3)
    assert result.history.shape == (26, 3) and np.all(np.isfinite(result.history))
    sign = 1.0 if result.higher_is_better else -1.0
    assert sign * float(result.value) > sign * float(result.random_best)
    # Every start improved on itself, and the reported value is the plan's.
    assert np.all(sign * np.asarray(result.values) >= sign * np.asarray(result.start_values))
    np.testing.assert_allclose(result.value, design.plan_criterion(problem, criterion, result.tasks), rtol=1e-10)
    for plan in result.plans:
        assert _feasible(robot, plan)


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


def test_reparameterisation_round_trip(problem):
    robot = problem.manipulator
    tasks = jaxcal.sample_tasks(robot, jax.random.PRNGKey(0), 5)
    np.testing.assert_allclose(design.tasks_from_logits(robot, design.logits_from_tasks(robot, tasks)), tasks, atol=1e-12)
    # Any logits land inside the output range.
    inside = design.tasks_from_logits(robot, 30.0 * jax.random.normal(jax.random.PRNGKey(1), (50, 3)))
    assert bool(jnp.all(jaxcal.within_output_range(robot, inside)))
