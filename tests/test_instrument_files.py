"""Instruments in files and on the command line: the ``# measurement:`` line, ``--measurement``,
and a campaign of an instrument of the user's own through every command."""

import json
import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import jaxcal
from conftest import run_cli as run
from jaxcal.io import measurement_text, parse_measurement
from jaxcal.measurements import Ballbar, FixedPoint, Plane, Points

INCLINOMETER = os.path.join(os.path.dirname(__file__), os.pardir, "docs", "examples", "my_inclinometer.py")
BALLBAR = "Ballbar(base_pivot=(0.05, 0, 0.3), platform_pivot=(0, 0, 0.1), std=1e-6)"

_finite = st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False)


@settings(max_examples=40, deadline=None)
@given(base=st.tuples(_finite, _finite, _finite), platform=st.tuples(_finite, _finite, _finite),
       std=st.floats(1e-9, 1e-3), unknown=st.sets(st.sampled_from(("base_pivot", "platform_pivot", "length_offset"))))
def test_a_ballbar_line_reads_back_the_same_ballbar(base, platform, std, unknown):
    bar = Ballbar(base, platform, std, tuple(unknown))
    assert parse_measurement(measurement_text(bar)) == bar


@pytest.mark.parametrize(
    "instrument",
    [
        Points((0.0, 0.0, -0.1), coordinates=("z",), std=1e-6),
        Points(((0.0, 0.0, -0.1), (0.1, 0.0, -0.1), (0.0, 0.1, -0.1)), unknown=True),
        FixedPoint((0.0, 0.0, 0.1), (0.1, 0.2, 0.5)),
        Plane((1.0, 0.0, 1.0), 0.2, (0.0, 0.0, -0.1), unknown=("tilt", "offset", "platform_point")),
    ],
    ids=["probe", "reflectors", "nest", "plate"],
)
def test_every_built_in_instrument_is_written_as_a_line_that_rebuilds_it(instrument):
    text = measurement_text(instrument)
    assert text.startswith(type(instrument).__name__ + "(")
    assert parse_measurement(text) == instrument


@pytest.mark.parametrize(
    "text, message",
    [
        ("Balbar(base_pivot=(0, 0, 0))", "no instrument 'Balbar'"),
        ("Ballbar((0, 0, 0), (0, 0, 0.1))", "must be given by keyword"),
        ("Ballbar(base_pivot=(0, 0, 0))", "platform_pivot missing"),
        ("Ballbar(base_pivot=(0, 0, 0), platform_pivot=(0, 0, 0.1), colour=1)", "not 'colour'"),
        ("Ballbar(base_pivot=origin, platform_pivot=(0, 0, 0.1))", "'base_pivot' = 'origin' is not a literal"),
        ("Ballbar(base_pivot=(0, 0), platform_pivot=(0, 0, 0.1))", "base_pivot must be 3 finite numbers"),
        ("Ballbar(base_pivot=(0, 0, 0)", "unbalanced brackets"),
        ("missing.py:Probe", "measurement file 'missing.py' not found"),
    ],
)
def test_a_bad_measurement_line_is_refused_with_what_is_wrong(text, message):
    with pytest.raises(jaxcal.JaxcalInputError, match=message):
        parse_measurement(text, "--measurement")


def test_an_instrument_whose_fields_do_not_rebuild_it_cannot_be_written(tmp_path):
    (tmp_path / "scaled.py").write_text(
        "import numpy as np\n\nfrom jaxcal.measurements import Points\n\n\n"
        "class Scaled(Points):  # keeps its points, but its constructor doubles what it is given\n"
        "    def __init__(self, points=(0.0, 0.0, 0.1), coordinates=('x', 'y', 'z'), std=5e-6, unknown=False):\n"
        "        super().__init__(2.0 * np.asarray(points, dtype=float), coordinates, std, unknown)\n"
    )
    name = f"{tmp_path / 'scaled.py'}:Scaled"
    scaled = parse_measurement(name)
    assert scaled.points == ((0.0, 0.0, 0.2),)
    with pytest.raises(jaxcal.JaxcalInputError, match="its constructor does not rebuild it"):
        measurement_text(scaled, name)
    with pytest.raises(jaxcal.JaxcalInputError, match="is not a built-in instrument"):
        measurement_text(scaled)


