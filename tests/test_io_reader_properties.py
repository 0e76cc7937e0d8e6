"""The file readers on hostile input (issue 11): random bytes and near-valid files give a clean
result or a :class:`jaxcal.JaxcalInputError` with a message, nothing else."""

import json
import os
import tempfile

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import jaxcal

MANIPULATOR = jaxcal.ThreePRS()
HEADER = "q0[m],q1[m],q2[m],x[m],y[m],z[m],alpha[rad],beta[rad],gamma[rad]"
ROWS = [
    "0.1,0.12,0.11,0.001,-0.002,-0.23,0.01,0.02,0.003",
    "0.15,0.1,0.13,0.002,0.001,-0.22,-0.01,0.015,-0.002",
    "0.12,0.14,0.1,-0.001,0.003,-0.24,0.02,-0.01,0.001",
]
VALID = "\n".join(["# jaxcal measurements", "# model: 3prs", "# position_std_m: 5e-06", HEADER, *ROWS]) + "\n"

# What a careless hand or a foreign tool puts into a CSV.
PIECES = [",", ";", "\t", '"', "#", "\n", "\r\n", "\x00", "\ufeff", "é", "[", "]", "[mm]", "[deg]",
          "[inch]", "nan", "inf", "-", "e", "1e400", ".", " ", "weight", "gamma", "q3", "model:",
          "# measurement_point_m: 1,2", "# orientation_std_rad: -1", "\u2028", "\x0b"]
SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _outcome(read, data: bytes, suffix=".csv"):
    """``read(path)`` of a file holding ``data``: the result, or the JaxcalInputError raised."""
    handle, path = tempfile.mkstemp(suffix=suffix)
    try:
        with os.fdopen(handle, "wb") as stream:
            stream.write(data)
        try:
            return read(path)
        except jaxcal.JaxcalInputError as error:
            assert str(error).strip(), "a JaxcalInputError without a message"
            return error
    finally:
        os.unlink(path)


def _check_measurements(data: bytes):
    def read(path):
        file = jaxcal.io.read_measurements(path, MANIPULATOR)
        assert file.dof in (3, 5, 6)
        assert np.all(np.isfinite(file.data.actuators)) and np.all(np.isfinite(file.data.measured))
        assert np.all(file.data.row_weights > 0)
        file.measurement(MANIPULATOR)  # the metadata too: valid or refused with a message
        return file

    _outcome(read, data)


@st.composite
def near_valid_csv(draw):
    """The valid file with a few edits: pieces inserted, characters or lines deleted, lines
    duplicated, and one of the encodings a spreadsheet may choose."""
    text = VALID
    for _ in range(draw(st.integers(1, 4))):
        edit = draw(st.sampled_from(["insert", "delete", "duplicate line", "drop line", "replace cell"]))
        if edit == "insert":
            at = draw(st.integers(0, len(text)))
            text = text[:at] + draw(st.sampled_from(PIECES)) + text[at:]
        elif edit == "delete" and text:
            at = draw(st.integers(0, len(text) - 1))
            text = text[:at] + text[at + draw(st.integers(1, 5)):]
        else:
            lines = text.split("\n")
            i = draw(st.integers(0, len(lines) - 1))
            if edit == "duplicate line":
                lines.insert(i, lines[i])
            elif edit == "drop line":
                del lines[i]
            else:
                cells = lines[i].split(",")
                cells[draw(st.integers(0, len(cells) - 1))] = draw(
                    st.one_of(st.sampled_from(PIECES), st.text(max_size=8), st.floats().map(repr))
                )
                lines[i] = ",".join(cells)
            text = "\n".join(lines)
    encoding = draw(st.sampled_from(["utf-8", "utf-8", "utf-8-sig", "latin-1", "utf-16", "cp1252"]))
    return text.encode(encoding, errors="replace")


@SETTINGS
@given(st.binary(max_size=2000))
def test_random_bytes_as_a_measurement_file(data):
    _check_measurements(data)


@SETTINGS
@given(near_valid_csv())
def test_near_valid_measurement_files(data):
    _check_measurements(data)


def test_the_unedited_file_reads():
    file = _outcome(lambda path: jaxcal.io.read_measurements(path, MANIPULATOR), VALID.encode())
    assert isinstance(file, jaxcal.io.MeasurementFile) and file.dof == 6 and file.data.n_poses == 3


@SETTINGS
@given(st.one_of(st.binary(max_size=500), near_valid_csv()))
def test_random_targets_files(data):
    _outcome(lambda path: jaxcal.io.read_targets(path, MANIPULATOR), data)


JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
    lambda children: st.lists(children, max_size=3) | st.dictionaries(st.text(max_size=5), children, max_size=3),
    max_leaves=10,
)


@st.composite
def near_valid_parameters(draw):
    values = jaxcal.parameters_as_dict(MANIPULATOR.nominal_parameters())
    payload = {"model": "3prs", "parameters": dict(values)}
    names = sorted(values)
    for _ in range(draw(st.integers(0, 3))):
        edit = draw(st.sampled_from(["value", "drop", "add"]))
        if edit == "value":
            payload["parameters"][draw(st.sampled_from(names))] = draw(JSON_VALUES)
        elif edit == "drop":
            payload["parameters"].pop(draw(st.sampled_from(names)), None)
        else:
            payload["parameters"][draw(st.text(max_size=8))] = draw(JSON_VALUES)
    if draw(st.booleans()):  # the top level last: it may replace "parameters" itself
        payload[draw(st.sampled_from(["model", "parameters", "diagnostics"]))] = draw(JSON_VALUES)
    return json.dumps(payload).encode()


@SETTINGS
@given(st.one_of(st.binary(max_size=500), near_valid_parameters()))
def test_random_parameter_files(data):
    _outcome(lambda path: jaxcal.io.read_parameters(path, MANIPULATOR), data, suffix=".json")
