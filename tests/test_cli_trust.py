"""What the command line tells a user about how far to trust a calibration: the warning of
rank deficiency, the stages, the bias beside the standard errors, the gap ratio, and the output
errors as position, tilt and spin apart."""

import json
import re

import numpy as np
import pytest
from conftest import run_cli as run

from jaxcal.cli import main


@pytest.fixture(scope="module")
def tracker_five_dof(tmp_path_factory):
    directory = tmp_path_factory.mktemp("tracker5")
    meas, truth = directory / "meas.csv", directory / "truth.json"
    assert main(["simulate", "--model", "ru-pus-prs", "--dof", "5", "--poses", "40", "--seed", "4",
                 "--out", str(meas), "--truth", str(truth)]) == 0
    return directory, meas, truth


@pytest.fixture(scope="module")
def fine_tracker_five_dof(tmp_path_factory):
    # A fine instrument (1 nm, 1 nrad): the second stage keeps all 35, one direction of which
    # (the spin) 5-DOF cannot see.
    directory = tmp_path_factory.mktemp("tracker5fine")
    meas, truth = directory / "meas.csv", directory / "truth.json"
    assert main(["simulate", "--model", "ru-pus-prs", "--dof", "5", "--poses", "40", "--seed", "4",
                 "--position-std", "1e-9", "--orientation-std", "1e-9",
                 "--out", str(meas), "--truth", str(truth)]) == 0
    return directory, meas, truth


def test_a_five_dof_tracker_file_at_the_usual_noise_holds_what_it_cannot_resolve(capsys, tracker_five_dof):
    directory, meas, _ = tracker_five_dof
    result = directory / "held.json"
    code, out, err = run(capsys, "calibrate", meas, "--model", "ru-pus-prs", "--method", "ls", "--out", result)
    payload = json.loads(result.read_text())
    held = payload["diagnostics"]["first_stage"]["held_by_second_stage"]
    assert len(held) == 6 and all(("axis" in name or "tilt" in name) for name in held)
    assert "29 then 29 of 35 parameters" in out and "6 the data resolves to no better than 0.1 mm / 1 mrad" in out
    assert not [line for line in err.splitlines() if "cannot be seen" in line]  # the 29 it identifies: all seen


def test_least_squares_on_a_five_dof_tracker_file_prints_the_warning(capsys, fine_tracker_five_dof):
    directory, meas, _ = fine_tracker_five_dof
    result = directory / "ls.json"
    code, out, err = run(capsys, "calibrate", meas, "--model", "ru-pus-prs", "--method", "ls", "--out", result)
    warnings = [line for line in err.splitlines() if line.startswith("warning:")]
    assert len(warnings) >= 1, err
    assert "5-DOF" in warnings[0] and "cannot be seen" in warnings[0] and "least squares leaves them free" in warnings[0]
    payload = json.loads(result.read_text())
    assert payload["warnings"] and payload["warnings"][0] in warnings[0]
    # Recorded whether or not it converged; here 35 parameters of rank 34.
    stage = payload["diagnostics"]["first_stage"]
    assert stage["identified"] == 29 and len(payload["identified"]) == 35
    assert "two stages" in out or code == 1


def test_tsvd_result_gives_bias_beside_standard_errors_and_the_gap(capsys, fine_tracker_five_dof):
    directory, meas, truth = fine_tracker_five_dof
    result = directory / "tsvd.json"
    code, out, err = run(capsys, "calibrate", meas, "--model", "ru-pus-prs", "--out", result)
    assert code == 0, err
    payload = json.loads(result.read_text())
    uncertainty = payload["uncertainty"]
    assert set(uncertainty["bias"]) == set(uncertainty["standard_errors"]) == set(payload["identified"])
    bias = np.array(list(uncertainty["bias"].values()))
    assert np.all(np.isfinite(bias)) and np.any(bias != 0.0)  # TSVD discards directions: a bias
    k = payload["parameter"]
    s = payload["diagnostics"]["singular_values"]
    assert isinstance(k, int)
    # The gap ratio is that of the pilot at the chosen k: a number > 1 (descending values).
    assert payload["diagnostics"]["gap_ratio"] >= 1.0
    assert len(s) == 35
    # The warning about the unseen spin direction holds for TSVD too, with its fate.
    assert any("TSVD holds them at their reference values" in w for w in payload["warnings"])

    code, out, _ = run(capsys, "evaluate", "--model", "ru-pus-prs", "--params", result, "--truth", truth)
    assert code == 0
    lines = [line for line in out.splitlines() if line.strip().startswith(("before", "after"))]
    assert len(lines) == 2
    for line in lines:
        assert re.search(r"position max +[\d.]+ um, mean +[\d.]+ um; tilt max +[\d.]+ urad, mean +[\d.]+ urad; "
                         r"spin max +[\d.]+ urad, mean +[\d.]+ urad", line), line
    code, out, _ = run(capsys, "evaluate", "--model", "ru-pus-prs", "--params", result, "--truth", truth, "--json")
    after = json.loads(out)["after"]
    tilt = float(re.search(r"tilt max +([\d.]+) urad", lines[1])[1]) * 1e-6
    assert tilt == pytest.approx(after["max_tilt_error_rad"], rel=1e-3, abs=1e-9)
    assert after["max_spin_error_rad"] >= 0 and after["max_tilt_error_rad"] <= after["max_orientation_error_rad"] + 1e-12


def test_compensate_reports_what_it_corrects_in_position_tilt_and_spin(capsys, tracker_five_dof, tmp_path):
    directory, meas, truth = tracker_five_dof
    targets = tmp_path / "targets.csv"
    targets.write_text("alpha[rad],beta[rad]\n0.1,0.2\n-0.3,0.05\n")
    out_file = tmp_path / "commands.csv"
    code, out, err = run(capsys, "compensate", "--model", "ru-pus-prs", "--params", truth, "--targets", targets,
                         "--out", out_file, "--json")
    assert code == 0, err
    corrected = json.loads(out)["corrected_errors"]
    # The truth's own errors against the nominal model: what the commands correct, the same
    # as evaluate's "before" on those targets (non-zero: the machine has errors).
    assert corrected["max_position_error_m"] > 1e-5 and corrected["max_tilt_error_rad"] > 0
    assert "spin" in run(capsys, "compensate", "--model", "ru-pus-prs", "--params", truth, "--targets", targets,
                         "--out", out_file, "--force")[1]
