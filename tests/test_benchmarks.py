"""The benchmark's NumPy/SciPy baseline computes what jaxcal computes, and the runner writes
its outputs. Small problems (the sizes of ``python -m benchmarks --quick``, so that the quick
run below reuses the programs these tests compile)."""

import json
import pathlib
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcal

# benchmarks/ is a folder of the repository, not part of the installed package.
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from benchmarks import baseline, timing, workloads
from benchmarks.__main__ import main

QUICK = workloads.QUICK
ROBOT = jaxcal.get_model("3prs")


def _flat(params):
    return np.asarray(jaxcal.internal.flatten_parameters(params)[0])


def _model(measurement):
    return baseline.MeasurementModel(
        measurement.dof,
        measurement.tool_point,
        measurement.position_std,
        measurement.orientation_std,
    )


@pytest.fixture(scope="module")
def true_params():
    return jaxcal.perturb_parameters(ROBOT.nominal_parameters(), jax.random.PRNGKey(7))


@pytest.fixture(scope="module")
def actuators():
    return workloads.jacobian_poses(QUICK.poses, QUICK.seed)


def test_baseline_uses_jaxcals_nominal_parameters_and_order():
    params = ROBOT.nominal_parameters()
    assert len(jaxcal.parameter_names(params)) == baseline.N_PARAMS
    np.testing.assert_array_equal(baseline.nominal_parameters(), _flat(params))
    names = jaxcal.parameter_names(params)
    unpacked = baseline.unpack(np.arange(baseline.N_PARAMS, dtype=float))
    assert names[int(unpacked["base_point"][1, 2])] == "base_point[1].z"
    assert names[int(unpacked["revolute_axis"][2, 0])] == "revolute_axis[2].azimuth"
    assert names[int(unpacked["platform_joint"][0, 1])] == "platform_joint[0].y"


def test_forward_kinematics_matches_jaxcal(true_params, actuators):
    fk = jaxcal.forward_kinematics(ROBOT, true_params, actuators)
    pose, converged = baseline.forward_kinematics(_flat(true_params), np.asarray(actuators))
    assert converged.all() and bool(jnp.all(fk.converged))
    np.testing.assert_allclose(pose, np.asarray(fk.pose), rtol=0, atol=1e-10)
    # The comparison can tell the geometries apart: the nominal machine is 1e-5 m away.
    nominal, _ = baseline.forward_kinematics(baseline.nominal_parameters(), np.asarray(actuators))
    assert np.max(np.abs(nominal - pose)) > 1e-5
    # And a pose outside the working mode is flagged.
    _, flipped = baseline.forward_kinematics(
        _flat(true_params), np.asarray(actuators)[:1], initial=-baseline.HOME_POSE
    )
    assert not flipped.any()


def test_finite_differences_match_jacfwd(true_params, actuators):
    measurement = jaxcal.Measurement(dof=6, tool_point=ROBOT.measurement_point)
    exact = jaxcal.identification_jacobian(ROBOT, true_params, actuators, measurement)
    approximate, prediction, ok = baseline.finite_difference_jacobian(
        _flat(true_params), np.asarray(actuators), _model(measurement)
    )
    assert ok.all()
    assert approximate.shape == exact.jacobian.shape == (QUICK.poses, 6, 36)
    np.testing.assert_allclose(prediction, np.asarray(exact.prediction), rtol=0, atol=1e-10)
    scale = float(jnp.max(jnp.abs(exact.jacobian)))
    assert np.max(np.abs(approximate - np.asarray(exact.jacobian))) / scale < 1e-5
    # Columns: a subset gives the same columns.
    columns = (0, 8, 35)
    subset, _, _ = baseline.finite_difference_jacobian(
        _flat(true_params), np.asarray(actuators), _model(measurement), columns
    )
    np.testing.assert_allclose(subset, approximate[..., list(columns)], rtol=0, atol=1e-9 * scale)


@pytest.fixture(scope="module")
def problem_6dof():
    return workloads.calibration_problem(QUICK.poses, 6, QUICK.seed)


