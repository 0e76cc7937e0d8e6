"""Iterative identification on synthetic truth: problems, solvers, batches, rules."""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import MODEL_NAMES

import jaxcal
from jaxcal._calibration.parameter_choice import holdout_mask, spectral_curves

N_POSES = 40


def _case(name, dof, seed, noise=True, only=None):
    """A simulated machine of model ``name`` measured under ``dof``: ``(problem, true,
    targets, before)`` with ``before`` the nominal model's output errors."""
    manipulator = jaxcal.get_model(name)
    nominal = manipulator.nominal_parameters()
    true = jaxcal.perturb_parameters(nominal, jax.random.PRNGKey(seed))
    if only is not None:  # errors on the flat entries `only`, none elsewhere
        flat_true, unflatten = jaxcal.internal.flatten_parameters(true)
        flat_nominal, _ = jaxcal.internal.flatten_parameters(nominal)
        keep = jnp.zeros(flat_true.shape, bool).at[jnp.asarray(only)].set(True)
        true = unflatten(jnp.where(keep, flat_true, flat_nominal))
    measurement = jaxcal.Measurement(dof=dof, tool_point=manipulator.measurement_point)
    data, ok = jaxcal.simulate_measurements(
        manipulator, true, measurement, jax.random.PRNGKey(seed + 100), N_POSES, noise=noise
    )
    assert bool(ok)
    targets = jaxcal.task_grid(manipulator, 5)
    before = jaxcal.output_errors(manipulator, nominal, true, targets)
    return jaxcal.CalibrationProblem(manipulator, measurement, data), true, targets, before


def _max_position_error(problem, params, true, targets):
    errors = jaxcal.output_errors(problem.manipulator, params, true, targets)
    assert bool(jnp.all(errors.ok))
    return float(jnp.max(errors.position_error))


def _calibrated_cut_ninety_percent(case, method, rule="gcv"):
    """Calibrate ``case`` (a :func:`_case` tuple) and check it converged and cut the maximum
    position error by at least 90 %; returns the calibration result."""
    problem, true, targets, before = case
    result = jaxcal.calibrate(problem, method=method, rule=rule)
    assert bool(result.identification.converged)
    after = _max_position_error(problem, result.params, true, targets)
    assert after <= 0.1 * float(jnp.max(before.position_error))
    return result


def _flat(params):
    return np.asarray(jaxcal.internal.flatten_parameters(params)[0])


def _entry(tree, i):
    return jax.tree_util.tree_map(lambda a: a[i], tree)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_noise_free_least_squares_recovers_the_truth(name):
    # The 3-PRS's redundancies are exact, so errors on every parameter are recovered up to
    # them. The tracker gets errors on its nominal base set only, so that one stage suffices
    # and the identified values can be compared; test_consistency.py puts errors everywhere.
    manipulator = jaxcal.get_model(name)
    only = None if name == "3prs" else jaxcal.internal.base_parameter_indices(manipulator, 6)
    problem, true, targets, _ = _case(name, 6, 1, noise=False, only=only)
    identification = jaxcal.calibrate(problem, method="ls").identification
    assert bool(identification.converged)
    assert _max_position_error(problem, identification.params, true, targets) < 1e-9
    assert float(identification.final_residual_norm) < 1e-4  # weighted: < 1e-4 std
    if name == "3prs":
        # Up to the redundant combinations: each identified actuator offset carries the
        # error of its base point along the rail.
        nominal = manipulator.nominal_parameters()
        expected = true.actuator_offset + (true.base_point[:, 2] - nominal.base_point[:, 2])
        np.testing.assert_allclose(identification.params.actuator_offset, expected, atol=1e-9)


@pytest.mark.parametrize("dof", [6, 5])
def test_on_every_three_prs_of_a_batch_the_methods_cut_the_error_by_ninety_percent(dof):
    # The claim over eight simulated machines at once (vmapped: the reference study's Monte
    # Carlo, GCV choosing mu and k, the 40 poses and 5^3 targets of the tests below): under
    # 6-DOF every method, under 5-DOF RE and TSVD, cut the maximum position error by 90 % on
    # every machine where they reached a result, and reach one on at least 7 of the 8; LS under
    # 5-DOF reaches none (it diverges or stalls: the paper's finding).
    from jaxcal.study import StudySettings, monte_carlo, trial_keys

    robot = jaxcal.ThreePRS()
    settings = StudySettings(n_poses=N_POSES, max_iterations=20)
    out = monte_carlo(robot, dof, settings, trial_keys(11, robot.name, 8), jaxcal.task_grid(robot, 5))
    before = np.asarray(out.before.max_position_error)
    for method in ("ls", "re", "tsvd") if dof == 6 else ("re", "tsvd"):
        reached = out.has_result(method)
        assert reached.sum() >= 7, (method, out.status[method])
        after = np.asarray(out.errors[method].max_position_error)[reached]
        assert np.all(after <= 0.1 * before[reached]), (method, after / before[reached])
    if dof == 5:
        assert not np.any(out.converged("ls")), out.status["ls"]


