"""Consistency: from exact data with errors on every parameter, calibration recovers the outputs.

Errors of the default size (0.1 mm, 1 mrad std) on every parameter of the model, 40 poses
measured without noise, and the calibrated model's outputs compared with the true machine's
over the output range (a 5 x 5 grid of targets): below 1e-9 m and 1e-9 rad, on every model,
for several seeds. Under 5-DOF measurement the spin about the tool axis cannot be seen; the
position and the tool-axis direction (tilt) are what 5-DOF can see, and those are recovered.
Also: the warning that 5-DOF least squares on the tracker leaves directions free, for every
seed (it does not depend on the draw: it is the rank at the start).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import MODEL_NAMES

import jaxcal

N_POSES = 40
SEEDS = range(5)
EXACT_STD = 1e-9  # m and rad


def _exact_case(name, dof, seed):
    manipulator = jaxcal.get_model(name)
    true = jaxcal.perturb_parameters(manipulator.nominal_parameters(), jax.random.PRNGKey(seed))
    # Exact data, its noise stated as what it is (next to none), so that a second stage keeps
    # every direction it can see (jaxcal/_stages.py: it holds what the stated noise hides).
    measurement = jaxcal.Measurement(
        dof=dof, tool_point=manipulator.measurement_point, position_std=EXACT_STD, orientation_std=EXACT_STD
    )
    data, ok = jaxcal.simulate_measurements(
        manipulator, true, measurement, jax.random.PRNGKey(seed + 1000), N_POSES, noise=False
    )
    assert bool(ok)
    return jaxcal.CalibrationProblem(manipulator, measurement, data), true


def _errors_after(problem, params, true):
    targets = jaxcal.task_grid(problem.manipulator, 5)
    errors = jaxcal.output_errors(problem.manipulator, params, true, targets)
    assert bool(jnp.all(errors.ok))
    return errors


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("name", MODEL_NAMES)
def test_exact_six_dof_data_is_recovered_by_least_squares(name, seed):
    problem, true = _exact_case(name, 6, seed)
    result = jaxcal.calibrate(problem, method="ls")
    assert bool(result.identification.converged)
    errors = _errors_after(problem, result.params, true)
    assert float(jnp.max(errors.position_error)) < 1e-9
    assert float(jnp.max(errors.orientation_error)) < 1e-9


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("name", MODEL_NAMES)
def test_exact_five_dof_data_is_recovered_where_five_dof_can_see(name, seed):
    # TSVD at the numerical rank: every direction the data sees, none it does not.
    problem, true = _exact_case(name, 5, seed)
    staged = jaxcal.second_stage(problem)
    rank = int(staged.problem.numerical_rank())
    result = jaxcal.calibrate(problem, method="tsvd", parameter=rank)
    assert bool(result.identification.converged)
    errors = _errors_after(problem, result.params, true)
    assert float(jnp.max(errors.position_error)) < 1e-9
    assert float(jnp.max(errors.tilt_error)) < 1e-9


def test_the_tracker_identifies_more_parameters_off_its_nominal_geometry():
    # At the nominal geometry the three RU axes meet in the U centre, and 29 combinations are
    # seen; at a generic geometry 35 (see jaxcal/_stages.py). The second stage works on 35.
    problem, _ = _exact_case("ru-pus-prs", 6, 0)
    assert problem.n_identified == 29 and len(problem.second_stage) == 35
    assert set(problem.identified) <= set(problem.second_stage)
    staged = jaxcal.second_stage(problem)
    assert staged.first_stage is not None and bool(staged.first_stage.converged)
    assert staged.problem.n_identified == 35 and int(staged.problem.numerical_rank()) == 35
    three_prs, _ = _exact_case("3prs", 6, 0)
    assert three_prs.second_stage == ()  # nothing hidden at its nominal geometry
    assert jaxcal.second_stage(three_prs).first_stage is None


def test_the_first_stage_posed_in_the_second_stages_coordinates_is_the_first_sets_identification():
    # The first stage runs on the 35 parameters with the 6 it leaves out masked (zero columns):
    # the same iterates as TSVD on the 29 themselves (to rounding), those 6 held at their
    # reference, and the same stopping point.
    problem, _ = _exact_case("ru-pus-prs", 6, 0)
    direct = jaxcal.identify(problem, jaxcal.internal.TruncatedSVD(problem.numerical_rank()))
    first = jaxcal.second_stage(problem).first_stage
    assert first.coordinates.shape == (35,) and int(first.iterations) == int(direct.iterations)
    assert str(jaxcal.internal.status_names(first.status)) == str(jaxcal.internal.status_names(direct.status))
    moved, _ = jaxcal.internal.flatten_parameters(first.params)
    alone, _ = jaxcal.internal.flatten_parameters(direct.params)
    reference, _ = jaxcal.internal.flatten_parameters(problem.reference)
    np.testing.assert_allclose(moved, alone, rtol=0, atol=1e-12)  # m and rad
    left_out = [i for i in problem.second_stage if i not in problem.identified]
    np.testing.assert_allclose(np.asarray(moved)[left_out], np.asarray(reference)[left_out], rtol=0, atol=1e-15)
    np.testing.assert_allclose(float(first.final_residual_norm), float(direct.final_residual_norm), rtol=1e-9)


def test_a_column_mask_of_the_wrong_size_or_values_is_refused():
    problem, _ = _exact_case("3prs", 6, 0)
    for mask in (np.ones(3), np.full(problem.n_identified, 0.5)):
        with pytest.raises(jaxcal.JaxcalInputError, match="column_mask must hold one 0 or 1 per identified parameter"):
            jaxcal.CalibrationProblem(problem.manipulator, problem.measurement, problem.data, column_mask=mask)


@pytest.mark.parametrize("seed", SEEDS)
def test_five_dof_least_squares_on_the_tracker_warns_of_what_it_cannot_see(seed):
    # A fine instrument (1 nm, 1 nrad), so that the second stage keeps its further directions,
    # one of which 5-DOF cannot see.
    manipulator = jaxcal.get_model("ru-pus-prs")
    true = jaxcal.perturb_parameters(manipulator.nominal_parameters(), jax.random.PRNGKey(seed))
    fine = dict(tool_point=manipulator.measurement_point, position_std=EXACT_STD, orientation_std=EXACT_STD)
    measurement = jaxcal.Measurement(dof=5, **fine)
    data, _ = jaxcal.simulate_measurements(manipulator, true, measurement, jax.random.PRNGKey(seed + 50), N_POSES)
    result = jaxcal.calibrate(jaxcal.CalibrationProblem(manipulator, measurement, data), method="ls")
    rank_warnings = [w for w in result.warnings if "cannot be seen" in w]
    assert len(rank_warnings) == 1
    assert "5-DOF" in rank_warnings[0] and "least squares leaves them free" in rank_warnings[0]
    # The same file under 6-DOF: full rank, nothing to warn about.
    six = jaxcal.Measurement(dof=6, **fine)
    data6, _ = jaxcal.simulate_measurements(manipulator, true, six, jax.random.PRNGKey(seed + 50), N_POSES)
    result6 = jaxcal.calibrate(jaxcal.CalibrationProblem(manipulator, six, data6), method="ls")
    assert not [w for w in result6.warnings if "cannot be seen" in w]


def test_unseen_directions_name_the_combination_that_has_their_effect():
    problem, _ = _exact_case("ru-pus-prs", 5, 0)
    staged = jaxcal.second_stage(problem).problem
    unseen = jaxcal.internal.unseen_directions(staged)
    assert len(unseen) == staged.n_identified - int(staged.numerical_rank()) >= 1
    assert all("(" in item and ")" in item for item in unseen)
    assert jaxcal.internal.unseen_directions(_exact_case("3prs", 6, 0)[0]) == []
    np.testing.assert_equal(len(unseen), len(set(unseen)))


@pytest.mark.parametrize("dof", [6, 5])
def test_the_second_stage_keeps_only_what_the_stated_noise_and_poses_resolve(dof):
    # The tracker's six further directions, over five realisations of 40 noisy poses: at the
    # default noise (5 um, 20 urad) their standard errors are mrad, so every one is held at
    # the first stage's value in every realisation; with a 1000 times finer instrument every one
    # is kept. The first stage's parameters are always kept.
    manipulator = jaxcal.get_model("ru-pus-prs")
    for scale, kept in ((1.0, False), (1e-3, True)):
        measurement = jaxcal.Measurement(dof=dof, tool_point=manipulator.measurement_point,
                                         position_std=5e-6 * scale, orientation_std=2e-5 * scale)
        for seed in range(5):
            true = jaxcal.perturb_parameters(manipulator.nominal_parameters(), jax.random.PRNGKey(seed))
            data, ok = jaxcal.simulate_measurements(manipulator, true, measurement, jax.random.PRNGKey(seed + 7), N_POSES)
            assert bool(ok)
            problem = jaxcal.CalibrationProblem(manipulator, measurement, data)
            staged = jaxcal.second_stage(problem)
            mask = np.asarray(staged.problem.column_mask)
            first = np.isin(staged.problem.identified, problem.identified)
            assert np.all(mask[first] == 1)
            assert np.all(mask[~first] == (1.0 if kept else 0.0)), (scale, seed, mask)
