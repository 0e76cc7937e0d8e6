"""Task coordinates are the tool's: inverse kinematics, compensate, export and evaluate aim the
tool point, on a model whose tool is offset from its platform frame and whose orientation is
parasitic (so that aiming the frame's origin misses by the tilt times the offset).

The model, written as a user would (a file, loaded by path): a Cartesian gantry, three
actuators driving x, y, z, whose carriage pitches and rolls with travel (``alpha = sag_x * x``,
``beta = sag_y * y``, rad per m), the tool 0.2 m below the carriage frame. Its task is the tool's
x, y, z; its orientation is parasitic. Everything about it has a closed form, which the
tests compute with NumPy alone.
"""

import csv
import json
import textwrap

import jax.numpy as jnp
import numpy as np
import pytest
from conftest import run_cli

import jaxcal
from jaxcal.testing import check_manipulator

GANTRY = '''
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

import jaxcal


class GantryParameters(jaxcal.AbstractParameters):
    offset: jax.Array  # (3,) m: actuator zero of x, y, z
    sag: jax.Array  # (2,) rad/m: pitch per m of x travel, roll per m of y travel

    component_labels: ClassVar[dict] = {"offset": ("x", "y", "z"), "sag": ("x", "y")}
    units: ClassVar[dict] = {"offset": "m", "sag": "rad"}


class Gantry(jaxcal.AbstractManipulator):
    name: ClassVar[str] = "sagging-gantry"
    description: ClassVar[str] = "Cartesian gantry whose carriage tilts with travel (tests)"
    actuator_names: ClassVar[tuple] = ("qx", "qy", "qz")
    configuration_names: ClassVar[tuple] = ("x", "y", "z", "alpha", "beta")
    task_components: ClassVar[tuple] = (0, 1, 2)
    measurement_point: ClassVar[tuple] = (0.0, 0.0, -0.2)
    tool_point: ClassVar[tuple] = (0.0, 0.0, -0.2)

    stroke: tuple = ((-0.3, 0.3), (-0.3, 0.3), (0.0, 0.4))
    output_range: tuple = ((-0.2, 0.2), (-0.2, 0.2), (0.0, 0.2))

    def nominal_parameters(self):
        return GantryParameters(offset=jnp.asarray(np.zeros(3)), sag=jnp.asarray(np.array([0.02, -0.015])))

    def constraint(self, configuration, actuators, params):
        x, y, z, alpha, beta = configuration
        return jnp.stack([
            x - actuators[0] - params.offset[0],
            y - actuators[1] - params.offset[1],
            z - actuators[2] - params.offset[2],
            alpha - params.sag[0] * x,
            beta - params.sag[1] * y,
        ])

    def platform_pose(self, configuration, params):
        return jnp.concatenate([configuration, jnp.zeros(1, dtype=configuration.dtype)])

    def home_configuration(self):
        return jnp.asarray(np.array([0.0, 0.0, 0.3, 0.0, 0.0]))
'''

TOOL = np.array([0.0, 0.0, -0.2])


def _rotation(alpha, beta):
    ca, sa, cb, sb = np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta)
    rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    return rx @ ry


def _tool_of_commands(q, offset, sag):
    """The gantry's tool point (N, 3) for commands (N, 3), by its closed form."""
    frame = q + offset
    return np.stack([p + _rotation(sag[0] * p[0], sag[1] * p[1]) @ TOOL for p in frame])


@pytest.fixture(scope="module")
def gantry_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("gantry") / "gantry.py"
    path.write_text(textwrap.dedent(GANTRY))
    return path


@pytest.fixture(scope="module")
def gantry(gantry_file):
    return jaxcal.get_model(f"{gantry_file}:Gantry")


@pytest.fixture(scope="module")
def real(gantry):
    """A real gantry: other offsets and sags than nominal."""
    nominal = gantry.nominal_parameters()
    return type(nominal)(offset=jnp.asarray(np.array([1e-3, -2e-3, 0.5e-3])), sag=jnp.asarray(np.array([0.05, 0.04])))


def test_the_gantry_keeps_the_contract(gantry):
    report = check_manipulator(gantry)
    # Its sag is in rad per m of travel, no unit jaxcal knows: reported, not refused.
    assert report.scale_error > 1e-4
    assert jaxcal.internal.tool_point_of(gantry) == (0.0, 0.0, -0.2)


def test_inverse_kinematics_puts_the_tool_on_the_target(gantry, real):
    targets = np.asarray(jaxcal.task_grid(gantry, 4))
    ik = jaxcal.inverse_kinematics(gantry, real, targets)
    assert np.all(np.asarray(ik.converged))
    tool = _tool_of_commands(np.asarray(ik.actuators), np.asarray(real.offset), np.asarray(real.sag))
    np.testing.assert_allclose(tool, targets, rtol=0, atol=1e-12)
    # The platform frame's origin is elsewhere: by the offset, and by the tilt times it
    # (what aiming the origin would have missed by, beyond the constant offset).
    origin = np.asarray(ik.pose)[:, :3]
    miss = np.linalg.norm(origin + TOOL - targets, axis=-1)
    assert miss.max() > 1e-3, miss.max()