@pytest.mark.parametrize("method", ["ls", "re", "tsvd"])
def test_six_dof_all_methods_cut_the_error_by_ninety_percent_on_the_tracker(method):
    # One machine: calibrate's whole flow (two stages, the rule) on the tracker; the claim over
    # many machines is the reference study's (tests/test_study.py, ``jaxcal reproduce``).
    _calibrated_cut_ninety_percent(_case("ru-pus-prs", 6, 2), method)


@pytest.mark.parametrize("method", ["re", "tsvd"])
def test_five_dof_regularised_methods_with_automatic_parameters_cut_ninety_percent_on_the_tracker(method):
    _calibrated_cut_ninety_percent(_case("ru-pus-prs", 5, 3), method)


def test_five_dof_least_squares_on_the_three_prs_is_reported_as_failed():
    problem, _, _, _ = _case("3prs", 5, 3)
    identification = jaxcal.calibrate(problem, method="ls").identification
    assert not bool(identification.converged)
    assert str(jaxcal.internal.status_names(identification.status)) in ("max_iterations", "diverged", "kinematics_failed")
    assert float(identification.initial.condition_number) > 1e12  # the rank deficiency, reported
    # Whatever it reports, the parameters handed back are finite, and explain the data at
    # least as well as the start did (the best iterate).
    assert np.all(np.isfinite(_flat(identification.params)))
    assert float(identification.final_residual_norm) <= float(identification.initial_residual_norm)


@pytest.mark.parametrize("rule", jaxcal.RULES)
@pytest.mark.parametrize("method", ["re", "tsvd"])
def test_every_rule_gives_a_working_calibration_under_five_dof(rule, method):
    # On each of three machines (the programs shared: one shape).
    for seed in (4, 5, 6):
        result = _calibrated_cut_ninety_percent(_case("3prs", 5, seed), method, rule)
        assert result.rule == rule and result.choice.rule == rule
        assert result.parameter in np.asarray(result.choice.grid).tolist()


def test_sweep_equals_the_loop():
    # A batched and a single run (the same arithmetic in another order) stop where the next
    # update would move no parameter by more than step_tolerance: a bound on the update, not on
    # the distance to the fixed point, which along a slowly converging direction is somewhat
    # more. Run them to 1e-12 (m, rad), the smallest the updates' rounding lets them reach
    # (1e-13 is not reached in 40 iterations), and ask for a few tolerances, 3e-12. (Asked for
    # one, they differed by 2.3e-12, in one parameter of 1.7e-4 rad, once the kinematics' tiny
    # products were written out, issue 15.)
    problem, _, _, _ = _case("3prs", 5, 5)
    options = dict(step_tolerance=1e-12, max_iterations=40)
    for method, grid in (("re", jnp.array([1e-9, 1e-6, 1e-3])), ("tsvd", jnp.array([20, 26, 32]))):
        swept = jaxcal.sweep(problem, jaxcal.internal.make_solver(method, grid), **options)
        for i in range(grid.shape[0]):
            single = jaxcal.identify(problem, jaxcal.internal.make_solver(method, grid[i]), **options)
            assert jaxcal.internal.status_names(swept.status)[i] == str(jaxcal.internal.status_names(single.status)) == "converged"
            np.testing.assert_allclose(_flat(_entry(swept.params, i)), _flat(single.params), rtol=0, atol=3e-12)
            np.testing.assert_allclose(swept.final_residual_norm[i], single.final_residual_norm, rtol=1e-10)


