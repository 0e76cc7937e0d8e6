"""simulate -> calibrate -> evaluate of the hexapod on the command line, 6-DOF measurement."""

import json

import pytest

from conftest import run_cli as run
from jaxcal.cli import main




@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    directory = tmp_path_factory.mktemp("hexapod")
    meas, truth = directory / "meas.csv", directory / "truth.json"
    assert (
        main(
            [
                "simulate",
                "--model",
                "hexapod",
                "--dof",
                "6",
                "--poses",
                "50",
                "--seed",
                "1",
                "--out",
                str(meas),
                "--truth",
                str(truth),
            ]
        )
        == 0
    )
    return directory, meas, truth


@pytest.mark.parametrize("method", ["tsvd", "ls"])
def test_calibration_cuts_the_max_position_error_by_90_percent(capsys, simulated, method):
    directory, meas, truth = simulated
    result = directory / f"{method}.json"
    code, _, err = run(
        capsys, "calibrate", meas, "--model", "hexapod", "--method", method, "--out", result
    )
    assert code == 0, err
    payload = json.loads(result.read_text())
    assert payload["diagnostics"]["converged"]
    # All 42 parameters are identifiable under 6-DOF measurement, so all 42 are identified.
    assert len(payload["identified"]) == 42 and payload["diagnostics"]["rank"] == 42
    code, out, err = run(
        capsys, "evaluate", "--model", "hexapod", "--params", result, "--truth", truth, "--json"
    )
    assert code == 0, err
    errors = json.loads(out)
    assert errors["before"]["all_targets_ok"] and errors["after"]["all_targets_ok"]
    assert errors["after"]["max_position_error_m"] <= 0.1 * errors["before"]["max_position_error_m"]