def test_evaluate_names_the_task_error_and_the_prediction_error(gantry, real):
    targets = np.asarray(jaxcal.task_grid(gantry, 4))
    nominal = gantry.nominal_parameters()
    # The nominal model driving the real machine: its commands, by the closed form of the
    # nominal geometry (offset 0), put the nominal tool on the targets; the real tool is off.
    errors = jaxcal.output_errors(gantry, nominal, real, targets)
    commands = np.asarray(jaxcal.inverse_kinematics(gantry, nominal, targets).actuators)
    expected = _tool_of_commands(commands, np.asarray(real.offset), np.asarray(real.sag)) - targets
    np.testing.assert_allclose(errors.task_error, expected, rtol=1e-9, atol=1e-14)
    # Task x, y, z hold the whole tool position, so both errors' positions agree.
    np.testing.assert_allclose(errors.position_error, np.linalg.norm(expected, axis=-1), rtol=1e-9, atol=1e-14)
    stats = errors.statistics()
    np.testing.assert_allclose(stats.max_task_error, np.max(np.abs(expected), axis=0), rtol=1e-9)
    assert set(stats.as_dict(gantry)["max_task_error"]) == {"x_m", "y_m", "z_m"}
    # The real model drives the real machine onto every target.
    exact = jaxcal.output_errors(gantry, real, real, targets)
    assert float(np.max(np.abs(exact.task_error))) < 1e-12
    assert float(np.max(exact.position_error)) < 1e-12


def _columns(path):
    """The columns of a jaxcal CSV (comment lines skipped) as float arrays, keyed by header."""
    lines = [line for line in path.read_text().splitlines() if not line.startswith("#")]
    rows = list(csv.reader(lines))
    return {name: np.asarray([float(row[i]) for row in rows[1:]]) for i, name in enumerate(rows[0])}


def _write_parameters(path, gantry, params):
    jaxcal.io.write_parameters(str(path), gantry, params)


def test_compensate_export_and_evaluate_aim_the_tool(gantry_file, gantry, real, tmp_path, capsys):
    model = f"{gantry_file}:Gantry"
    truth = tmp_path / "real.json"
    _write_parameters(truth, gantry, real)
    targets = np.array([[0.1, -0.15, 0.05], [-0.18, 0.12, 0.15], [0.0, 0.0, 0.1]])
    target_file = tmp_path / "targets.csv"
    target_file.write_text("x[m],y[m],z[m]\n" + "\n".join(",".join(repr(float(v)) for v in row) for row in targets) + "\n")
    commands_file = tmp_path / "commands.csv"
    code, _, err = run_cli(capsys, "compensate", "--model", model, "--params", truth, "--targets", target_file,
                           "--out", commands_file)
    assert code == 0, err
    rows = _columns(commands_file)
    commands = np.stack([rows[f"{name}[m]"] for name in ("qx", "qy", "qz")], axis=-1)
    predicted = np.stack([rows[f"predicted_{name}[m]"] for name in ("x", "y", "z")], axis=-1)
    np.testing.assert_allclose(predicted, targets, rtol=0, atol=1e-12)  # the tool's pose
    tool = _tool_of_commands(commands, np.asarray(real.offset), np.asarray(real.sag))
    np.testing.assert_allclose(tool, targets, rtol=0, atol=1e-10)

    table_file = tmp_path / "table.csv"
    code, _, err = run_cli(capsys, "export", "--model", model, "--params", truth, "--grid", 3, "--out", table_file)
    assert code == 0, err
    table = _columns(table_file)
    nodes = np.stack([table[f"{name}[m]"] for name in ("x", "y", "z")], axis=-1)
    node_commands = np.stack([table[f"{name}[m]"] for name in ("qx", "qy", "qz")], axis=-1)
    tool = _tool_of_commands(node_commands, np.asarray(real.offset), np.asarray(real.sag))
    np.testing.assert_allclose(tool, nodes, rtol=0, atol=1e-10)

    code, out, err = run_cli(capsys, "evaluate", "--model", model, "--params", truth, "--truth", truth, "--json")
    assert code == 0, err
    report = json.loads(out)
    assert report["tool_point_m"] == [0.0, 0.0, -0.2]
    assert max(report["after"]["max_task_error"].values()) < 1e-12
    assert report["before"]["max_task_error"]["z_m"] > 1e-4  # the nominal model misses


def test_a_tool_point_that_makes_no_sense_is_refused_in_one_line(gantry_file, gantry, real, tmp_path, capsys):
    bad = tmp_path / "bad_tool.py"
    bad.write_text(textwrap.dedent(GANTRY) + "\n\nclass BadTool(Gantry):\n    tool_point: ClassVar[tuple] = (0.0, -0.2)\n")
    params = tmp_path / "real.json"
    _write_parameters(params, gantry, real)
    targets = tmp_path / "targets.csv"
    targets.write_text("x[m],y[m],z[m]\n0.1,0.0,0.1\n")
    out = tmp_path / "commands.csv"
    code, _, err = run_cli(capsys, "compensate", "--model", f"{bad}:BadTool", "--params", params, "--targets", targets,
                           "--out", out)
    assert code == 2 and "tool_point must be 3 finite numbers" in err, err
    assert len(err.strip().splitlines()) == 1 and not out.exists()
