"""Measurements in an instrument's frame at an unknown point (issue 16, items 1, 2 and 6).

The frame parameters' names and pose composition (against an independent SciPy composition);
the base set and the datum (the frames duplicate exactly as many freedoms as the datum fixes);
exact data recover the frames and the geometry in the datum's frame; the initial alignment;
blunders; the header and its refusals; the end-to-end campaign through the CLI against its
clean base-frame twin.
"""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import jaxcal
from conftest import run_cli

ROBOT = jaxcal.ThreePRS()
INSTRUMENT_POSE = jnp.array([1.8, -0.9, 0.4, 0.05, -0.08, 0.7])  # m, rad
TARGET_OFFSET = jnp.array([0.003, -0.002, 0.004])  # m


def _frames(robot=ROBOT, instrument=True, target=True):
    return jaxcal.MeasurementFrames(robot, instrument, robot.measurement_point if target else None)


def test_frame_parameters_follow_the_geometry_in_the_flat_order():
    frames = _frames()
    params = frames.nominal_parameters()
    names = jaxcal.parameter_names(params)
    own = jaxcal.parameter_names(ROBOT.nominal_parameters())
    assert names[: len(own)] == own
    assert names[len(own):] == [
        "instrument_position.x", "instrument_position.y", "instrument_position.z",
        "instrument_angles.alpha", "instrument_angles.beta", "instrument_angles.gamma",
        "target_point.x", "target_point.y", "target_point.z",
    ]
    assert jaxcal.parameter_units(params)[len(own):] == ["m"] * 3 + ["rad"] * 3 + ["m"] * 3
    assert frames.gauge_parameters == tuple(range(len(own), len(own) + 9))
    values = jaxcal.parameters_as_dict(params)
    values["target_point.z"] = 0.25
    back = jaxcal.parameters_from_dict(values, params)
    assert float(back.target_point[2]) == 0.25
    # Only what is identified is there.
    assert len(jaxcal.parameter_names(_frames(target=False).nominal_parameters())) == len(own) + 6
    assert len(jaxcal.parameter_names(_frames(instrument=False).nominal_parameters())) == len(own) + 3


@settings(max_examples=20, deadline=None)
@given(
    pose=st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6),
    target=st.lists(st.floats(-0.2, 0.2), min_size=3, max_size=3),
)
def test_framed_pose_is_the_base_pose_seen_from_the_instrument(pose, target):
    frames = _frames()
    params = frames.framed(ROBOT.nominal_parameters(), jnp.asarray(pose), jnp.asarray(target))
    configuration = ROBOT.home_configuration() + 0.01
    seen = np.asarray(jax.jit(frames.platform_pose)(configuration, params))
    base = np.asarray(ROBOT.platform_pose(configuration, ROBOT.nominal_parameters()))
    r_platform = Rotation.from_euler("XYZ", base[3:]).as_matrix()  # intrinsic x-y'-z''
    r_instrument = Rotation.from_euler("XYZ", pose[3:]).as_matrix()
    point = np.asarray(pose[:3]) + r_instrument @ (base[:3] + r_platform @ np.asarray(target))
    angles = Rotation.from_matrix(r_instrument @ r_platform).as_euler("XYZ")
    np.testing.assert_allclose(seen[:3], point, atol=1e-12)
    np.testing.assert_allclose(seen[3:], angles, atol=1e-12)


def test_the_base_set_adds_the_frames_and_the_datum_fixes_what_they_duplicate():
    frames = _frames()
    own = set(jaxcal.internal.base_parameter_indices(ROBOT, 6))
    assert set(jaxcal.internal.base_parameter_indices(frames, 6)) == own | set(frames.gauge_parameters)
    true = frames.framed(ROBOT.nominal_parameters(), INSTRUMENT_POSE, jnp.asarray(ROBOT.measurement_point))
    measurement = jaxcal.Measurement(dof=6)
    data, ok = jaxcal.simulate_measurements(frames, true, measurement, jax.random.PRNGKey(0), 40, noise=False)
    assert bool(ok)
    problem = jaxcal.CalibrationProblem(frames, measurement, data, reference=jaxcal.internal.initial_alignment(frames, data, measurement))
    n = problem.n_identified
    assert problem.datum_rows.shape == (9, n)
    rows = np.asarray(problem.initial.jacobian)
    data_rows = rows[: 6 * 40]
    s = np.linalg.svd(data_rows, compute_uv=False)
    assert np.sum(s > 1e-8 * s[0]) == n - 9  # the frames add no rank: 9 duplicated freedoms
    s_all = np.linalg.svd(rows, compute_uv=False)
    assert np.sum(s_all > 1e-8 * s_all[0]) == n  # the datum rows fix all nine
    assert int(problem.n_rows) == 6 * 40 + 9


