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