@pytest.fixture(scope="module")
def least_squares_6dof(problem_6dof):
    measurement, data, _ = problem_6dof
    base = jaxcal.internal.resolve_identified(ROBOT, measurement, "complete")
    return jaxcal.identify(jaxcal.CalibrationProblem(ROBOT, measurement, data, base), jaxcal.internal.make_solver("ls"))


def _predicted(flat, data, measurement):
    return baseline.predict(flat, np.asarray(data.actuators), _model(measurement))[0]


def test_least_squares_matches_jaxcal(problem_6dof, least_squares_6dof):
    measurement, data, _ = problem_6dof
    base = jaxcal.internal.resolve_identified(ROBOT, measurement, "complete")
    ours = least_squares_6dof
    theirs = baseline.identify(
        _flat(ROBOT.nominal_parameters()),
        np.asarray(data.actuators),
        np.asarray(data.measured),
        _model(measurement),
        "ls",
        None,
        base,
    )
    assert bool(ours.converged)
    # Steps of the finite-difference Gauss-Newton stall near 1e-8 (the FD Jacobian's noise
    # through the normal equations), short of the 1e-10 tolerance jaxcal reaches.
    assert theirs.status in ("converged", "max_iterations")
    np.testing.assert_allclose(theirs.params, _flat(ours.params), rtol=0, atol=1e-7)
    np.testing.assert_allclose(
        _predicted(theirs.params, data, measurement),
        _predicted(_flat(ours.params), data, measurement),
        rtol=0,
        atol=1e-10,
    )
    # The calibration did something the comparison can see.
    assert np.max(np.abs(theirs.params - _flat(ROBOT.nominal_parameters()))) > 1e-5


def test_scipy_levenberg_marquardt_matches_jaxcal_least_squares(problem_6dof, least_squares_6dof):
    measurement, data, _ = problem_6dof
    base = jaxcal.internal.resolve_identified(ROBOT, measurement, "complete")
    params, result = baseline.least_squares_lm(
        _flat(ROBOT.nominal_parameters()),
        np.asarray(data.actuators),
        np.asarray(data.measured),
        _model(measurement),
        base,
    )
    assert result.success
    ours = _flat(least_squares_6dof.params)
    # MINPACK's forward differences leave the weakest directions (condition number ~1e5 at 20
    # poses) to ~1e-5; what the parameters predict, and the minimum, agree closely.
    np.testing.assert_allclose(params, ours, rtol=0, atol=5e-5)
    np.testing.assert_allclose(
        _predicted(params, data, measurement),
        _predicted(ours, data, measurement),
        rtol=0,
        atol=1e-8,
    )
    norm = float(least_squares_6dof.final_residual_norm)
    assert abs(np.linalg.norm(result.fun) - norm) < 1e-8 * norm


@pytest.fixture(scope="module")
def problem_5dof():
    measurement, data, _ = workloads.calibration_problem(QUICK.poses, 5, QUICK.seed)
    return measurement, data, jaxcal.internal.resolve_identified(ROBOT, measurement, "complete")


def _baseline_identify(problem, method, parameter, options):
    measurement, data, base = problem
    return baseline.identify(
        _flat(ROBOT.nominal_parameters()),
        np.asarray(data.actuators),
        np.asarray(data.measured),
        _model(measurement),
        method,
        parameter,
        base,
        **options,
    )


def test_tsvd_identification_matches_jaxcal(problem_5dof):
    measurement, data, base = problem_5dof
    options = workloads.fixed_iterations(QUICK.iterations)
    problem = jaxcal.CalibrationProblem(ROBOT, measurement, data, base)
    ours = jaxcal.identify(problem, jaxcal.internal.make_solver("tsvd", QUICK.truncation_rank), **options)
    theirs = _baseline_identify(problem_5dof, "tsvd", QUICK.truncation_rank, options)
    assert int(ours.iterations) == theirs.iterations == QUICK.iterations
    np.testing.assert_allclose(theirs.params, _flat(ours.params), rtol=1e-6, atol=1e-10)
    # k matters: another truncation rank gives other parameters.
    other = _baseline_identify(problem_5dof, "tsvd", QUICK.truncation_rank - 5, options)
    assert np.max(np.abs(other.params - theirs.params)) > 1e-7