def _probe_file(path, unit="m", columns=None, header=None):
    """A 3-PRS file of 4 height readings (values need not be a machine's: the reader is tested)."""
    robot = jaxcal.ThreePRS()
    probe = Points((0.0, 0.0, -0.1), coordinates=("z",), std=1e-6)
    lower, upper = (np.asarray(b) for b in zip(*robot.stroke))
    actuators = lower + (upper - lower) * np.array([[0.3, 0.4, 0.5], [0.5, 0.4, 0.3], [0.6, 0.6, 0.6], [0.4, 0.5, 0.6]])
    heights = np.array([-0.61, -0.6, -0.62, -0.605])
    scale = 1e3 if unit == "mm" else 1.0
    lines = ["# jaxcal measurements", "# model: 3prs", header or f"# measurement: {measurement_text(probe)}",
             columns or f"q0[m],q1[m],q2[m],z[{unit}]"]
    lines += [",".join(repr(float(v)) for v in (*q, h * scale)) for q, h in zip(actuators, heights)]
    path.write_text("\n".join(lines) + "\n")
    return robot, probe, actuators, heights


def test_a_file_declaring_its_instrument_is_read_with_its_columns_in_any_unit(tmp_path):
    robot, probe, actuators, heights = _probe_file(tmp_path / "probe.csv", unit="mm")
    file = jaxcal.io.read_measurements(str(tmp_path / "probe.csv"), robot)
    assert file.instrument == probe and file.dof == 1
    np.testing.assert_allclose(file.data.actuators, actuators, rtol=1e-15)
    np.testing.assert_allclose(file.data.measured[:, 0], heights, rtol=1e-15)
    assert file.measurement(robot) == probe
    with pytest.raises(jaxcal.JaxcalInputError, match="position_std applies to pose measurements"):
        file.measurement(robot, position_std=1e-6)
    # The same columns without the line are no pose measurement: refused, with the way out.
    _probe_file(tmp_path / "bare.csv", header="# a height probe")
    with pytest.raises(jaxcal.JaxcalInputError, match=r"pose columns \['z'\] are no measurement.*'# measurement:' line"):
        jaxcal.io.read_measurements(str(tmp_path / "bare.csv"), robot)
    assert jaxcal.io.read_measurements(str(tmp_path / "bare.csv"), robot, probe).instrument == probe


@pytest.mark.parametrize(
    "columns, header, message",
    [
        ("q0[m],q1[m],q2[m],x[m]", None, r"do not match the declared measurement Points: unknown column 'x'"),
        ("q0[m],q1[m],q2[m],weight", None, r"missing \['z'\]"),
        ("q0[m],q1[m],q2[m],z[deg]", None, r"column 'z' has unit \[deg\]; use \[m\] or \[mm\]"),
        (None, "# measurement: Points(points=((0, 0, -0.1),), coordinates=('w',))", "coordinates must be"),
    ],
)
def test_a_file_whose_columns_do_not_match_its_instrument_is_refused(tmp_path, columns, header, message):
    robot, *_ = _probe_file(tmp_path / "probe.csv", columns=columns, header=header)
    with pytest.raises(jaxcal.JaxcalInputError, match=message):
        jaxcal.io.read_measurements(str(tmp_path / "probe.csv"), robot)


def test_a_declared_instrument_excludes_the_pose_files_lines(tmp_path):
    robot, probe, *_ = _probe_file(tmp_path / "probe.csv")
    text = (tmp_path / "probe.csv").read_text().replace("# model: 3prs", "# model: 3prs\n# position_std_m: 1e-6")
    (tmp_path / "probe.csv").write_text(text)
    with pytest.raises(jaxcal.JaxcalInputError, match="'# position_std_m:' is a pose measurement's"):
        jaxcal.io.read_measurements(str(tmp_path / "probe.csv"), robot)


