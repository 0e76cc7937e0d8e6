"""Robust identification against blunders (issue 16): a 1 mm jump planted in 2 of 60 rows.

The robust result's output error stays within 20 % of the clean data's, plain LS and TSVD
degrade, the rows found are the planted ones; on clean data robust equals plain within noise;
the robust loop vmaps; the CLI lists the planted rows' file lines under "outliers".
"""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcal
from conftest import run_cli
from jaxcal.cli import main

PLANTED = (7, 41)  # pose indices (0-based) that get a 1 mm jump in z
K = 26  # a fixed TSVD rank (GCV picks 26-28 on these data), so no rule sweep is compiled


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    """A simulated 3-PRS 6-DOF campaign of 60 poses, clean and with two blunders, as files."""
    folder = tmp_path_factory.mktemp("robust")
    clean, truth = folder / "meas.csv", folder / "truth.json"
    code = main(["simulate", "--model", "3prs", "--dof", "6", "--poses", "60", "--seed", "1",
                            "--out", str(clean), "--truth", str(truth)])
    assert code == 0
    lines = clean.read_text().splitlines()
    robot = jaxcal.get_model("3prs")
    file = jaxcal.io.read_measurements(str(clean), robot)
    planted_lines = [file.lines[k] for k in PLANTED]
    header = next(line for line in lines if not line.startswith("#")).split(",")
    z = [i for i, c in enumerate(header) if c.startswith("z[")][0]
    for line in planted_lines:
        cells = lines[line - 1].split(",")
        cells[z] = repr(float(cells[z]) + 1e-3)
        lines[line - 1] = ",".join(cells)
    dirty = folder / "dirty.csv"
    dirty.write_text("\n".join(lines) + "\n")
    return {
        "robot": robot, "folder": folder, "clean": clean, "dirty": dirty, "truth": truth,
        "planted_lines": planted_lines,
    }


def _problem(campaign, which, robust=None):
    robot = campaign["robot"]
    file = jaxcal.io.read_measurements(str(campaign[which]), robot)
    return jaxcal.CalibrationProblem(robot, file.measurement(robot), file.data, robust=robust)


def _error(campaign, params):
    robot = campaign["robot"]
    true = jaxcal.io.read_parameters(str(campaign["truth"]), robot)
    stats = jaxcal.output_errors(robot, params, true, jaxcal.task_grid(robot, 5)).statistics()
    return float(stats.max_position_error)


SOLVERS = {"ls": jaxcal.internal.LeastSquares(), "tsvd": jaxcal.internal.TruncatedSVD(K)}
# Each (loss, solver) pair compiles its own loop: Tukey with TSVD only, to keep the test short.
CASES = [("huber", "ls"), ("huber", "tsvd"), ("tukey", "tsvd")]


@pytest.fixture(scope="module")
def results(campaign):
    out = {}
    for which in ("clean", "dirty"):
        for robust in (None, "huber", "tukey"):
            problem = _problem(campaign, which, robust)
            for method, solver in SOLVERS.items():
                if (robust, method) not in CASES and robust is not None:
                    continue
                result = jaxcal.identify(problem, solver, max_iterations=jaxcal.internal.ROBUST_MAX_ITERATIONS)
                out[which, robust, method] = (problem, result)
    return out


@pytest.mark.parametrize("robust, method", CASES)
def test_robust_finds_the_planted_blunders_and_keeps_the_clean_accuracy(campaign, results, robust, method):
    clean = _error(campaign, results["clean", None, method][1].params)
    plain = _error(campaign, results["dirty", None, method][1].params)
    problem, result = results["dirty", robust, method]
    assert bool(result.converged)
    robust_error = _error(campaign, result.params)
    assert robust_error <= 1.2 * clean, (robust_error, clean)
    assert plain > 3 * clean  # the blunders pull the plain fit far: it degrades
    report = jaxcal.internal.pose_residuals(problem, result)
    assert report.outliers == PLANTED
    assert np.all(np.abs(report.residuals[list(PLANTED), 2] - 1e-3) < 5e-5)  # the 1 mm jump, seen as it is


@pytest.mark.parametrize("robust, method", CASES)
def test_robust_equals_plain_on_clean_data_within_noise(campaign, results, robust, method):
    plain_problem, plain = results["clean", None, method]
    problem, result = results["clean", robust, method]
    assert bool(result.converged) and bool(plain.converged)
    assert jaxcal.internal.pose_residuals(problem, result).outliers == ()
    # The same parameters within their standard errors (the robust fit re-weights a few poses).
    uncertainty = jaxcal.parameter_uncertainty(plain_problem, plain)
    difference = np.asarray(plain_problem.coordinates(result.params) - plain.coordinates) / np.asarray(
        plain_problem.column_scale
    )
    assert np.all(np.abs(difference) <= 1.0 * uncertainty.standard_errors + 1e-12)
    assert abs(_error(campaign, result.params) - _error(campaign, plain.params)) < 2e-6


def test_robust_identification_vmaps(campaign, results):
    problem, _ = results["dirty", "huber", "ls"]
    batch = jaxcal.identify_batch(
        jaxcal.internal.repeat_problem(problem, 2), jaxcal.internal.stack_solvers([SOLVERS["ls"], SOLVERS["tsvd"]]),
        max_iterations=jaxcal.internal.ROBUST_MAX_ITERATIONS,
    )
    for i, method in enumerate(SOLVERS):
        single = results["dirty", "huber", method][1]
        assert bool(batch.converged[i])
        np.testing.assert_allclose(batch.coordinates[i], single.coordinates, atol=1e-8)
        np.testing.assert_array_equal(np.asarray(batch.pose_weights[i]) < 0.5, np.asarray(single.pose_weights) < 0.5)