def test_ridge_sweep_matches_baseline_ridge(problem_5dof):
    measurement, data, base = problem_5dof
    options = workloads.fixed_iterations(QUICK.iterations)
    mus = np.logspace(-6.0, 1.0, QUICK.grid)  # the quick run's grid size: the same program
    problem = jaxcal.CalibrationProblem(ROBOT, measurement, data, base)
    swept = jaxcal.sweep(problem, jaxcal.internal.Ridge(jnp.asarray(mus)), **options)
    identified = np.asarray(jax.vmap(lambda p: jaxcal.internal.flatten_parameters(p)[0])(swept.params))
    assert np.all(np.asarray(swept.iterations) == QUICK.iterations)
    for mu, ours in zip(mus, identified):
        theirs = _baseline_identify(problem_5dof, "re", mu, options)
        np.testing.assert_allclose(theirs.params, ours, rtol=1e-6, atol=1e-10)
    # Different mu, different answers: the sweep is not one identification repeated.
    assert np.max(np.abs(identified[0] - identified[-1])) > 1e-7


def test_timing_measures_steady_state_and_memory():
    calls = []

    def work():
        calls.append(1)
        return np.ones(250_000)  # 2 MB

    result = timing.measure(work, 3, "numpy")
    assert len(calls) == 1 + 3 + 1  # first, repeats, memory
    assert result["repeats"] == 3 and len(result["times_s"]) == 3
    assert result["min_s"] <= result["median_s"] and result["compile_s"] is None
    assert result["peak_memory_bytes"] >= 2_000_000 and "tracemalloc" in result["memory_method"]
    jitted = timing.measure(lambda: jnp.ones(10) * 2, 2, "jax")
    assert jitted["compile_s"] is not None and jitted["compile_s"] >= 0
    # Short calls get more samples, up to the time asked for.
    assert timing.measure(lambda: time.sleep(0.005), 1, "numpy", min_total_s=0.05)["repeats"] >= 5
    plan = timing.compiled_memory(lambda a: a * 2.0, jnp.ones(1000))
    assert plan["argument_bytes"] == 8000 and plan["output_bytes"] >= 8000  # + equinox's marker
    assert plan["peak_bytes"] >= 16000
    with pytest.raises(ValueError, match="repeats"):
        timing.measure(work, 0, "numpy")
    with pytest.raises(ValueError, match="kind"):
        timing.measure(work, 1, "torch")


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--repeats", "0"], "--repeats: expected a whole number >= 1"),
        (["--repeats", "many"], "--repeats: expected a whole number >= 1"),
        (["--baseline-budget", "-3"], "--baseline-budget: expected a positive number"),
        (["--blas-threads", "0"], "--blas-threads: expected a whole number >= 1"),
        (["--fast"], "unrecognized arguments: --fast"),
        (["--only", "W9"], "--only: expected workloads among W1, W2, W3, W4, W5"),
        (["--only", "W4"], "--only: W4 reuses W1 and W3"),
    ],
)
def test_bad_arguments_are_refused_with_a_message(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


def test_out_must_be_a_folder(tmp_path, capsys):
    target = tmp_path / "results.json"
    target.write_text("{}")
    with pytest.raises(SystemExit) as exit_info:
        main(["--quick", "--out", str(target)])
    assert exit_info.value.code == 2
    assert "is not a folder" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--quick", "--out", str(tmp_path / "missing" / "deeper")])
    assert "does not exist" in capsys.readouterr().err


def test_quick_run_writes_results_table_and_plot(tmp_path, capsys):
    # W5 has a test of its own (below).
    assert main(["--quick", "--only", "W1,W2,W3,W4", "--out", str(tmp_path), "--blas-threads", "default"]) == 0
    printed = capsys.readouterr().out
    assert "W3 SVD floor" in printed and "Targets:" in printed
    results = json.loads((tmp_path / "results.json").read_text())
    assert set(results["workloads"]) == {"W1", "W2", "W3", "W4"}
    assert results["machine"]["cpu_count"] >= 1 and results["machine"]["jax"] == jax.__version__
    w1 = results["workloads"]["W1"]["cases"][0]
    assert (
        w1["jaxcal"]["median_s"] > 0
        and w1["baseline"]["median_s"] > 0
        and w1["jaxcal"]["compile_s"] >= 0
    )
    assert w1["fd_deviation_relative"] < 1e-5
    w3 = results["workloads"]["W3"]
    assert w3["jaxcal"]["all_ran_all_iterations"]
    assert w3["floor"]["svd_count"] == QUICK.grid * QUICK.iterations
    assert w3["floor"]["shape"] == [QUICK.poses * 5, w3["n_base"]]
    assert w3["qr_floor"]["count"] == QUICK.grid * QUICK.iterations
    assert w3["qr_floor"]["shape"] == [QUICK.poses * 5, w3["n_base"] + 1]
    assert w3["over_qr_floor"] == pytest.approx(w3["jaxcal"]["median_s"] / w3["qr_floor"]["median_s"])
    assert "W3 QR floor" in printed
    assert (
        len(results["workloads"]["W4"]["poses"]) >= 2
        and len(results["workloads"]["W4"]["grid"]) >= 2
    )
    assert {t["target"].split()[0] for t in results["targets"]} == {"W1", "W3"}
    assert all(isinstance(t["met"], bool) for t in results["targets"])
    assert (tmp_path / "scaling.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = (tmp_path / "RESULTS.md").read_text()
    assert table.startswith("# Benchmark results") and "| W2 identify |" in table


def test_quick_design_workload(tmp_path, capsys):
    assert main(["--quick", "--only", "w5", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert "W5 plan" in printed and "W5 gradient" in printed and "W1" not in printed
    results = json.loads((tmp_path / "results.json").read_text())
    assert set(results["workloads"]) == {"W5"}
    w5 = results["workloads"]["W5"]
    (plan,) = w5["plans"]
    assert plan["criterion"] == "o1" and plan["optimised"] > plan["random_best"]
    assert plan["jaxcal"]["median_s"] > 0 and plan["jaxcal"]["compile_s"] >= 0
    (gradient,) = w5["gradients"]
    assert gradient["ratio"] == pytest.approx(
        gradient["gradient_timing"]["median_s"] / gradient["index_timing"]["median_s"])
    assert gradient["gradient_norm"] > 0
    assert [t["target"].split()[0] for t in results["targets"]] == ["W5", "W5"]
    assert not (tmp_path / "scaling.png").exists()  # W4's plot
    assert "| W5 gradient |" in (tmp_path / "RESULTS.md").read_text()


def test_compile_accounting_counts_programs_by_function_and_repeats(tmp_path):
    # The recorder reads this JAX's compile messages: each program once, under its function's
    # name, and the same function at the same shapes in a second process counts as built again.
    from benchmarks import compile_accounting

    def record(worker, sizes):
        recorder = compile_accounting._Recorder()
        detach = compile_accounting._attach(recorder)
        try:
            for size in sizes:  # a fresh function object: JAX's in-memory cache misses
                def accounted_function(x):
                    return jnp.sin(x) * 2.0
                jax.jit(accounted_function)(jnp.ones(size)).block_until_ready()
        finally:
            detach()
        compile_accounting._write(recorder, str(tmp_path), worker)

    record("first", [3, 4])
    record("second", [3])
    summary = compile_accounting.summarize(str(tmp_path))
    row = next(line for line in summary.splitlines() if line.startswith("jit(accounted_function)"))
    assert row.split()[1:3] == ["3", "1"]  # three programs, one of them (size 3) again
    assert "2 process(es)" in summary


def test_compile_accounting_refuses_what_it_cannot_read(tmp_path, capsys):
    from benchmarks import compile_accounting

    assert compile_accounting.main([str(tmp_path / "missing")]) == 2
    assert "missing is not a directory" in capsys.readouterr().err
    assert compile_accounting.main([str(tmp_path)]) == 2
    assert "no .json files" in capsys.readouterr().err
    (tmp_path / "gw0.json").write_text('{"programs": []}')
    assert compile_accounting.main([str(tmp_path)]) == 2
    assert "gw0.json is not a file this plugin wrote (KeyError" in capsys.readouterr().err
    assert compile_accounting.main([]) == 2