def test_a_campaign_of_the_users_own_instrument_runs_through_every_command(capsys, tmp_path):
    """An inclinometer written outside jaxcal (docs/your_own_measurement.md), named by
    ``--measurement``: identifiability, simulate (its line in the file, its zero errors in the
    truth), calibrate (read from the file's line alone), evaluate; and a mismatch refused."""
    instrument = f"{os.path.abspath(INCLINOMETER)}:Inclinometer(std=1e-05)"
    code, out, _ = run(capsys, "identifiability", "--model", "3prs", "--measurement", instrument, "--json")
    assert code == 0
    report = json.loads(out)
    assert (report["n_params"], report["rank"], report["measured_components"]) == (38, 28, ["tilt_x", "tilt_y"])
    meas, truth, result = (str(tmp_path / n) for n in ("inc.csv", "truth.json", "result.json"))
    code, _, _ = run(capsys, "simulate", "--model", "3prs", "--measurement", instrument, "--poses", "60",
                     "--seed", "3", "--out", meas, "--truth", truth)
    assert code == 0
    assert f"# measurement: {instrument}\n" in open(meas).read()
    true_zeros = json.load(open(truth))["instrument_parameters"]["values"]
    assert set(true_zeros) == {"zero.x", "zero.y"} and max(abs(v) for v in true_zeros.values()) > 1e-5
    code, out, _ = run(capsys, "calibrate", meas, "--model", "3prs", "--method", "tsvd", "--out", result)
    assert code == 0 and "(Inclinometer: tilt_x, tilt_y)" in out
    payload = json.load(open(result))
    assert payload["measurement"] == instrument and payload["dof"] == 2
    assert set(payload["instrument_parameters"]["values"]) == {"zero.x", "zero.y"}
    assert "zero.x" not in payload["identified_parameters"]  # the geometry alone, what evaluate reads
    diagnostics = payload["diagnostics"]
    assert diagnostics["converged"] and diagnostics["residual_norm_after"] < 0.05 * diagnostics["residual_norm_before"]
    code, out, _ = run(capsys, "evaluate", "--model", "3prs", "--params", result, "--truth", truth,
                       "--points-per-axis", "4", "--json")
    assert code == 0
    errors = json.loads(out)
    # The calibrated geometry is read back and used (one machine: how much an inclinometer buys
    # is judged over many in docs/your_own_measurement.md's walk-through and docs/measurements.md's table).
    assert errors["after"]["max_tilt_error_rad"] < errors["before"]["max_tilt_error_rad"]
    code, _, err = run(capsys, "calibrate", meas, "--model", "3prs", "--measurement", BALLBAR,
                       "--out", str(tmp_path / "other.json"))
    assert code == 2 and "declares" in err and not os.path.exists(tmp_path / "other.json")


def test_a_ballbar_campaign_is_planned_and_simulated_at_its_plan(capsys, tmp_path):
    plan, meas, truth = (str(tmp_path / n) for n in ("plan.csv", "bb.csv", "truth.json"))
    code, out, _ = run(capsys, "design", "poses", "--model", "hexapod", "--measurement", BALLBAR, "--poses", "40",
                       "--steps", "5", "--starts", "2", "--out", plan, "--json")
    assert code == 0
    payload = json.loads(out)
    assert payload["identified_parameters"] == 37 and payload["measurement"] == BALLBAR
    assert payload["optimised"] >= payload["random_best"] - 1e-9
    code, _, _ = run(capsys, "simulate", "--model", "hexapod", "--plan", plan, "--out", meas, "--truth", truth)
    assert code == 0
    file = jaxcal.io.read_measurements(meas, jaxcal.Hexapod())
    assert file.instrument == parse_measurement(BALLBAR) and file.data.n_poses == 40
    # The real machine's distances: near what the nominal set-up predicts at those commands
    # (errors of 0.1 mm and 1 mrad), not equal to it.
    bar = parse_measurement(BALLBAR)
    model = jaxcal.Instrumented(jaxcal.Hexapod(), bar)
    nominal, ok = jaxcal.predict_measurements(model, model.nominal_parameters(), file.data.actuators, bar)
    gap = np.abs(np.asarray(file.data.measured) - np.asarray(nominal))
    assert np.all(np.asarray(ok)) and 1e-6 < gap.max() < 2e-3
    code, _, err = run(capsys, "design", "poses", "--model", "hexapod", "--poses", "40", "--out", str(tmp_path / "n.csv"),
                       "--measurement", "FixedPoint(platform_point=(0, 0, 0.1), base_point=(0, 0, 0.5))")
    assert code == 2 and "is a contact" in err
    code, _, err = run(capsys, "simulate", "--model", "hexapod", "--measurement", BALLBAR, "--dof", "5",
                       "--out", str(tmp_path / "x.csv"), "--truth", str(tmp_path / "x.json"))
    assert code == 2 and "--dof is for pose measurements" in err


