import json
import shutil
import subprocess

import jax.numpy as jnp
import numpy as np
import pytest

import jaxcal
from conftest import run_cli as run




def test_models_lists_the_built_in_models(capsys):
    code, out, _ = run(capsys, "models", "--json")
    assert code == 0
    assert [m["name"] for m in json.loads(out)["models"]] == ["3prs", "hexapod", "ru-pus-prs"]


def test_params_are_the_nominal_values_in_si_units(capsys):
    code, out, _ = run(capsys, "params", "--model", "3prs", "--json")
    assert code == 0
    payload = json.loads(out)
    assert payload["n_params"] == 36
    values = {p["name"]: (p["value"], p["unit"]) for p in payload["parameters"]}
    assert values["link_length[1]"] == (0.4, "m")
    np.testing.assert_allclose(values["base_point[1].x"][0], 0.25 * np.cos(2 * np.pi / 3))
    assert values["revolute_axis[0].azimuth"] == (pytest.approx(np.pi / 2), "rad")


def test_fk_prints_the_pose_and_agrees_with_the_library(capsys):
    code, out, _ = run(capsys, "fk", "--model", "3prs", "--q", "0.1,0.12,0.11", "--json")
    assert code == 0
    payload = json.loads(out)
    assert payload["converged"] is True
    manipulator = jaxcal.ThreePRS()
    fk = jaxcal.forward_kinematics(manipulator, manipulator.nominal_parameters(), jnp.array([0.1, 0.12, 0.11]))
    np.testing.assert_allclose([payload["pose"][k] for k in jaxcal.internal.POSE_COMPONENT_NAMES], fk.pose, atol=1e-15)
    assert payload["units"]["gamma"] == "rad"


def test_identifiability_reports_rank_33_for_the_three_prs(capsys):
    code, out, _ = run(capsys, "identifiability", "--model", "3prs", "--dof", "6", "--json")
    assert code == 0
    payload = json.loads(out)
    for key in ("model", "dof", "n_params", "rank", "identifiable", "unidentifiable",
                "singular_values", "condition_number"):
        assert key in payload
    assert (payload["model"], payload["dof"], payload["n_params"], payload["rank"]) == ("3prs", 6, 36, 33)
    assert len(payload["identifiable"]) == 33 and len(payload["unidentifiable"]) == 3
    # The set calibrate will identify, and why: the 3-PRS's nominal geometry hides nothing.
    assert len(payload["calibrate"]["identified"]) == 33 and payload["calibrate"]["second_stage"] == []


def test_identifiability_shows_the_set_calibrate_identifies_in_two_stages(capsys):
    # The tracker: rank 29 at the nominal geometry, 35 in the second stage, the six axis
    # directions the nominal design hides (its RU axes meet exactly).
    code, out, _ = run(capsys, "identifiability", "--model", "ru-pus-prs", "--dof", "6", "--json")
    assert code == 0
    plan = json.loads(out)["calibrate"]
    assert len(plan["identified"]) == 29 and len(plan["second_stage"]) == 35
    assert sorted(plan["second_stage_adds"]) == sorted(
        ["column_axis_tilt.about_x", "column_axis_tilt.about_y", "first_axis_direction.azimuth",
         "first_axis_direction.elevation", "second_axis_direction.azimuth", "second_axis_direction.elevation"]
    )
    code, out, _ = run(capsys, "identifiability", "--model", "3prs", "--dof", "5")
    assert code == 0 and "33 parameters, of which this measurement sees 32 directions" in out


@pytest.mark.parametrize(
    "argv, code, message",
    [
        (["fk", "--model", "delta", "--q", "0.1"], 2, "unknown model 'delta'; known models: 3prs, hexapod, ru-pus-prs"),
        (["fk", "--model", "3prs", "--q", "0.1,0.1"], 2, "has 3 actuators"),
        (["fk", "--model", "3prs", "--q", "0.1,abc,0.1"], 2, "entry 2 ('abc') is not a number"),
        (["fk", "--model", "3prs", "--q", "0.1,nan,0.1"], 2, "entry 2 is nan"),
        (["fk", "--model", "3prs", "--q", "0.1,0.1,0.35"], 2, "actuator q2 = 0.35 m is outside its stroke [0.0, 0.3] m"),
        (["fk", "--model", "3prs", "--q", "0.0,0.3,0.0"], 1, "forward kinematics did not converge for --q 0.0,0.3,0.0"),
        (["identifiability", "--model", "3prs", "--poses", "0"], 2, "--poses must be a positive integer"),
    ],
)
def test_bad_input_gets_a_clear_message_and_exit_code(capsys, argv, code, message):
    result, out, err = run(capsys, *argv)
    assert result == code
    assert message in err
    assert "Traceback" not in err and out == ""


def test_console_script_is_installed():
    executable = shutil.which("jaxcal")
    assert executable is not None, "the jaxcal console script is not on PATH"
    result = subprocess.run([executable, "models"], capture_output=True, text=True, check=True)
    assert "3prs" in result.stdout and "ru-pus-prs" in result.stdout