def _same_identification(traced, host):
    """Every field of two identifications: the same statuses, iteration counts and NaN
    patterns of the histories; the numbers to rounding (as amplified by least squares' normal
    equations: the 3-PRS's parameters agree to 3e-13 m or rad by LS, 3e-15 by RE, exactly by
    TSVD, when measured)."""
    np.testing.assert_array_equal(jaxcal.internal.status_names(traced.status), jaxcal.internal.status_names(host.status))
    np.testing.assert_array_equal(np.asarray(traced.iterations), np.asarray(host.iterations))
    for field in ("residual_history", "final_residual_norm", "pose_weights"):
        np.testing.assert_allclose(getattr(traced, field), getattr(host, field), rtol=1e-8, err_msg=field)
    # The updates' sizes, m or rad: to a nanometre (LS's intermediate iterates differ by 2e-10).
    np.testing.assert_allclose(traced.step_history, host.step_history, rtol=1e-8, atol=1e-9)
    scale = np.max(np.abs(np.asarray(host.coordinates)))
    np.testing.assert_allclose(traced.coordinates, host.coordinates, rtol=1e-8, atol=1e-9 * scale)
    np.testing.assert_allclose(
        np.asarray(jaxcal.internal.flatten_parameters(traced.params)[0]), np.asarray(jaxcal.internal.flatten_parameters(host.params)[0]),
        rtol=0, atol=1e-12,
    )
    np.testing.assert_allclose(traced.final.singular_values, host.final.singular_values, rtol=1e-8)


@pytest.mark.parametrize("solver", [jaxcal.internal.LeastSquares(), jaxcal.internal.Ridge(1e-6), jaxcal.internal.TruncatedSVD(30)], ids=str)
def test_identify_under_jit_equals_the_host_loop(solver):
    # Called directly, identify loops on the host around the problem's Jacobian program; under
    # jit it is one lax.while_loop. The same iterates, so the same everything.
    problem, _, _, _ = _case("3prs", 6, 5)
    _same_identification(jax.jit(jaxcal.identify)(problem, solver), jaxcal.identify(problem, solver))


def test_the_host_loop_equals_the_traced_one_where_it_fails_robust_and_batched():
    problem, _, _, _ = _case("3prs", 6, 6)
    # A failure: scattered measurements, the first update breaks the kinematics or diverges.
    data = problem.data
    scatter = 0.3 * jax.random.normal(jax.random.PRNGKey(0), data.measured.shape)
    wrecked = problem.with_data(jaxcal.CalibrationData(data.actuators, data.measured + scatter))
    ls = jaxcal.internal.LeastSquares()
    _same_identification(jax.jit(jaxcal.identify)(wrecked, ls), jaxcal.identify(wrecked, ls))
    # Stopped at max_iterations (the best iterate handed back).
    short = functools.partial(jaxcal.identify, max_iterations=2, step_tolerance=0.0)
    _same_identification(jax.jit(short)(problem, jaxcal.internal.TruncatedSVD(33)), short(problem, jaxcal.internal.TruncatedSVD(33)))
    # A robust loss: the re-weighting steps inside the updates.
    robust = jaxcal.CalibrationProblem(problem.manipulator, problem.measurement, problem.data, robust="huber")
    tsvd = jaxcal.internal.TruncatedSVD(33)
    _same_identification(jax.jit(jaxcal.identify)(robust, tsvd), jaxcal.identify(robust, tsvd))
    # A batch whose lanes stop at different updates, and a sweep.
    problems = jaxcal.internal.stack_problems([problem, wrecked, problem])
    solvers = jaxcal.internal.stack_solvers([jaxcal.internal.TruncatedSVD(30), ls, jaxcal.internal.Ridge(1e-3)])
    _same_identification(eqx.filter_jit(jaxcal.identify_batch)(problems, solvers), jaxcal.identify_batch(problems, solvers))
    grid = jaxcal.internal.Ridge(jnp.asarray([1e-8, 1e-4, 1.0]))
    _same_identification(eqx.filter_jit(jaxcal.sweep)(problem, grid), jaxcal.sweep(problem, grid))


def test_monte_carlo_over_keys_equals_the_loop():
    manipulator = jaxcal.ThreePRS()
    measurement = jaxcal.Measurement(dof=6, tool_point=manipulator.measurement_point)
    identified = jaxcal.internal.resolve_identified(manipulator, measurement, "complete")
    solver = jaxcal.internal.TruncatedSVD(len(identified))

    def trial(key):
        error_key, data_key = jax.random.split(key)
        true = jaxcal.perturb_parameters(manipulator.nominal_parameters(), error_key)
        data, _ = jaxcal.simulate_measurements(manipulator, true, measurement, data_key, 30)
        problem = jaxcal.CalibrationProblem(manipulator, measurement, data, identified)
        return jaxcal.identify(problem, solver).final_residual_norm

    keys = jax.random.split(jax.random.PRNGKey(9), 3)
    batched = jax.jit(jax.vmap(trial))(keys)
    looped = [jax.jit(trial)(k) for k in keys]
    np.testing.assert_allclose(batched, looped, rtol=1e-10)


