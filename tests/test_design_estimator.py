"""The error predicted for the estimator a user runs (jaxcal.design.estimator_error): exact
where it must reduce to the least-squares noise floor, and within 20 % of a Monte Carlo of
calibrations (a vmapped batch of 64 simulated machines) at the median and p90 of the max
position error over the targets."""

import jax
import numpy as np
import pytest

import jaxcal
from jaxcal import design

TRIALS = 64


@pytest.fixture(scope="module")
def case():
    robot = jaxcal.get_model("3prs")
    problem = design.design_problem(robot, dof=6, points_per_axis=3)
    return problem, np.asarray(design.exchange_plan(problem, 12, "d").tasks)


def test_least_squares_without_errors_is_the_noise_floor(case):
    problem, tasks = case
    floor = design.predicted_error(problem, tasks)
    prediction = design.estimator_error(problem, tasks, "ls", key=jax.random.PRNGKey(0), identified=problem.identified,
                                        length_error=0.0, angle_error=0.0)
    np.testing.assert_allclose(prediction.rms_position, floor.position, rtol=1e-9)
    np.testing.assert_allclose(prediction.rms_tilt, floor.tilt, rtol=1e-9)
    assert np.all(prediction.bias_rms_position == 0.0)


def test_least_squares_on_the_base_set_has_no_bias_and_tsvd_trades_some(case):
    # Under 6-DOF measurement of the tool point the base set absorbs every other parameter,
    # so least squares leaves no bias; a truncation leaves some and passes less noise.
    problem, tasks = case
    key = jax.random.PRNGKey(1)
    ls = design.estimator_error(problem, tasks, "ls", key=key)
    assert np.max(ls.bias_rms_position) < 1e-9 * np.max(ls.noise_rms_position)
    tsvd = design.estimator_error(problem, tasks, "tsvd", 20, key=key)
    assert np.max(tsvd.bias_rms_position) > 0.1 * np.max(tsvd.noise_rms_position)
    assert np.all(tsvd.noise_rms_position <= ls.noise_rms_position * (1 + 1e-9))
    ridge = design.estimator_error(problem, tasks, "re", 1e-4, key=key)
    assert ridge.parameter == 1e-4 and np.all(np.isfinite(ridge.max_position))
    with pytest.raises(jaxcal.JaxcalInputError, match="unknown estimator"):
        design.estimator_error(problem, tasks, "svd", key=key)
    with pytest.raises(jaxcal.JaxcalInputError, match="TSVD rank"):
        design.estimator_error(problem, tasks, "tsvd", 0, key=key)
    with pytest.raises(jaxcal.JaxcalInputError, match="key"):
        design.estimator_error(problem, tasks, "ls")


def test_the_prediction_matches_calibrations(case):
    problem, tasks = case
    run = design.validate_plan(problem, tasks, jax.random.PRNGKey(2), TRIALS)
    for method in ("ls", "tsvd"):
        prediction = design.estimator_error(problem, tasks, method, key=jax.random.PRNGKey(3))
        realised = design.error_distribution(run, method)
        assert realised.converged_trials >= TRIALS - 4, (method, realised)
        assert prediction.median_max_position == pytest.approx(realised.median_position_m, rel=0.2), method
        assert prediction.p90_max_position == pytest.approx(realised.p90_position_m, rel=0.2), method
        assert prediction.median_max_tilt == pytest.approx(realised.median_tilt_rad, rel=0.2), method
    # GCV on each machine's data scatters around the expected-GCV rank.
    expected = design.estimator_error(problem, tasks, "tsvd", key=jax.random.PRNGKey(3)).parameter
    assert abs(expected - np.median(run.truncation_rank)) <= 2


def test_a_batch_of_plans_equals_one_plan_at_a_time(case):
    problem, tasks = case
    other = np.asarray(jaxcal.sample_tasks(problem.manipulator, jax.random.PRNGKey(7), 12))
    batch = design.estimator_errors(problem, np.stack([tasks, other]), "tsvd", key=jax.random.PRNGKey(3))
    for plan, result in zip((tasks, other), batch):
        alone = design.estimator_error(problem, plan, "tsvd", key=jax.random.PRNGKey(3))
        assert alone.parameter == result.parameter
        np.testing.assert_allclose(alone.max_position, result.max_position, rtol=1e-10)


def test_how_many_poses(case):
    problem, _ = case
    result = design.plan_size(problem, 9e-6, jax.random.PRNGKey(4), max_poses=14, random=4, samples=300)
    sizes = list(result.sizes)
    assert sizes[0] == problem.minimum_poses and sizes[-1] <= 14 and sizes == sorted(set(sizes))
    # The exchange plan of every size predicts less than the median random plan of that size.
    assert np.all(result.exchange < result.random)
    reached = [n for n, e in zip(sizes, result.exchange) if e <= 9e-6]
    assert result.exchange_poses == (reached[0] if reached else None)
    with pytest.raises(jaxcal.JaxcalInputError, match="target error"):
        design.plan_size(problem, -1.0, jax.random.PRNGKey(4))