def test_what_jaxcal_writes_for_an_instrument_it_reads_back_exactly(tmp_path):
    robot = jaxcal.Hexapod()
    bar = Ballbar(((0.05, 0.0, 0.3), (0.25, 0.0, 0.3), (0.05, 0.2, 0.3)), (0.0, 0.0, 0.1))
    lower, upper = (np.asarray(b) for b in zip(*robot.stroke))
    fractions = np.random.default_rng(0).uniform(0.2, 0.8, (5, robot.n_actuators))
    data = jaxcal.CalibrationData(lower + (upper - lower) * fractions, np.random.default_rng(1).uniform(0.3, 0.5, (5, 3)))
    path = str(tmp_path / "bar.csv")
    jaxcal.io.write_measurements(path, robot, bar, data)
    file = jaxcal.io.read_measurements(path, robot)
    assert file.instrument == bar and file.dof == 3
    np.testing.assert_array_equal(file.data.actuators, data.actuators)
    np.testing.assert_array_equal(file.data.measured, data.measured)
    assert "distance_3[m]" in open(path).read()


def test_an_instrument_of_your_own_that_raises_or_reads_the_wrong_shape_is_named_as_it_loads(capsys, tmp_path):
    (tmp_path / "faulty.py").write_text(
        "import jax.numpy as jnp\n"
        "import jaxcal\n\n\n"
        "class Faulty(jaxcal.AbstractMeasurement):\n"
        "    component_names = ('h',)\n"
        "    component_units = ('m',)\n\n"
        "    @property\n"
        "    def standard_deviations(self):\n"
        "        return jnp.ones(1) * 1e-6\n\n"
        "    def read(self, pose, params):\n"
        "        raise ValueError('no sensor attached')\n"
    )
    (tmp_path / "wide.py").write_text(
        (tmp_path / "faulty.py").read_text().replace("Faulty", "Wide").replace(
            "raise ValueError('no sensor attached')", "return jnp.concatenate([pose[:2], pose[:1]])")
    )
    for name, message in (("faulty.py:Faulty", "read (faulty.py, line 14) raised ValueError: no sensor attached"),
                          ("wide.py:Wide", r"shape (1,) (one entry per component of ('h',)), got float64 (3,)")):
        code, _, err = run(capsys, "simulate", "--model", "3prs", "--measurement", f"{tmp_path / name}",
                           "--poses", "20", "--out", str(tmp_path / "m.csv"), "--truth", str(tmp_path / "t.json"))
        assert code == 2 and message in err and err.count("\n") == 1
        assert not os.path.exists(tmp_path / "m.csv")


def test_the_measurements_pages_instrument_example_runs():
    """The Python block of docs/measurements.md (a ballbar on the hexapod), run as written."""
    import re

    page = open(os.path.join(os.path.dirname(__file__), os.pardir, "docs", "measurements.md")).read()
    (block,) = [b for b in re.findall(r"```python\n(.*?)```", page, re.S) if "Ballbar(" in b]
    namespace = {}
    exec(compile(block, "docs/measurements.md", "exec"), namespace)
    assert bool(namespace["ok"]) and bool(namespace["result"].identification.converged)
    assert namespace["plan"].n_identified == len(namespace["result"].problem.identified)