@pytest.mark.parametrize("name, dof, seed", [("3prs", 6, 0), ("3prs", 6, 1), ("3prs", 5, 2), ("ru-pus-prs", 6, 0)])
def test_exact_data_give_the_frames_and_the_geometry_in_the_datum_frame(name, dof, seed):
    robot = jaxcal.get_model(name)
    frames = _frames(robot)
    error_key, data_key = jax.random.split(jax.random.PRNGKey(seed))
    geometry = jaxcal.internal.datum_true_parameters(frames, jaxcal.perturb_parameters(robot.nominal_parameters(), error_key))
    true = frames.framed(geometry, INSTRUMENT_POSE, jnp.asarray(robot.measurement_point) + TARGET_OFFSET)
    # Exact data, stated as exact: the tracker's second stage then keeps its further directions.
    measurement = jaxcal.Measurement(dof=dof, position_std=1e-9, orientation_std=1e-9)
    data, ok = jaxcal.simulate_measurements(frames, true, measurement, data_key, 60, noise=False)
    assert bool(ok)
    reference = jaxcal.internal.initial_alignment(frames, data, measurement)
    problem = jaxcal.CalibrationProblem(frames, measurement, data, reference=reference)
    result = jaxcal.calibrate(problem, "ls" if dof == 6 else "tsvd")
    identified = result.identification.params
    assert bool(result.identification.converged)
    targets = jaxcal.task_grid(robot, 5)
    aligned = jaxcal.output_errors(robot, identified.geometry, geometry, targets, align=True).statistics()
    raw = jaxcal.output_errors(robot, identified.geometry, geometry, targets).statistics()
    # In the datum's frame, to the datum's first order (its linear constraints against the
    # curved family of rigid motions): below a micrometre / microradian. Once a set-up fixes
    # the frame: the 3-PRS under 6-DOF to rounding; to second order (tens of nanometres) where
    # 5-DOF hides the spin, or where the tracker's second stage starts from its first.
    assert float(raw.max_position_error) < 1e-6 and float(raw.max_tilt_error) < 1e-6
    if dof == 6:
        assert float(raw.max_orientation_error) < 1e-6
    assert float(aligned.max_position_error) < (1e-12 if (name, dof) == ("3prs", 6) else 1e-7)
    for field in ("instrument_position", "instrument_angles", "target_point"):
        np.testing.assert_allclose(getattr(identified, field), getattr(true, field), atol=1e-6)


def test_initial_alignment_finds_a_known_instrument_frame():
    frames = _frames(target=False)
    true = frames.framed(ROBOT.nominal_parameters(), INSTRUMENT_POSE)
    measurement = jaxcal.Measurement(dof=3, tool_point=ROBOT.measurement_point)
    data, _ = jaxcal.simulate_measurements(frames, true, measurement, jax.random.PRNGKey(3), 20, noise=False)
    start = jaxcal.internal.initial_alignment(frames, data, measurement)
    np.testing.assert_allclose(start.instrument_position, INSTRUMENT_POSE[:3], atol=1e-12)
    np.testing.assert_allclose(start.instrument_angles, INSTRUMENT_POSE[3:], atol=1e-12)
    on_a_line = jnp.outer(jnp.linspace(0.0, 0.1, 20), jnp.array([1.0, 2.0, 3.0]))
    flat = jaxcal.CalibrationData(data.actuators, on_a_line)
    with pytest.raises(jaxcal.JaxcalInputError, match="lie on a line"):
        jaxcal.internal.initial_alignment(frames, flat, measurement)


