"""The proof by calibration (jaxcal.design.validate_plan) at small size, through its Python API.

``jaxcal design poses --validate T`` takes T >= 50 and runs this Monte Carlo for the optimised
plan and for random plans of four sizes (each size compiles the pipeline anew): at 8 poses,
15 steps, 2 starts and T = 50 on the 3-PRS it took 6.5 min wall (2.5 min of CPU) on the shared
2-core machine, too slow for the suite. So the command's path is tested here piece by piece
at T = 4 (the Monte Carlo, its distributions, the poses-to-match interpolation and the lines
the command prints), and on the command line only its argument errors (tests/test_design_cli.py).
"""

import jax
import numpy as np
import pytest

import jaxcal
from jaxcal import design
from jaxcal.cli._design_commands import _validation_lines

TRIALS, N_POSES = 4, 10


@pytest.fixture(scope="module")
def runs():
    """One plan shared by the trials and one random plan per trial, both of 10 poses of the
    3-PRS (5-DOF, 27 targets), calibrated over the same 4 machines (one compiled pipeline)."""
    robot = jaxcal.get_model("3prs")
    problem = design.design_problem(robot, dof=5, points_per_axis=3)
    plan = jaxcal.sample_tasks(robot, jax.random.PRNGKey(5), N_POSES)
    random = design.random_plans(robot, jax.random.PRNGKey(6), TRIALS, N_POSES)
    key = jax.random.PRNGKey(7)
    shared = design.validate_plan(problem, plan, key, TRIALS)
    # The last two poses left out (zero weight): the batch keeps its shape.
    weights = np.ones((TRIALS, N_POSES))
    weights[:, -2:] = 0.0
    per_trial = design.validate_plan(problem, random, key, weights=weights)
    return problem, plan, shared, per_trial


def test_monte_carlo_calibrates_the_same_machines(runs):
    _, _, shared, per_trial = runs
    for run, poses in ((shared, N_POSES), (per_trial, N_POSES - 2)):
        assert run.n_poses.tolist() == [poses] * TRIALS
        assert run.simulation_ok.all() and run.truncation_rank.shape == (TRIALS,)
        # A converged calibration has its numbers (error_distribution leaves the others out).
        converged = run.tsvd_status == "converged"
        assert converged.any() and np.all(np.isfinite(np.asarray(run.tsvd.max_position_error)[converged]))
        assert np.asarray(run.before.max_position_error).shape == (TRIALS,)
    # Common random numbers: the same key, the same machines, whatever the plan.
    np.testing.assert_array_equal(shared.before.max_position_error, per_trial.before.max_position_error)
    # Calibration removes most of the error of the nominal model (0.1 mm, 1 mrad errors).
    ok = shared.tsvd_status == "converged"
    assert ok.sum() >= TRIALS - 1
    after = np.asarray(shared.tsvd.max_position_error)[ok]
    assert np.all(after < 0.2 * np.asarray(shared.before.max_position_error)[ok])


def test_error_distribution(runs):
    _, _, shared, _ = runs
    for method, statistics, status in (("ls", shared.least_squares, shared.least_squares_status),
                                       ("tsvd", shared.tsvd, shared.tsvd_status)):
        figures = design.error_distribution(shared, method)
        keep = (status == "converged") & np.asarray(statistics.all_targets_ok)
        assert figures.converged_trials == keep.sum() and figures.converged_trials + figures.failed_trials == TRIALS
        position = np.asarray(statistics.max_position_error)[keep]
        assert figures.median_position_m == pytest.approx(np.median(position))
        assert figures.median_position_m <= figures.p90_position_m <= position.max()
        assert figures.median_tilt_rad <= figures.p90_tilt_rad
    before = design.error_distribution(shared, "before")
    assert before.converged_trials == TRIALS
    with pytest.raises(jaxcal.JaxcalInputError, match="method must be"):
        design.error_distribution(shared, "re")


def test_poses_to_match():
    sizes, medians = [10, 20, 40], [4.0, 2.0, 1.0]
    assert design.poses_to_match(sizes, medians, 2.0) == pytest.approx(20.0)
    assert design.poses_to_match(sizes, medians, np.sqrt(2.0)) == pytest.approx(np.sqrt(20 * 40))  # log-log
    assert design.poses_to_match(sizes, medians, 5.0) == 10.0
    assert design.poses_to_match(sizes, medians, 0.5) == float("inf")


def test_the_command_prints_the_figures(runs):
    _, _, shared, per_trial = runs
    figures = {name: {m: design.error_distribution(run, m).as_dict() for m in ("before", "ls", "tsvd")}
               for name, run in (("optimised", shared), (f"random_{N_POSES}", per_trial))}
    validation = {"trials": TRIALS, "random_sizes": [N_POSES], "figures": figures,
                  "random_poses_to_match_median_position": {"ls": None, "tsvd": 12.5}}
    lines = _validation_lines(validation)
    assert lines[0].startswith(f"Monte Carlo, {TRIALS} machines")
    assert len(lines) == 1 + 2 * 2 + 2
    assert "more than the largest size tried" in lines[-2] and lines[-1].endswith("12.5")
    median = figures["optimised"]["tsvd"]["median_position_m"] * 1e6
    assert f"position median {median:8.3f} um" in lines[2]


def test_bad_arguments(runs):
    problem, plan, _, _ = runs
    key = jax.random.PRNGKey(0)
    with pytest.raises(jaxcal.JaxcalInputError, match="trials is needed"):
        design.validate_plan(problem, plan, key)
    with pytest.raises(jaxcal.JaxcalInputError, match="must have shape"):
        design.validate_plan(problem, plan[:, :2], key, TRIALS)
    with pytest.raises(jaxcal.JaxcalInputError, match="3 plans for 4 trials"):
        design.validate_plan(problem, np.broadcast_to(plan, (3, N_POSES, 3)), key, TRIALS)
    with pytest.raises(jaxcal.JaxcalInputError, match="fewer than 32 parameters"):
        design.validate_plan(problem, plan, key, TRIALS, weights=np.r_[np.ones(6), np.zeros(4)])