def test_robust_loss_weights():
    huber, tukey = jaxcal.RobustLoss("huber"), jaxcal.RobustLoss("tukey")
    u = jnp.array([0.0, 1.0, 1.345, 2.69, 4.685, 10.0])
    np.testing.assert_allclose(huber.weight(u), [1, 1, 1, 0.5, 1.345 / 4.685, 0.1345])
    np.testing.assert_allclose(tukey.weight(u)[jnp.array([0, 4, 5])], [1, 0, 0])
    assert float(tukey.weight(jnp.array(4.685 * np.sqrt(1 - np.sqrt(0.5))))) == pytest.approx(0.5)
    with pytest.raises(jaxcal.JaxcalInputError, match="unknown robust loss"):
        jaxcal.RobustLoss("cauchy")
    # MAD scale: consistent for Gaussian noise of the stated std (u's median = 1 at scale 1).
    residual = jax.random.normal(jax.random.PRNGKey(0), (20000, 6))
    _, scale = huber.standardised(residual, jnp.ones(20000, bool))
    assert float(scale) == pytest.approx(1.0, abs=0.02)


def test_cli_lists_the_planted_rows_as_outliers(campaign, results, capsys):
    out = campaign["folder"] / "result.json"
    code, stdout, stderr = run_cli(capsys, "calibrate", campaign["dirty"], "--model", "3prs", "--method", "tsvd",
                                   "--param", K, "--robust", "huber", "--out", out)
    assert code == 0, stderr
    payload = json.loads(out.read_text())
    assert [o["line"] for o in payload["outliers"]] == campaign["planted_lines"]
    for outlier in payload["outliers"]:
        assert outlier["position_residual_um"] == pytest.approx(1000, abs=50)
        assert outlier["orientation_residual_urad"] < 200
        assert outlier["residual"]["z_um"] == pytest.approx(1000, abs=50)
    assert payload["robust"]["loss"] == "huber" and payload["robust"]["scale"] == "mad"
    assert "2 outlier(s) down-weighted, lines " + ", ".join(map(str, campaign["planted_lines"])) in stdout
    code, stdout, _ = run_cli(capsys, "evaluate", "--model", "3prs", "--params", out, "--truth", campaign["truth"],
                              "--points-per-axis", 5, "--json")
    assert code == 0
    after = json.loads(stdout)["after"]["max_position_error_m"]
    assert after <= 1.2 * _error(campaign, results["clean", None, "tsvd"][1].params)


@pytest.mark.parametrize("size", [1e-3, 1e-2])
def test_a_rule_chooses_on_the_clean_data_over_twenty_realisations(size):
    # 3-PRS, 6-DOF, 64 poses, two blunders of `size` m in random directions, TSVD by GCV:
    # Huber's result within 20 % of the clean data's at the median of 20 realisations, and the
    # planted rows the ones found in each. (Chosen on the contaminated problem, GCV picked
    # k = 6-16 in 3 of 20 at 10 mm, 40-190 um; at k = 30-33 from the nominal start, the robust
    # iteration broke the kinematics in 3 of 20.)
    robot = jaxcal.ThreePRS()
    measurement = jaxcal.Measurement(dof=6, tool_point=robot.measurement_point)
    targets = jaxcal.task_grid(robot, 5)
    ratios = []
    for seed in range(20):
        error_key, data_key, blunder_key = jax.random.split(jax.random.PRNGKey(100 + seed), 3)
        true = jaxcal.perturb_parameters(robot.nominal_parameters(), error_key)
        data, _ = jaxcal.simulate_measurements(robot, true, measurement, data_key, 64)
        dirty, rows = jaxcal.internal.plant_blunders(data, blunder_key, 2, size)
        clean = jaxcal.calibrate(jaxcal.CalibrationProblem(robot, measurement, data), "tsvd")
        robust = jaxcal.calibrate(jaxcal.CalibrationProblem(robot, measurement, dirty, robust="huber"), "tsvd")
        assert bool(clean.identification.converged) and bool(robust.identification.converged), seed
        weights = np.asarray(robust.identification.pose_weights)
        assert set(np.flatnonzero(weights < 0.5).tolist()) == set(np.asarray(rows).tolist()), seed

        def error(result):
            return float(jaxcal.output_errors(robot, result.params, true, targets).statistics().max_position_error)

        ratios.append(error(robust) / error(clean))
    assert np.median(ratios) <= 1.2, ratios


def test_a_robust_fit_that_rejects_most_poses_is_a_failure(campaign, capsys, tmp_path):
    # The stated noise std as the scale, from the nominal start (0.1 mm of geometric error
    # against 5 um of noise): every pose is an outlier at once, the iteration stops with
    # nothing left to fit. That is a failure (status, exit 1, no parameters), not a result.
    out = tmp_path / "rejected.json"
    code, _, err = run_cli(capsys, "calibrate", campaign["clean"], "--model", "3prs", "--robust", "tukey",
                           "--robust-scale", "stated", "--out", out)
    assert code == 1 and "robust_rejected_most" in err, err
    result = json.loads(out.read_text())
    assert result["diagnostics"]["status"] == "robust_rejected_most"
    assert not result["diagnostics"]["converged"]
    assert "identified_parameters" not in result or not result["identified_parameters"]
    # With the median scale (the default) the same data calibrate.
    code, _, err = run_cli(capsys, "calibrate", campaign["clean"], "--model", "3prs", "--robust", "tukey",
                           "--out", tmp_path / "kept.json")
    assert code == 0, err