def test_blunders_move_the_chosen_rows_by_their_size():
    data = jaxcal.CalibrationData(jnp.zeros((30, 3)), jnp.zeros((30, 6)))
    moved, rows = jaxcal.internal.plant_blunders(data, jax.random.PRNGKey(5), 4, 1e-3)
    rows = np.asarray(rows)
    assert len(set(rows.tolist())) == 4 and np.all(np.diff(rows) > 0)
    jumps = np.linalg.norm(np.asarray(moved.measured)[:, :3], axis=1)
    np.testing.assert_allclose(jumps[rows], 1e-3, rtol=1e-12)
    assert np.all(np.delete(jumps, rows) == 0) and np.all(np.asarray(moved.measured)[:, 3:] == 0)


def _header_file(tmp_path, lines):
    path = tmp_path / "m.csv"
    rows = "q0[m],q1[m],q2[m],x[m],y[m],z[m]\n0.1,0.1,0.1,0,0,0\n0.12,0.1,0.1,0,0,0.01\n"
    path.write_text("".join(f"# {line}\n" for line in lines) + rows)
    return str(path)


def test_the_header_declares_frame_and_point(tmp_path):
    read = jaxcal.io.read_measurements
    assert read(_header_file(tmp_path, []), ROBOT).frames(ROBOT) == ("base", ROBOT.measurement_point, None)
    file = read(_header_file(tmp_path, ["frame: instrument", "measurement_point_m: unknown"]), ROBOT)
    assert file.frames(ROBOT) == ("instrument", None, None)
    file = read(_header_file(tmp_path, ["measurement_point_m: 0, 0, -0.12", "measurement_point_std_m: 0.002"]), ROBOT)
    assert file.frames(ROBOT) == ("base", (0.0, 0.0, -0.12), (0.002, 0.002, 0.002))
    setup = jaxcal.io.measurement_setup(file, ROBOT)
    assert isinstance(setup.manipulator, jaxcal.MeasurementFrames) and not setup.manipulator.instrument
    assert setup.prior == {"target_point.x": 0.002, "target_point.y": 0.002, "target_point.z": 0.002}
    assert setup.measurement.tool_point == (0.0, 0.0, 0.0)  # the pose carries the point
    plain = jaxcal.io.measurement_setup(read(_header_file(tmp_path, []), ROBOT), ROBOT)
    assert plain.manipulator is ROBOT and plain.prior is None


@pytest.mark.parametrize("line, message", [
    ("frame: lab", "'# frame:' is 'lab'; it must be 'base' or 'instrument'"),
    ("measurement_point_m: 0.1, abc, 0", "must be 3 numbers \\(m\\) or 'unknown'"),
    ("measurement_point_m: 0.1, 0.2", "needs 3 numbers \\(m\\) or 'unknown', got 2"),
    ("measurement_point_std_m: -1", "must be 1 or 3 positive numbers"),
])
def test_bad_headers_are_refused_before_anything_is_written(tmp_path, capsys, line, message):
    import re

    path = _header_file(tmp_path, [line])
    out = tmp_path / "result.json"
    code, _, err = run_cli(capsys, "calibrate", path, "--model", "3prs", "--out", out)
    assert code == 2 and re.search(message, err) and not out.exists()
    assert err.count("\n") == 1


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    """A simulated tracker-frame campaign of the 3-PRS through the CLI: the instrument turned
    and shifted, the reflector 5.4 mm from where the model expects it (its header says
    unknown), two blunders of 1 mm; and its clean twin, measured in the base frame at the true
    point without blunders, with the same commands and noise."""
    from jaxcal.cli import main

    folder = tmp_path_factory.mktemp("frames")
    files = {name: folder / name for name in ("meas.csv", "clean.csv", "truth.json", "framed.json", "clean.json")}
    assert main(["simulate", "--model", "3prs", "--dof", "6", "--poses", "60", "--seed", "3", "--frame", "instrument",
                 "--target-offset", "0.003,-0.002,0.004", "--blunders", "2", "--out", str(files["meas.csv"]),
                 "--truth", str(files["truth.json"]), "--clean-out", str(files["clean.csv"])]) == 0
    return files


