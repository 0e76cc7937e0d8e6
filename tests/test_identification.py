"""Iterative identification on synthetic truth (the issue's acceptance criteria)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import MODEL_NAMES

import jaxcal

N_POSES = 40


def _case(name, dof, seed, noise=True, only=None):
    manipulator = jaxcal.get_model(name)
    nominal = manipulator.nominal_parameters()
    true = jaxcal.perturb_parameters(nominal, jax.random.PRNGKey(seed))
    if only is not None:  # errors on the flat entries `only`, none elsewhere
        flat_true, unflatten = jaxcal.flatten_parameters(true)
        flat_nominal, _ = jaxcal.flatten_parameters(nominal)
        keep = jnp.zeros(flat_true.shape, bool).at[jnp.asarray(only)].set(True)
        true = unflatten(jnp.where(keep, flat_true, flat_nominal))
    measurement = jaxcal.Measurement(dof=dof, tool_point=manipulator.measurement_point)
    data, ok = jaxcal.simulate_measurements(
        manipulator, true, measurement, jax.random.PRNGKey(seed + 100), N_POSES, noise=noise
    )
    assert bool(ok)
    targets = jaxcal.task_grid(manipulator, 5)
    before = jaxcal.output_errors(manipulator, manipulator.nominal_parameters(), true, targets)
    return manipulator, true, measurement, data, targets, before


def _max_position_error(manipulator, params, true, targets):
    errors = jaxcal.output_errors(manipulator, params, true, targets)
    assert bool(jnp.all(errors.ok))
    return float(jnp.max(errors.position_error))


def _calibrated_cut_ninety_percent(case, method, rule="gcv"):
    """Calibrate ``case`` (a :func:`_case` tuple) and check it converged and cut the maximum
    position error by at least 90 %; returns the calibration result."""
    manipulator, true, measurement, data, targets, before = case
    result = jaxcal.calibrate(manipulator, measurement, data, method=method, rule=rule)
    assert bool(result.identification.converged)
    after = _max_position_error(manipulator, result.identification.params, true, targets)
    assert after <= 0.1 * float(jnp.max(before.position_error))
    return result


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_noise_free_least_squares_recovers_the_truth(name):
    # The 3-PRS's redundancies are exact, so errors on every parameter are recovered up to
    # them. The tracker's hold only to first order about the nominal geometry (for example a
    # tilt of the column axis equals a shift of its foot point only for small angles), so it
    # gets errors on its identifiable parameters; see the next test for all of them.
    manipulator = jaxcal.get_model(name)
    only = None if name == "3prs" else jaxcal.base_parameter_indices(manipulator, 6)
    manipulator, true, measurement, data, targets, _ = _case(name, 6, 1, noise=False, only=only)
    result = jaxcal.calibrate(manipulator, measurement, data, method="ls")
    identification = result.identification
    assert bool(identification.converged)
    assert _max_position_error(manipulator, identification.params, true, targets) < 1e-9
    assert float(identification.final_residual_norm) < 1e-4  # weighted: < 1e-4 std
    if name == "3prs":
        # Up to the redundant combinations: each identified actuator offset carries the
        # error of its base point along the rail.
        nominal = manipulator.nominal_parameters()
        expected = true.actuator_offset + (true.base_point[:, 2] - nominal.base_point[:, 2])
        np.testing.assert_allclose(identification.params.actuator_offset, expected, atol=1e-9)


def test_noise_free_tracker_with_errors_everywhere_is_left_with_second_order_errors():
    manipulator, true, measurement, data, targets, before = _case("ru-pus-prs", 6, 1, noise=False)
    result = jaxcal.calibrate(manipulator, measurement, data, method="ls")
    assert bool(result.identification.converged)
    after = _max_position_error(manipulator, result.identification.params, true, targets)
    # Errors of 1 mrad on parameters unidentifiable at first order leave (1e-3)^2 x 1.2 m.
    assert after < 1e-5 and after < 1e-2 * float(jnp.max(before.position_error))


@pytest.mark.parametrize("name", MODEL_NAMES)
@pytest.mark.parametrize("method", ["ls", "re", "tsvd"])
def test_six_dof_all_methods_cut_the_error_by_ninety_percent(name, method):
    _calibrated_cut_ninety_percent(_case(name, 6, 2), method)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_five_dof_least_squares_is_reported_as_failed(name):
    manipulator, _, measurement, data, _, _ = _case(name, 5, 3)
    result = jaxcal.calibrate(manipulator, measurement, data, method="ls")
    identification = result.identification
    assert not bool(identification.converged)
    assert int(identification.status) in (jaxcal.MAX_ITERATIONS, jaxcal.DIVERGED, jaxcal.KINEMATICS_FAILED)
    assert float(identification.initial_condition_number) > 1e12  # the rank deficiency, reported
    # Whatever it reports, the parameters handed back are finite numbers.
    flat, _ = jaxcal.flatten_parameters(identification.params)
    assert bool(jnp.all(jnp.isfinite(flat)))


@pytest.mark.parametrize("name", MODEL_NAMES)
@pytest.mark.parametrize("method", ["re", "tsvd"])
def test_five_dof_regularised_methods_with_automatic_parameters_cut_ninety_percent(name, method):
    _calibrated_cut_ninety_percent(_case(name, 5, 3), method)


@pytest.mark.parametrize("rule", jaxcal.RULES)
@pytest.mark.parametrize("method", ["re", "tsvd"])
def test_every_rule_gives_a_working_calibration_under_five_dof(rule, method):
    result = _calibrated_cut_ninety_percent(_case("3prs", 5, 4), method, rule)
    assert result.rule == rule
    grid = jaxcal.default_grid(method, len(result.base_indices))
    assert result.parameter in np.asarray(grid).tolist()


def test_sweep_equals_the_loop():
    manipulator, _, measurement, data, _, _ = _case("3prs", 5, 5)
    base = jaxcal.resolve_base(manipulator, measurement, "complete")
    for method, grid in (("re", jnp.array([1e-9, 1e-6, 1e-3])), ("tsvd", jnp.array([20, 26, 32]))):
        swept = jaxcal.sweep(manipulator, measurement, data, jaxcal.make_solver(method, grid), base)
        for i in range(grid.shape[0]):
            single = jaxcal.identify(manipulator, measurement, data, jaxcal.make_solver(method, grid[i]), base)
            flat_single, _ = jaxcal.flatten_parameters(single.params)
            flat_swept = jaxcal.flatten_parameters(jax.tree_util.tree_map(lambda a: a[i], swept.params))[0]
            np.testing.assert_allclose(flat_swept, flat_single, rtol=0, atol=1e-12)
            assert int(swept.status[i]) == int(single.status)
            np.testing.assert_allclose(swept.residual_history[i], single.residual_history, rtol=1e-10)


def test_monte_carlo_over_keys_equals_the_loop():
    manipulator = jaxcal.ThreePRS()
    measurement = jaxcal.Measurement(dof=6, tool_point=manipulator.measurement_point)
    base = jaxcal.resolve_base(manipulator, measurement, "complete")
    solver = jaxcal.TruncatedSVD(len(base))

    def trial(key):
        error_key, data_key = jax.random.split(key)
        true = jaxcal.perturb_parameters(manipulator.nominal_parameters(), error_key)
        data, _ = jaxcal.simulate_measurements(manipulator, true, measurement, data_key, 30)
        return jaxcal.identify(manipulator, measurement, data, solver, base).final_residual_norm

    keys = jax.random.split(jax.random.PRNGKey(9), 3)
    batched = jax.jit(jax.vmap(trial))(keys)
    looped = [jax.jit(trial)(k) for k in keys]
    np.testing.assert_allclose(batched, looped, rtol=1e-10)


def test_divergence_is_reported_with_finite_parameters():
    # Measurements scattered by 0.3 m cannot be fitted: the first update runs the geometry
    # into poses that forward kinematics cannot close. That is a result (status), not an
    # exception or NaNs, and the parameters handed back are the last good ones.
    manipulator, _, measurement, data, _, _ = _case("3prs", 6, 6)
    scatter = 0.3 * jax.random.normal(jax.random.PRNGKey(0), data.measured.shape)
    wrecked = jaxcal.CalibrationData(data.actuators, data.measured + scatter)
    base = jaxcal.resolve_base(manipulator, measurement, "complete")
    result = jaxcal.identify(manipulator, measurement, wrecked, jaxcal.LeastSquares(), base)
    assert bool(result.diverged)
    assert jaxcal.STATUS_NAMES[int(result.status)] in ("diverged", "kinematics_failed")
    flat, _ = jaxcal.flatten_parameters(result.params)
    nominal, _ = jaxcal.flatten_parameters(manipulator.nominal_parameters())
    np.testing.assert_array_equal(flat, nominal)  # nothing good came after the start
    assert int(result.iterations) == 0
    np.testing.assert_allclose(result.final_residual_norm, result.initial_residual_norm)


def test_history_records_every_iteration():
    manipulator, _, measurement, data, _, _ = _case("3prs", 6, 7)
    base = jaxcal.resolve_base(manipulator, measurement, "complete")
    result = jaxcal.identify(manipulator, measurement, data, jaxcal.TruncatedSVD(33), base, max_iterations=12)
    n = int(result.iterations)
    assert 1 <= n < 12 and bool(result.converged)
    history = np.asarray(result.residual_history)
    assert np.all(np.isfinite(history[: n + 1])) and np.all(np.isnan(history[n + 1 :]))
    assert history[n] < history[0]
    steps = np.asarray(result.step_history)
    assert steps[n - 1] <= 1e-10 and np.all(np.isnan(steps[n:]))


def test_measured_base_set_is_smaller_under_five_dof():
    manipulator = jaxcal.ThreePRS()
    five = jaxcal.Measurement(dof=5)
    assert len(jaxcal.resolve_base(manipulator, five, "complete")) == 33
    assert len(jaxcal.resolve_base(manipulator, five, "measured")) == 32


def test_bad_calibration_arguments_are_named():
    manipulator, _, measurement, data, _, _ = _case("3prs", 6, 8)
    with pytest.raises(jaxcal.JaxcalInputError, match="unknown method 'svd'"):
        jaxcal.calibrate(manipulator, measurement, data, method="svd")
    with pytest.raises(jaxcal.JaxcalInputError, match="unknown rule 'aic'"):
        jaxcal.calibrate(manipulator, measurement, data, method="re", rule="aic")
    with pytest.raises(jaxcal.JaxcalInputError, match=r"truncation rank must lie in \[1, 33\]"):
        jaxcal.calibrate(manipulator, measurement, data, method="tsvd", parameter=40)
    with pytest.raises(jaxcal.JaxcalInputError, match=r"shape \(N, 5\)"):
        jaxcal.calibrate(manipulator, jaxcal.Measurement(dof=5), data, method="ls")
    with pytest.raises(jaxcal.JaxcalInputError, match="max_iterations must be >= 1"):
        jaxcal.calibrate(manipulator, measurement, data, method="ls", max_iterations=0)


def test_one_batch_of_mixed_solvers_equals_separate_identifications():
    manipulator, _, measurement, data, _, _ = _case("3prs", 6, 10)
    base = jaxcal.resolve_base(manipulator, measurement, "complete")
    solvers = [jaxcal.LeastSquares(), jaxcal.Ridge(1e-6), jaxcal.TruncatedSVD(30)]
    batch = jaxcal.identify_batch(
        manipulator, measurement, jaxcal.repeat_data(data, 3), jaxcal.stack_solvers(solvers), base
    )
    for i, solver in enumerate(solvers):
        single = jaxcal.identify(manipulator, measurement, data, solver, base)
        flat_batch = jaxcal.flatten_parameters(jax.tree_util.tree_map(lambda a: a[i], batch.params))[0]
        np.testing.assert_allclose(flat_batch, jaxcal.flatten_parameters(single.params)[0], rtol=0, atol=1e-12)
        assert int(batch.status[i]) == int(single.status) == jaxcal.CONVERGED
        assert int(batch.iterations[i]) == int(single.iterations)


def test_holdout_by_zero_row_weights_equals_the_training_subset():
    from jaxcal._calibration import _masked, holdout_mask

    manipulator, _, measurement, data, _, _ = _case("3prs", 5, 11)
    base = jaxcal.resolve_base(manipulator, measurement, "complete")
    train, _ = holdout_mask(data.n_poses)
    solver = jaxcal.TruncatedSVD(30)
    masked = jaxcal.identify(manipulator, measurement, _masked(data, train), solver, base)
    subset = jaxcal.identify(manipulator, measurement, data.subset(np.flatnonzero(train)), solver, base)
    np.testing.assert_allclose(jaxcal.flatten_parameters(masked.params)[0],
                               jaxcal.flatten_parameters(subset.params)[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(masked.final_residual_norm, subset.final_residual_norm, rtol=1e-10)


def test_rules_read_from_the_pilot_equal_an_explicit_linearisation():
    # rule_choices works in the SVD coordinates the pilot's last iteration left; here the same
    # problem is built by hand: Jacobian and residual at the pilot's parameters, columns scaled
    # by their norms at the nominal ones, right-hand side r + J x.
    from jaxcal._calibration import measured_rows, rule_choices
    from jaxcal._identification import _weighted_problem
    from jaxcal._parameter_choice import linearised_curves, ridge_filter_grid, tsvd_filter_grid

    manipulator, _, measurement, data, _, _ = _case("3prs", 5, 12)
    base = jaxcal.resolve_base(manipulator, measurement, "complete")
    pilot = jaxcal.identify(manipulator, measurement, data, jaxcal.TruncatedSVD(32), base)
    assert bool(pilot.converged)
    grids = {"re": jnp.logspace(-12, 0, 7), "tsvd": jnp.arange(1, 34)}
    curves = rule_choices(pilot, grids, measured_rows(measurement, data))
    nominal, unflatten = jaxcal.flatten_parameters(manipulator.nominal_parameters())
    flat, _ = jaxcal.flatten_parameters(pilot.params)
    jacobian0, _, _, _ = _weighted_problem(manipulator, measurement, data, nominal, unflatten, base)
    scale = np.linalg.norm(np.asarray(jacobian0), axis=0)
    jacobian, residual, _, _ = _weighted_problem(manipulator, measurement, data, flat, unflatten, base)
    jacobian = jacobian / scale
    rhs = residual + jacobian @ ((flat - nominal)[jnp.asarray(base)] * scale)
    for method, filters in (("re", ridge_filter_grid(grids["re"])), ("tsvd", tsvd_filter_grid(grids["tsvd"]))):
        rho, eta, _ = linearised_curves(jacobian, rhs, filters)
        # Keeping the direction below the numerical rank (k = 33) is rounding noise, which
        # the rules never choose: compare the rest.
        keep = slice(None) if method == "re" else slice(0, 32)
        np.testing.assert_allclose(curves[method]["residual_norm"][keep], np.sqrt(rho)[keep], rtol=1e-9)
        np.testing.assert_allclose(curves[method]["solution_norm"][keep], np.sqrt(eta)[keep], rtol=1e-7)
    assert int(curves["tsvd"]["numerical_rank"]) == 32


def test_compare_methods_chooses_what_choose_parameter_chooses():
    manipulator, true, measurement, data, targets, before = _case("3prs", 5, 13)
    base = jaxcal.resolve_base(manipulator, measurement, "complete")
    grids = {"re": jnp.logspace(-12, 0, 7), "tsvd": jnp.arange(24, 34)}
    report = jaxcal.compare_methods(manipulator, measurement, data, true, base, targets, grids)
    assert report["before"]["max_position_error_m"] == pytest.approx(float(jnp.max(before.position_error)), rel=1e-9)
    for method in ("re", "tsvd"):
        for rule in jaxcal.RULES:
            choice = jaxcal.choose_parameter(manipulator, measurement, data, method, rule, base, grids[method])
            assert report[method][rule]["index"] == choice["index"], (method, rule)
        index = report[method]["gcv"]["index"]
        chosen = jax.tree_util.tree_map(lambda a: a[index], report[method]["sweep"].params)
        errors = jaxcal.output_errors(manipulator, chosen, true, targets)
        assert report[method]["errors"]["max_position_error_m"][index] == pytest.approx(
            float(jnp.max(errors.position_error)), rel=1e-9)
