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
    manipulator, true, measurement, data, targets, before = _case(name, 6, 2)
    result = jaxcal.calibrate(manipulator, measurement, data, method=method, rule="gcv")
    assert bool(result.identification.converged)
    after = _max_position_error(manipulator, result.identification.params, true, targets)
    assert after <= 0.1 * float(jnp.max(before.position_error))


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
    manipulator, true, measurement, data, targets, before = _case(name, 5, 3)
    result = jaxcal.calibrate(manipulator, measurement, data, method=method, rule="gcv")
    assert bool(result.identification.converged)
    after = _max_position_error(manipulator, result.identification.params, true, targets)
    assert after <= 0.1 * float(jnp.max(before.position_error))


@pytest.mark.parametrize("rule", jaxcal.RULES)
@pytest.mark.parametrize("method", ["re", "tsvd"])
def test_every_rule_gives_a_working_calibration_under_five_dof(rule, method):
    manipulator, true, measurement, data, targets, before = _case("3prs", 5, 4)
    result = jaxcal.calibrate(manipulator, measurement, data, method=method, rule=rule)
    assert result.rule == rule
    grid = jaxcal.default_grid(method, len(result.base_indices))
    assert result.parameter in np.asarray(grid).tolist()
    assert bool(result.identification.converged)
    after = _max_position_error(manipulator, result.identification.params, true, targets)
    assert after <= 0.1 * float(jnp.max(before.position_error))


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
