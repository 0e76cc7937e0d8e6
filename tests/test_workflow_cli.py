"""simulate -> calibrate -> evaluate on the command line, and its file handling."""

import json

import pytest

from conftest import run_cli as run
from jaxcal.cli import main




@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    directory = tmp_path_factory.mktemp("workflow")
    meas, truth = directory / "meas.csv", directory / "truth.json"
    assert main(["simulate", "--model", "3prs", "--dof", "5", "--poses", "40", "--seed", "3",
                 "--out", str(meas), "--truth", str(truth)]) == 0
    return directory, meas, truth


def test_simulate_writes_a_documented_csv_and_the_truth(simulated):
    _, meas, truth = simulated
    lines = meas.read_text().splitlines()
    header = next(line for line in lines if not line.startswith("#"))
    assert header == "q0[m],q1[m],q2[m],x[m],y[m],z[m],alpha[rad],beta[rad]"
    assert "# model: 3prs" in lines
    assert sum(1 for line in lines if line and not line.startswith("#")) == 41
    payload = json.loads(truth.read_text())
    assert payload["model"] == "3prs" and len(payload["parameters"]) == 36


@pytest.mark.parametrize("method", ["tsvd", "re"])
def test_calibrate_then_evaluate_cuts_the_error(capsys, simulated, method):
    directory, meas, truth = simulated
    result = directory / f"result-{method}.json"
    code, _, err = run(capsys, "calibrate", meas, "--model", "3prs", "--method", method, "--out", result)
    assert code == 0, err
    payload = json.loads(result.read_text())
    diagnostics = payload["diagnostics"]
    assert diagnostics["converged"] and diagnostics["status"] == "converged"
    for key in ("rank", "condition_number", "residual_norm_before", "residual_norm_after", "iterations"):
        assert key in diagnostics
    assert payload["rule"] == "gcv" and payload["parameter"] is not None
    assert diagnostics["residual_norm_after"] < diagnostics["residual_norm_before"]
    code, out, _ = run(capsys, "evaluate", "--model", "3prs", "--params", result, "--truth", truth, "--json")
    assert code == 0
    errors = json.loads(out)
    assert errors["after"]["max_position_error_m"] < 0.1 * errors["before"]["max_position_error_m"]


def test_least_squares_under_five_dof_fails_without_handing_out_parameters(capsys, simulated):
    directory, meas, truth = simulated
    result = directory / "ls.json"
    code, _, err = run(capsys, "calibrate", meas, "--model", "3prs", "--method", "ls", "--out", result)
    assert code == 1 and "no identified parameters" in err
    payload = json.loads(result.read_text())
    assert "identified_parameters" not in payload and not payload["diagnostics"]["converged"]
    assert "best_iterate_parameters" in payload
    code, _, err = run(capsys, "evaluate", "--model", "3prs", "--params", result, "--truth", truth)
    assert code == 2 and "the identification did not converge (" in err


def test_outputs_are_not_overwritten_without_force(capsys, simulated):
    directory, meas, truth = simulated
    before = meas.read_text()
    code, _, err = run(capsys, "simulate", "--model", "3prs", "--poses", "5", "--out", meas, "--truth", truth)
    assert code == 2 and "exists; pass --force" in err
    assert meas.read_text() == before


def test_evaluate_rejects_a_file_for_another_model(capsys, simulated):
    _, _, truth = simulated
    code, _, err = run(capsys, "evaluate", "--model", "ru-pus-prs", "--params", truth, "--truth", truth)
    assert code == 2 and "is for model '3prs', not 'ru-pus-prs'" in err


def test_evaluate_checks_a_calibration_on_held_out_measurements(tmp_path, capsys):
    # 30 simulated poses: 24 calibrate, the other 6 (held out, the same machine) check the
    # result: after calibration their residuals are about the noise (RMS in noise std near 1),
    # before it over a hundred times that.
    code, _, err = run(capsys, "simulate", "--model", "3prs", "--dof", "6", "--poses", 30, "--seed", 7,
                       "--out", tmp_path / "all.csv", "--truth", tmp_path / "truth.json")
    assert code == 0, err
    lines = (tmp_path / "all.csv").read_text().splitlines()
    header = [line for line in lines if line.startswith("#")]
    body = [line for line in lines if not line.startswith("#")]
    (tmp_path / "cal.csv").write_text("\n".join(header + body[:25]) + "\n")
    (tmp_path / "held.csv").write_text("\n".join(header + body[:1] + body[25:]) + "\n")
    code, _, err = run(capsys, "calibrate", tmp_path / "cal.csv", "--model", "3prs", "--out", tmp_path / "r.json")
    assert code == 0, err
    code, out, err = run(capsys, "evaluate", "--model", "3prs", "--params", tmp_path / "r.json",
                         "--measurements", tmp_path / "held.csv", "--json")
    assert code == 0, err
    payload = json.loads(out)
    assert payload["poses"] == 6 and payload["components"] == ["x", "y", "z", "alpha", "beta", "gamma"]
    assert payload["after"]["rms_in_noise_std"] < 3 < 30 < payload["before"]["rms_in_noise_std"]
    for argv in ([], ["--truth", tmp_path / "truth.json", "--measurements", tmp_path / "held.csv"]):
        code, _, err = run(capsys, "evaluate", "--model", "3prs", "--params", tmp_path / "r.json", *argv)
        assert code == 2 and "one of the two" in err
    framed = tmp_path / "framed.csv"
    framed.write_text("# frame: instrument\n" + "\n".join(lines) + "\n")
    code, _, err = run(capsys, "evaluate", "--model", "3prs", "--params", tmp_path / "r.json", "--measurements", framed)
    assert code == 2 and "base frame" in err