def test_divergence_is_reported_with_the_starting_parameters():
    # Measurements scattered by 0.3 m cannot be fitted: the first update runs the geometry
    # into poses that forward kinematics cannot close. That is a result (status), not an
    # exception or NaNs, and the parameters handed back are the best iterate: the start.
    problem, _, _, _ = _case("3prs", 6, 6)
    data = problem.data
    scatter = 0.3 * jax.random.normal(jax.random.PRNGKey(0), data.measured.shape)
    wrecked = problem.with_data(jaxcal.CalibrationData(data.actuators, data.measured + scatter))
    result = jaxcal.identify(wrecked, jaxcal.internal.LeastSquares())
    assert bool(result.diverged) and not bool(result.converged)
    assert str(jaxcal.internal.status_names(result.status)) in ("diverged", "kinematics_failed")
    np.testing.assert_array_equal(_flat(result.params), _flat(problem.manipulator.nominal_parameters()))
    assert int(result.iterations) == 0
    np.testing.assert_allclose(result.final_residual_norm, result.initial_residual_norm)
    with pytest.raises(jaxcal.IdentificationError, match="ended with (diverged|kinematics_failed)") as raised:
        jaxcal.identify(wrecked, jaxcal.internal.LeastSquares(), throw=True)
    assert raised.value.result is not None and not bool(raised.value.result.converged)


def test_throw_works_under_jit_and_vmap():
    # Traced, the convergence check is part of the program (eqx.error_if): it raises when the
    # program runs.
    problem, _, _, _ = _case("3prs", 6, 6)
    data = problem.data
    scatter = 0.3 * jax.random.normal(jax.random.PRNGKey(0), data.measured.shape)
    wrecked = problem.with_data(jaxcal.CalibrationData(data.actuators, data.measured + scatter))
    run = jax.jit(lambda p: jaxcal.identify(p, jaxcal.internal.LeastSquares(), throw=True).final_residual_norm)
    np.testing.assert_allclose(run(problem), jaxcal.identify(problem, jaxcal.internal.LeastSquares()).final_residual_norm,
                               rtol=1e-10)
    with pytest.raises(Exception, match="identification did not converge"):
        jax.block_until_ready(run(wrecked))
    # Under vmap too: one failed entry of the batch raises.
    batched = jax.jit(jax.vmap(lambda p: jaxcal.identify(p, jaxcal.internal.LeastSquares(), throw=True).converged))
    with pytest.raises(Exception, match="identification did not converge"):
        jax.block_until_ready(batched(jaxcal.internal.stack_problems([problem, wrecked])))


def test_a_failed_identification_returns_its_best_iterate():
    # Two updates only: the iteration stops at max_iterations, and what it hands back is the
    # iterate of smallest residual norm, whose norm the history records.
    problem, _, _, _ = _case("3prs", 6, 7)
    result = jaxcal.identify(problem, jaxcal.internal.TruncatedSVD(33), max_iterations=2, step_tolerance=0.0)
    assert str(jaxcal.internal.status_names(result.status)) == "max_iterations"
    history = np.asarray(result.residual_history)
    assert float(result.final_residual_norm) == pytest.approx(np.nanmin(history), rel=1e-12)
    check = problem.linearise(problem.coordinates(result.params))
    assert float(check.residual_norm) == pytest.approx(float(result.final_residual_norm), rel=1e-9)
    with pytest.raises(jaxcal.IdentificationError, match="max_iterations"):
        jaxcal.calibrate(problem, "tsvd", 33, max_iterations=2, step_tolerance=0.0, throw=True)