def test_a_tracker_frame_campaign_finds_its_blunders_and_its_reflector(campaign, capsys):
    text = campaign["meas.csv"].read_text()
    assert "# frame: instrument" in text and "# measurement_point_m: unknown" in text
    truth = json.loads(campaign["truth.json"].read_text())
    planted = truth["simulation"]["blunder_rows"]
    code, out, err = run_cli(capsys, "calibrate", campaign["meas.csv"], "--model", "3prs", "--robust", "huber",
                             "--out", campaign["framed.json"])
    assert code == 0, err
    assert "instrument frame and target point identified (9 datum constraints)" in out
    result = json.loads(campaign["framed.json"].read_text())
    lines = jaxcal.io.read_measurements(str(campaign["meas.csv"]), ROBOT).lines
    assert sorted(o["line"] for o in result["outliers"]) == sorted(lines[r - 1] for r in planted)
    frames = result["measurement_frames"]
    true_frames = truth["measurement_frames"]
    np.testing.assert_allclose(frames["target_point_m"], true_frames["target_point_m"], atol=1e-4)
    assert set(result["identified_parameters"]) == set(jaxcal.parameter_names(ROBOT.nominal_parameters()))


def _campaign_example():
    import importlib.util
    import pathlib

    path = pathlib.Path(__file__).parents[1] / "docs" / "examples" / "instrument_frame_campaign.py"
    spec = importlib.util.spec_from_file_location("instrument_frame_campaign", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_campaign_example_is_as_accurate_as_its_clean_twin_over_realisations(tmp_path):
    """docs/examples/instrument_frame_campaign.py, six realisations through the CLI: the median
    max position error of the robust campaign (after the rigid alignment the datum leaves
    open) within 20 % of the clean twin's in the base frame; without the robust loss, worse."""
    example = _campaign_example()
    rows = [example.realisation(seed, 60, 6, str(tmp_path)) for seed in range(6)]
    assert all(row["clean"] is not None and row["robust"] is not None for row in rows)
    clean = np.median([row["clean"][0] for row in rows])
    robust = np.median([row["robust"][1] for row in rows])
    assert robust <= 1.2 * clean, (robust, clean)
    plain = np.median([np.inf if row["plain"] is None else row["plain"][1] for row in rows])
    assert plain > 2 * clean


def test_identifiability_shows_the_freedoms_the_frames_add(capsys):
    code, out, _ = run_cli(capsys, "identifiability", "--model", "3prs", "--frame", "instrument", "--target", "unknown",
                           "--poses", "30", "--json")
    assert code == 0
    frames = json.loads(out)["frames"]
    assert frames == {"frame": "instrument", "target": "unknown", "frame_parameters": 9,
                      "rank_without_frames": 33, "datum_constraints": 9}


def test_a_prior_names_the_frames_only_where_the_file_identifies_them(campaign, tmp_path, capsys):
    prior = tmp_path / "prior.json"
    prior.write_text(json.dumps({"parameters": {"target_point.z": "2 mm", "instrument_angles.gamma": "0.1 rad"}}))
    out = tmp_path / "result.json"
    code, _, err = run_cli(capsys, "calibrate", campaign["clean.csv"], "--model", "3prs", "--prior", prior, "--out", out)
    assert code == 2 and "the model has no such parameter" in err and not out.exists()
    file = jaxcal.io.read_measurements(str(campaign["meas.csv"]), ROBOT)
    setup = jaxcal.io.measurement_setup(file, ROBOT)
    std = jaxcal.io.read_prior(str(prior), setup.manipulator)
    names = jaxcal.parameter_names(setup.reference)
    assert std[names.index("target_point.z")] == pytest.approx(2e-3)
    assert std[names.index("instrument_angles.gamma")] == pytest.approx(0.1)
    assert np.isinf(std[names.index("target_point.x")])
