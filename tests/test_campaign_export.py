"""The compensation table (issue 16): commands over a grid of the output range, its error."""

import json

import jax
import numpy as np
import pytest

import jaxcal
from conftest import run_cli


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    robot = jaxcal.get_model("ru-pus-prs")
    params = jaxcal.perturb_parameters(robot.nominal_parameters(), jax.random.PRNGKey(3))
    path = tmp_path_factory.mktemp("export") / "params.json"
    jaxcal.io.write_parameters(str(path), robot, params)
    return robot, params, path


def test_table_is_exact_at_nodes_and_its_error_falls_as_h_squared(calibrated):
    robot, params, _ = calibrated
    coarse = jaxcal.compensation_table(robot, params, 5)
    assert coarse.shape == (5, 5) and bool(coarse.reachable.all())
    at_nodes, ok = jaxcal.interpolate(coarse, coarse.tasks)
    np.testing.assert_allclose(at_nodes, coarse.actuators, atol=1e-12)
    fine = jaxcal.compensation_table(robot, params, 9)  # half the step
    for values in ("actuators", "corrections"):
        e5 = jaxcal.internal.interpolation_error(robot, params, coarse, values)
        e9 = jaxcal.internal.interpolation_error(robot, params, fine, values)
        assert e5.evaluated == e5.midpoints == 16 and e9.evaluated == 64
        assert 2.5 < e5.max_command_error / e9.max_command_error < 5.5  # O(h^2)
    # The corrections carry far less curvature than the commands.
    corrections = jaxcal.internal.interpolation_error(robot, params, coarse, "corrections")
    commands = jaxcal.internal.interpolation_error(robot, params, coarse, "actuators")
    assert corrections.max_position_error < 0.1 * commands.max_position_error


def test_cli_export_writes_the_table_and_reports_the_error(calibrated, tmp_path, capsys):
    robot, _, params = calibrated
    out = tmp_path / "table.csv"
    code, stdout, err = run_cli(capsys, "export", "--model", "ru-pus-prs", "--params", params, "--grid", "5",
                                "--out", out, "--json")
    assert code == 0, err
    payload = json.loads(stdout)
    assert payload["grid"] == [5, 5] and payload["nodes"] == 25 == payload["in_workspace"]
    assert set(payload["interpolation_error"]) == {"actuators", "corrections"}
    rows = [line for line in out.read_text().splitlines() if not line.startswith("#")]
    assert rows[0].split(",")[:2] == ["alpha[rad]", "beta[rad]"] and len(rows) == 26
    assert "correction_q_prs[m]" in rows[0]
    for bad in ("1", "5,5,5", "x"):
        target = tmp_path / f"bad{bad}.csv"
        code, _, err = run_cli(capsys, "export", "--model", "ru-pus-prs", "--params", params, "--grid", bad,
                               "--out", target)
        assert code == 2 and "error:" in err and not target.exists()