def test_history_records_every_iteration():
    problem, _, _, _ = _case("3prs", 6, 7)
    result = jaxcal.identify(problem, jaxcal.internal.TruncatedSVD(33), max_iterations=12)
    n = int(result.iterations)
    assert 1 <= n < 12 and bool(result.converged)
    history = np.asarray(result.residual_history)
    assert np.all(np.isfinite(history[: n + 1])) and np.all(np.isnan(history[n + 1 :]))
    assert history[n] < history[0]
    steps = np.asarray(result.step_history)
    assert np.all(np.isfinite(steps[:n])) and np.all(np.isnan(steps[n:]))
    # Converged: the update the last iterate would make moves no parameter by 1e-10 (m, rad).
    assert float(jnp.max(jnp.abs(result.final.step / problem.column_scale))) <= 1e-10


def test_bad_calibration_arguments_are_named():
    problem, _, _, _ = _case("3prs", 6, 8)
    with pytest.raises(jaxcal.JaxcalInputError, match="unknown method 'svd'"):
        jaxcal.calibrate(problem, method="svd")
    with pytest.raises(jaxcal.JaxcalInputError, match="unknown rule 'aic'"):
        jaxcal.calibrate(problem, method="re", rule="aic")
    with pytest.raises(jaxcal.JaxcalInputError, match=r"truncation rank k must lie in \[1, 33\]"):
        jaxcal.calibrate(problem, method="tsvd", parameter=40)
    with pytest.raises(jaxcal.JaxcalInputError, match="whole number, got 2.5"):
        jaxcal.calibrate(problem, method="tsvd", parameter=2.5)
    with pytest.raises(jaxcal.JaxcalInputError, match="must be a number, got True"):
        jaxcal.calibrate(problem, method="re", parameter=True)
    with pytest.raises(jaxcal.JaxcalInputError, match="mu must be a finite number >= 0"):
        jaxcal.calibrate(problem, method="re", parameter=-1.0)
    with pytest.raises(jaxcal.JaxcalInputError, match="least squares has no parameter"):
        jaxcal.calibrate(problem, method="ls", parameter=3)
    with pytest.raises(jaxcal.JaxcalInputError, match="max_iterations must be an integer >= 1"):
        jaxcal.calibrate(problem, method="ls", max_iterations=0)
    with pytest.raises(jaxcal.JaxcalInputError, match=r"shape \(40, 5\)"):
        jaxcal.CalibrationProblem(problem.manipulator, jaxcal.Measurement(dof=5), problem.data)


def test_one_batch_of_mixed_solvers_equals_separate_identifications():
    problem, _, _, _ = _case("3prs", 6, 10)
    solvers = [jaxcal.internal.LeastSquares(), jaxcal.internal.Ridge(1e-6), jaxcal.internal.TruncatedSVD(30)]
    batch = jaxcal.identify_batch(jaxcal.internal.repeat_problem(problem, 3), jaxcal.internal.stack_solvers(solvers))
    for i, solver in enumerate(solvers):
        single = jaxcal.identify(problem, solver)
        np.testing.assert_allclose(_flat(_entry(batch.params, i)), _flat(single.params), rtol=0, atol=1e-12)
        assert jaxcal.internal.status_names(batch.status)[i] == str(jaxcal.internal.status_names(single.status)) == "converged"
        assert int(batch.iterations[i]) == int(single.iterations)


def test_a_batch_run_in_chunks_equals_the_batch_in_one_call():
    # 5 entries in chunks of 2: two full chunks and one padded with copies of the last entry.
    # Least squares diverges on this 5-DOF problem, so the chunks stop after different numbers
    # of updates; every entry must still be what the one-call batch gives.
    problem, _, _, _ = _case("3prs", 5, 10)
    solvers = jaxcal.internal.stack_solvers([jaxcal.internal.LeastSquares(), jaxcal.internal.Ridge(jnp.asarray([1e-8, 1e-3])),
                                    jaxcal.internal.TruncatedSVD(jnp.asarray([20, 28]))])
    problems = jaxcal.internal.repeat_problem(problem, 5)
    whole = jaxcal.identify_batch(problems, solvers, max_iterations=8)
    chunked = jaxcal.identify_batch(problems, solvers, max_iterations=8, chunk_size=2)
    assert chunked.iterations.shape == (5,)
    assert list(jaxcal.internal.status_names(chunked.status)) == list(jaxcal.internal.status_names(whole.status))
    assert "converged" in set(jaxcal.internal.status_names(whole.status)) != {"converged"}
    np.testing.assert_array_equal(chunked.iterations, whole.iterations)
    np.testing.assert_allclose(_flat(chunked.params), _flat(whole.params), rtol=0, atol=1e-12)
    # A stack without least squares runs the program of one with it: the same steps.
    no_ls = jaxcal.internal.stack_solvers([jaxcal.internal.TruncatedSVD(jnp.asarray([20, 28]))])
    np.testing.assert_allclose(
        _flat(jaxcal.identify_batch(jaxcal.internal.repeat_problem(problem, 2), no_ls, max_iterations=8, chunk_size=4).params),
        _flat(_entry(whole.params, slice(3, 5))), rtol=0, atol=1e-12)
    for bad in (0, 2.5, True):
        with pytest.raises(jaxcal.JaxcalInputError, match="chunk_size must be a positive integer"):
            jaxcal.identify_batch(problems, solvers, chunk_size=bad)


