"""Measured-data files: format, validation (each bad case), uncertainty, compensation."""

import csv
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcal
from conftest import run_cli as run

HEADER = "q0[m],q1[m],q2[m],x[m],y[m],z[m],alpha[rad],beta[rad],gamma[rad]"




@pytest.fixture(scope="module")
def good_rows():
    manipulator = jaxcal.ThreePRS()
    measurement = jaxcal.Measurement(dof=6, tool_point=manipulator.measurement_point)
    true = jaxcal.perturb_parameters(manipulator.nominal_parameters(), jax.random.PRNGKey(0))
    data, _ = jaxcal.simulate_measurements(manipulator, true, measurement, jax.random.PRNGKey(1), 12)
    return [[*map(float, q), *map(float, y)] for q, y in zip(np.asarray(data.actuators), np.asarray(data.measured))]


def _write(path, header, rows, comments=("# model: 3prs",)):
    lines = list(comments) + [header] + [",".join(repr(v) if isinstance(v, float) else str(v) for v in row) for row in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def _mutate(rows, row, column, value):
    rows = [list(r) for r in rows]
    rows[row][column] = value
    return rows


BAD_FILES = {
    "missing actuator column": (HEADER.replace("q2[m],", ""), lambda r: [row[:2] + row[3:] for row in r],
                                "missing ['q2']"),
    "unknown column": (HEADER + ",temperature[m]", lambda r: [row + [20.0] for row in r],
                       "unknown column 'temperature'"),
    "non-numeric cell": (HEADER, lambda r: _mutate(r, 3, 4, "abc"), "row 4 (line 6), column 'y': 'abc' is not a number"),
    "NaN": (HEADER, lambda r: _mutate(r, 2, 7, "nan"), "row 3 (line 5), column 'beta': nan is not a finite number"),
    "inf": (HEADER, lambda r: _mutate(r, 5, 0, "inf"), "row 6 (line 8), column 'q0': inf is not a finite number"),
    "ragged row": (HEADER, lambda r: [r[0], r[1][:-1]] + r[2:], "row 2 (line 4) has 8 cells, the header has 9"),
    "outside the stroke": (HEADER, lambda r: _mutate(r, 1, 1, 0.35), "row 2 (line 4), column 'q1': 0.35 m is outside the stroke [0.0, 0.3] m"),
    "duplicate rows": (HEADER, lambda r: r + [r[4]], "row 13 (line 15) duplicates row 5"),
    "header with no rows": (HEADER, lambda r: [], "the header has no rows of data under it"),
    "too few measurements": (HEADER, lambda r: r[:5], "5 poses x 6 components = 30 measurements, fewer than the 33 parameters"),
    "bad unit": (HEADER.replace("x[m]", "x[inch]"), lambda r: r, "column 'x' has unit [inch]; use [m] or [mm]"),
    "unknown pose set": (HEADER.replace(",gamma[rad]", "").replace(",alpha[rad]", ""), lambda r: [row[:6] + [row[7]] for row in r],
                         "pose columns ['x', 'y', 'z', 'beta'] are no measurement jaxcal knows"),
    "non-positive weight": (HEADER + ",weight", lambda r: [row + [1.0 if i != 3 else 0.0] for i, row in enumerate(r)],
                            "row 4 (line 6): weight must be positive"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_measurement_files_are_refused_clearly(capsys, tmp_path, good_rows, case):
    header, mutate, message = BAD_FILES[case]
    path = _write(tmp_path / "meas.csv", header, mutate(good_rows))
    before = path.read_bytes()
    out = tmp_path / "result.json"
    code, _, err = run(capsys, "calibrate", path, "--model", "3prs", "--out", out)
    assert code == 2
    assert message in err, err
    assert "Traceback" not in err
    assert not out.exists()
    assert path.read_bytes() == before


def test_empty_file(capsys, tmp_path):
    path = tmp_path / "meas.csv"
    path.write_text("# only a comment\n\n")
    code, _, err = run(capsys, "calibrate", path, "--model", "3prs", "--out", tmp_path / "r.json")
    assert code == 2 and "the file is empty" in err


def test_file_for_another_model(capsys, tmp_path, good_rows):
    by_comment = _write(tmp_path / "a.csv", HEADER, good_rows, comments=("# model: ru-pus-prs",))
    code, _, err = run(capsys, "calibrate", by_comment, "--model", "3prs", "--out", tmp_path / "r.json")
    assert code == 2 and "is for model 'ru-pus-prs'" in err
    tracker_header = "q_prs[m],q_pus[m],x[m],y[m],z[m]"
    by_columns = _write(tmp_path / "b.csv", tracker_header, [[0.3, 0.4, 0.0, 0.0, 1.6]], comments=())
    code, _, err = run(capsys, "calibrate", by_columns, "--model", "3prs", "--out", tmp_path / "r.json")
    assert code == 2 and "are those of model 'ru-pus-prs'" in err


def test_units_and_comments_are_converted_on_reading(tmp_path, good_rows):
    manipulator = jaxcal.ThreePRS()
    si = jaxcal.io.read_measurements(str(_write(tmp_path / "si.csv", HEADER, good_rows)), manipulator)
    scaled = [[v * 1e3 for v in row[:6]] + [math.degrees(v) for v in row[6:]] for row in good_rows]
    header = "q0[mm],q1[mm],q2[mm],x[mm],y[mm],z[mm],alpha[deg],beta[deg],gamma[deg]"
    path = _write(tmp_path / "mm.csv", header, scaled, comments=("# a note", "# model: 3prs"))
    text = path.read_text().splitlines()
    text.insert(5, "# a comment between rows")
    path.write_text("\n".join(text) + "\n")
    converted = jaxcal.io.read_measurements(str(path), manipulator)
    np.testing.assert_allclose(converted.data.actuators, si.data.actuators, rtol=1e-14)
    np.testing.assert_allclose(converted.data.measured, si.data.measured, rtol=1e-14, atol=1e-18)
    assert converted.dof == 6


def test_result_carries_standard_errors_filter_factors_and_correlations(capsys, tmp_path, good_rows):
    rows = good_rows
    path = _write(tmp_path / "meas.csv", HEADER, rows, comments=("# model: 3prs", "# measurement_point_m: 0.0, 0.0, -0.1"))
    out = tmp_path / "result.json"
    code, _, err = run(capsys, "calibrate", path, "--model", "3prs", "--method", "re", "--out", out)
    assert code == 0, err
    payload = json.loads(out.read_text())
    uncertainty = payload["uncertainty"]
    assert set(uncertainty["standard_errors"]) == set(payload["identified"])
    assert all(v > 0 for v in uncertainty["standard_errors"].values())
    # The noise was simulated with the std the file states: the residual variance is ~1.
    assert 0.3 < uncertainty["residual_variance"] < 3.0
    assert len(payload["diagnostics"]["filter_factors"]) == 33
    # Every pair correlated beyond the threshold is listed, and only those: against the
    # correlations of the covariance formula computed here from a fresh Jacobian.
    manipulator = jaxcal.ThreePRS()
    file = jaxcal.io.read_measurements(str(path), manipulator)
    problem = jaxcal.CalibrationProblem(manipulator, file.measurement(manipulator), file.data)
    params = jaxcal.parameters_from_dict(payload["identified_parameters"], manipulator.nominal_parameters())
    linear = problem.linearise(problem.coordinates(params))
    u, s, vt = np.linalg.svd(np.asarray(linear.jacobian), full_matrices=False)
    f = np.asarray(payload["diagnostics"]["filter_factors"])
    cov = (vt.T * (f / s) ** 2) @ vt
    corr = cov / np.sqrt(np.outer(np.diag(cov), np.diag(cov)))
    names = problem.identified_names
    expected = {(names[a], names[b]) for a in range(33) for b in range(a + 1, 33) if abs(corr[a, b]) >= 0.9}
    assert {(p["a"], p["b"]) for p in uncertainty["correlations"]} == expected


def test_an_existing_output_is_not_overwritten_without_force(capsys, tmp_path, good_rows):
    path = _write(tmp_path / "meas.csv", HEADER, good_rows)
    out = tmp_path / "result.json"
    out.write_text("keep me")
    code, _, err = run(capsys, "calibrate", path, "--model", "3prs", "--out", out)
    assert code == 2 and "exists; pass --force" in err
    assert out.read_text() == "keep me"


@pytest.mark.parametrize("model", ["3prs", "ru-pus-prs"])
@pytest.mark.parametrize("method", ["ls", "re", "tsvd"])
def test_round_trip_simulate_calibrate_evaluate_compensate(capsys, tmp_path, model, method):
    meas, truth, result = tmp_path / "meas.csv", tmp_path / "truth.json", tmp_path / "result.json"
    assert run(capsys, "simulate", "--model", model, "--dof", 6, "--poses", 40, "--seed", 11,
               "--out", meas, "--truth", truth)[0] == 0
    code, _, err = run(capsys, "calibrate", meas, "--model", model, "--method", method, "--out", result)
    assert code == 0, err
    code, out, _ = run(capsys, "evaluate", "--model", model, "--params", result, "--truth", truth, "--json")
    errors = json.loads(out)
    assert errors["after"]["max_position_error_m"] < 0.1 * errors["before"]["max_position_error_m"]

    manipulator = jaxcal.get_model(model)
    lower, upper = (np.asarray(b) for b in manipulator.output_range_bounds)
    targets = lower + (upper - lower) * np.array([[0.2] * len(lower), [0.5] * len(lower), [0.9] * len(lower)])
    outside = upper + 2.0 * (upper - lower)  # far outside the workspace
    targets_file = tmp_path / "targets.csv"
    header = ",".join(f"{n}[{u}]" for n, u in zip(manipulator.task_names, manipulator.task_units))
    targets_file.write_text(header + "\n" + "\n".join(",".join(repr(float(v)) for v in row) for row in [*targets, outside]) + "\n")
    commands_file = tmp_path / "commands.csv"
    code, _, err = run(capsys, "compensate", "--model", model, "--params", result, "--targets", targets_file, "--out", commands_file)
    assert code == 0, err
    with open(commands_file) as handle:
        rows = list(csv.DictReader(line for line in handle if not line.startswith("#")))
    assert [r["in_workspace"] for r in rows] == ["1", "1", "1", "0"]
    assert all(rows[-1][f"{n}[m]"] == "" for n in manipulator.actuator_names)
    # Execute the commands on the simulated real machine: it reaches the targets.
    true = jaxcal.io.read_parameters(str(truth), manipulator)
    q = jnp.array([[float(r[f"{n}[m]"]) for n in manipulator.actuator_names] for r in rows[:3]])
    achieved = jaxcal.forward_kinematics(manipulator, true, q)
    assert bool(achieved.converged.all())
    # The tool's task coordinates (jaxcal.internal.task_coordinates: the tool pose's components).
    def tool_task(poses):
        return np.asarray(jaxcal.internal.tool_poses(manipulator, poses))[:, list(manipulator.task_components)]

    reached = tool_task(achieved.pose)
    nominal_commands = jaxcal.inverse_kinematics(manipulator, manipulator.nominal_parameters(), jnp.asarray(targets)).actuators
    uncompensated = tool_task(jaxcal.forward_kinematics(manipulator, true, nominal_commands).pose)
    assert np.max(np.abs(reached - targets)) < 0.1 * np.max(np.abs(uncompensated - targets))