def test_a_batch_of_problems_equals_problems_built_one_by_one():
    problem, true, _, _ = _case("3prs", 6, 10)
    keys = jax.random.split(jax.random.PRNGKey(3), 2)
    measurement, manipulator = problem.measurement, problem.manipulator
    data = [jaxcal.simulate_measurements(manipulator, true, measurement, k, N_POSES)[0] for k in keys]
    batched_data = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *data)
    batch = jaxcal.problem_batch(manipulator, measurement, batched_data, problem.identified)
    stacked = jaxcal.internal.stack_problems([jaxcal.CalibrationProblem(manipulator, measurement, d) for d in data])
    np.testing.assert_allclose(batch.initial.jacobian, stacked.initial.jacobian, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(batch.column_scale, stacked.column_scale, rtol=1e-13)


def test_holdout_by_zero_row_weights_equals_the_training_subset():
    problem, _, _, _ = _case("3prs", 5, 11)
    train, _ = holdout_mask(problem.data.n_poses)
    solver = jaxcal.internal.TruncatedSVD(30)
    masked = jaxcal.identify(problem.with_data(problem.data.masked(train)), solver)
    subset = jaxcal.identify(problem.with_data(problem.data.subset(np.flatnonzero(train))), solver)
    np.testing.assert_allclose(_flat(masked.params), _flat(subset.params), rtol=0, atol=1e-12)
    np.testing.assert_allclose(masked.final_residual_norm, subset.final_residual_norm, rtol=1e-10)


def test_rules_read_from_the_pilot_equal_an_explicit_linearisation():
    # rule_curves works in the SVD coordinates the pilot's last iteration left; here the same
    # problem is built by hand: the problem linearised at the pilot's parameters (columns
    # scaled at the start), right-hand side r + J x, its SVD in NumPy.
    problem, _, _, _ = _case("3prs", 5, 12)
    pilot = jaxcal.identify(problem, jaxcal.internal.TruncatedSVD(32))
    assert bool(pilot.converged)
    linear = problem.linearise(pilot.coordinates)
    jacobian = np.asarray(linear.jacobian)
    rhs = np.asarray(linear.residual) + jacobian @ np.asarray(pilot.coordinates)
    u, s, _ = np.linalg.svd(jacobian, full_matrices=False)
    beta = u.T @ rhs
    outside = rhs @ rhs - beta @ beta
    for method, grid in (("re", jnp.logspace(-12, 0, 7)), ("tsvd", jnp.arange(1, 34))):
        curves = jaxcal.internal.rule_curves(pilot, method, grid, problem.n_rows)
        if method == "re":
            filters = s**2 / (s**2 + np.asarray(grid)[:, None])
        else:
            filters = (np.arange(s.size) < np.asarray(grid)[:, None]).astype(float)
        rho, eta, _ = spectral_curves(s, beta, outside, filters)
        # Keeping the direction below the numerical rank (k = 33) is rounding noise, which
        # the rules never choose: compare the rest.
        keep = slice(None) if method == "re" else slice(0, 32)
        np.testing.assert_allclose(curves.residual_norm[keep], np.sqrt(rho)[keep], rtol=1e-9)
        np.testing.assert_allclose(curves.solution_norm[keep], np.sqrt(eta)[keep], rtol=1e-7)
        if method == "tsvd":
            assert int(curves.numerical_rank) == 32 and not bool(curves.allowed[32])


def test_the_rules_vmap_over_pilots():
    problem, _, _, _ = _case("3prs", 5, 12)
    grid = jnp.logspace(-12, 0, 7)
    pilots = jaxcal.sweep(problem, jaxcal.internal.TruncatedSVD(jnp.array([30, 32])))
    batched = jax.vmap(lambda p: jaxcal.internal.rule_curves(p, "re", grid, problem.n_rows))(pilots)
    for i in range(2):
        single = jaxcal.internal.rule_curves(_entry(pilots, i), "re", grid, problem.n_rows)
        np.testing.assert_allclose(batched.residual_norm[i], single.residual_norm, rtol=1e-12)
        assert int(batched.gcv[i]) == int(single.gcv)


def test_uncertainty_reads_the_last_linearisation():
    # The standard errors from the identification's own SVD equal those of the covariance
    # formula evaluated on a fresh Jacobian at the identified parameters.
    problem, _, _, _ = _case("3prs", 6, 14)
    result = jaxcal.calibrate(problem, "tsvd", 31)
    uncertainty = jaxcal.parameter_uncertainty(problem, result.identification)
    linear = problem.linearise(result.identification.coordinates)
    j = np.asarray(linear.jacobian)
    u, s, vt = np.linalg.svd(j, full_matrices=False)
    f = (np.arange(s.size) < 31).astype(float)
    sigma2 = float(linear.residual_norm) ** 2 / (int(problem.n_rows) - 31)
    scale = np.asarray(problem.column_scale)
    cov = sigma2 * (vt.T * (f / s) ** 2) @ vt / np.outer(scale, scale)
    np.testing.assert_allclose(uncertainty.standard_errors, np.sqrt(np.diag(cov)), rtol=1e-7)
    assert uncertainty.residual_variance == pytest.approx(sigma2, rel=1e-9)
    assert 0.5 < uncertainty.residual_variance < 2.0  # the stated noise std is the true one
    for pair in uncertainty.correlations:
        assert abs(pair.correlation) >= uncertainty.correlation_threshold
        a, b = uncertainty.names.index(pair.a), uncertainty.names.index(pair.b)
        assert pair.correlation == pytest.approx(cov[a, b] / np.sqrt(cov[a, a] * cov[b, b]), rel=1e-6)


def test_identify_takes_the_method_names_calibrate_takes():
    # One vocabulary: identify(problem, "re", mu) is identify(problem, Ridge(mu)), to the bit.
    problem, _, _, _ = _case("3prs", 6, 3)
    for name, parameter, solver in (("re", 1e-3, jaxcal.internal.Ridge(1e-3)),
                                    ("tsvd", 20, jaxcal.internal.TruncatedSVD(20)),
                                    ("ls", None, jaxcal.internal.LeastSquares())):
        by_name, by_object = jaxcal.identify(problem, name, parameter), jaxcal.identify(problem, solver)
        assert by_name.converged
        np.testing.assert_array_equal(by_name.coordinates, by_object.coordinates)
    with pytest.raises(jaxcal.JaxcalInputError, match="'ls' has no parameter"):
        jaxcal.identify(problem, "ls", 1e-3)
    with pytest.raises(jaxcal.JaxcalInputError, match="needs its parameter"):
        jaxcal.identify(problem, "re")
    with pytest.raises(jaxcal.JaxcalInputError, match="unknown method"):
        jaxcal.identify(problem, "svd", 3)
    with pytest.raises(jaxcal.JaxcalInputError, match="carries its own parameter"):
        jaxcal.identify(problem, jaxcal.internal.Ridge(1e-3), 1e-2)


def test_sweep_and_batches_take_method_names_too():
    problem, _, _, _ = _case("3prs", 6, 3)
    mus = jnp.asarray([1e-6, 1e-3])
    by_name, by_object = jaxcal.sweep(problem, "re", mus), jaxcal.sweep(problem, jaxcal.internal.Ridge(mus))
    np.testing.assert_array_equal(by_name.coordinates, by_object.coordinates)
    problems = jaxcal.internal.repeat_problem(problem, 2)
    ls_by_name = jaxcal.identify_batch(problems, "ls")
    ls_by_object = jaxcal.identify_batch(problems, jaxcal.internal.stack_solvers([jaxcal.internal.LeastSquares()] * 2))
    np.testing.assert_array_equal(ls_by_name.coordinates, ls_by_object.coordinates)
    with pytest.raises(jaxcal.JaxcalInputError, match="no parameter to sweep"):
        jaxcal.sweep(problem, "ls")
    with pytest.raises(jaxcal.JaxcalInputError, match="needs its parameters"):
        jaxcal.identify_batch(problems, "tsvd")
