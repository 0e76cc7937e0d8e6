"""Files: every format jaxcal reads and writes, and the atomic writer.

Measurement CSV (one pose per row)::

    # jaxcal measurements                      <- comment lines start with '#', anywhere
    # model: 3prs                              <- optional; checked against --model
    # frame: base                             <- optional; 'base' or 'instrument' (see below)
    # measurement_point_m: 0.0, 0.0, -0.1     <- optional; measured point, platform frame,
                                                  or 'unknown' (identified)
    # measurement_point_std_m: 0.002          <- optional; its std (1 or 3 numbers): identified
    # position_std_m: 5e-06                    <- optional; noise std for the weighting
    # orientation_std_rad: 2e-05               <- optional
    q0[m],q1[m],q2[m],x[m],y[m],z[m],alpha[rad],beta[rad],weight
    0.1201,0.1187,0.1243,...

- Header: one column per actuator (the model's actuator names, ``jaxcal models`` lists them),
  one per measured pose component (``x``, ``y``, ``z``, ``alpha``, ``beta``, ``gamma``), and
  optionally ``weight`` (a positive relative weight per row). Units in brackets: ``[m]`` or
  ``[mm]`` for actuators and positions, ``[rad]`` or ``[deg]`` for angles; values are
  converted to m and rad on reading. A column without a unit is taken in SI units.
- The measured DOF follow from the pose columns present: x, y, z (3-DOF); plus alpha, beta
  (5-DOF); plus gamma (6-DOF). Angles: R = Rx(alpha) Ry(beta) Rz(gamma).
- Comma-separated, UTF-8 (a byte-order mark, as spreadsheets write, is accepted).
- An instrument other than the pose is declared in a ``# measurement:`` line instead of the
  pose lines (:func:`jaxcal.measurements.parse_measurement`); the columns are then its
  components, with units as above by each component's unit.

Targets CSV: one column per task coordinate of the model, with units as above.

Parameter JSON: ``truth.json`` (``jaxcal simulate``: ``"parameters"``) and ``result.json``
(``jaxcal calibrate``: ``"identified_parameters"`` when it converged), values in SI units by
name. JSON has no NaN or infinity: a value that is not finite is written as ``null`` and its
place listed under ``"non_finite_values"``.

Every problem with a file raises :class:`jaxcal.JaxcalInputError` naming the line, row or
column. Output files are written to a temporary file beside the target and renamed into
place, so no reader ever sees half a file; new files get the mode the umask gives (0644 under
umask 022), a file replaced with ``force`` keeps its mode; input files are only ever read.
"""

import csv
import io
import json
import math
import os
import stat
import tempfile
from typing import NamedTuple

import numpy as np

from ._data import CalibrationData
from ._errors import JaxcalInputError
from ._manipulator import POSE_COMPONENT_NAMES, POSE_COMPONENT_UNITS, nominal_parameters_of, tool_point_of
from ._measurement import Measurement
from ._parameters import flatten_parameters, parameters_as_dict, parameters_from_dict, parameter_names, parameter_units
from ._stages import held_names
from .measurements import measurement_text, parse_measurement

MEASUREMENT_FORMAT = """Measurement CSV (one pose per row):

    # jaxcal measurements                      <- comment lines start with '#', anywhere
    # model: 3prs                              <- optional; checked against --model
    # frame: base                             <- optional; 'base' or 'instrument' (see below)
    # measurement_point_m: 0.0, 0.0, -0.1     <- optional; measured point, platform frame,
                                                  or 'unknown' (identified)
    # measurement_point_std_m: 0.002          <- optional; its std (1 or 3 numbers): identified
    # position_std_m: 5e-06                    <- optional; noise std for the weighting
    # orientation_std_rad: 2e-05               <- optional
    q0[m],q1[m],q2[m],x[m],y[m],z[m],alpha[rad],beta[rad],weight
    0.1201,0.1187,0.1243,...

- Header: one column per actuator (the model's actuator names, 'jaxcal models' lists them),
  one per measured pose component ('x', 'y', 'z', 'alpha', 'beta', 'gamma'), and
  optionally 'weight' (a positive relative weight per row). Units in brackets: '[m]' or
  '[mm]' for actuators and positions, '[rad]' or '[deg]' for angles; values are
  converted to m and rad on reading. A column without a unit is taken in SI units.
- The measured DOF follow from the pose columns present: x, y, z (3-DOF); plus alpha, beta
  (5-DOF); plus gamma (6-DOF). Angles: R = Rx(alpha) Ry(beta) Rz(gamma).
- Comma-separated, UTF-8 (a byte-order mark, as spreadsheets write, is accepted).
- An instrument other than the pose (a ballbar, a probe, reflectors, a contact, one of your
  own) is declared in a '# measurement:' line instead of the pose lines, as
  Name(keyword=value, ...) in m and rad (Ballbar, FixedPoint, Plane, Points, or
  path/to/instrument.py:ClassName(...)), e.g.
  '# measurement: Points(points=((0, 0, -0.1),), coordinates=('z',), std=1e-6)'; its columns
  are then the instrument's components (here 'z'), beside the actuators and 'weight'.
- Frames: '# frame: base' (the default) says the poses are in the manipulator's base frame;
  '# frame: instrument' that they are in the instrument's own frame (a laser tracker's), whose
  transform to the base frame is identified with the geometry. '# measurement_point_m:
  unknown' identifies the measured point (a reflector, a probe) too; numbers with
  '# measurement_point_std_m:' identify it with that prior. The base frame is then fixed by a
  datum (see jaxcal/_frames.py and the README).
"""

_LENGTH_UNITS = {"m": 1.0, "mm": 1e-3}
_ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0}
_DOF_BY_COMPONENTS = {
    ("x", "y", "z"): 3,
    ("x", "y", "z", "alpha", "beta"): 5,
    ("x", "y", "z", "alpha", "beta", "gamma"): 6,
}


# Output: paths and the atomic writer.


def _umask() -> int:
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    current = os.umask(0o022)  # no reading the umask without setting it, elsewhere
    os.umask(current)
    return current


def _check_parent(path: str) -> str:
    """The directory ``path`` would be written in, refused unless it exists and is writable."""
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise JaxcalInputError(f"cannot write {path}: no directory {directory}")
    if not os.access(directory, os.W_OK | os.X_OK):
        raise JaxcalInputError(f"cannot write {path}: the directory {directory} is not writable")
    return directory


def check_output_path(path: str, force: bool = False, inputs: tuple = ()) -> None:
    """Refuse, before any computation, an output path that cannot be written: a directory, a
    missing or unwritable directory, an existing file without ``force``, or one of the
    command's ``inputs`` (never overwritten, ``force`` or not)."""
    path = os.fspath(path)
    for given in inputs:
        if os.path.exists(path) and os.path.exists(given) and os.path.samefile(path, given):
            raise JaxcalInputError(f"cannot write {path}: it is the input {os.fspath(given)}")
    if os.path.isdir(path):
        raise JaxcalInputError(f"cannot write {path}: it is a directory")
    if os.path.lexists(path) and not force:
        raise JaxcalInputError(f"{path} exists; pass --force to overwrite it")
    directory = _check_parent(path)
    if os.path.exists(path) and not os.access(path, os.W_OK) and not os.access(directory, os.W_OK):
        raise JaxcalInputError(f"cannot write {path}: permission denied")


def check_output_directory(path: str, force: bool = False) -> None:
    """Refuse, before any computation, an output directory that cannot be written: a file, a
    missing or unwritable parent, or a directory that is not empty without ``force`` (with
    ``force`` it is replaced as a whole: see :func:`replace_directory`)."""
    path = os.fspath(path)
    if os.path.lexists(path) and not os.path.isdir(path):
        raise JaxcalInputError(f"cannot write the directory {path}: it is a file")
    if os.path.isdir(path) and os.listdir(path) and not force:
        raise JaxcalInputError(f"{path} is not empty; pass --force to replace it (and everything in it)")
    _check_parent(path)


def staging_directory(path: str) -> str:
    """A new empty directory beside ``path`` to write a whole output directory into, then
    move into place with :func:`replace_directory`; removed if the run is interrupted."""
    parent = os.path.dirname(os.path.abspath(os.fspath(path)))
    try:
        staging = tempfile.mkdtemp(dir=parent, prefix=".jaxcal-")
    except OSError as error:
        raise JaxcalInputError(f"cannot write {path}: {error.strerror}") from None
    _PARTIAL_OUTPUT.add(staging)
    return staging


def replace_directory(staging: str, path: str) -> None:
    """Move the directory ``staging`` to ``path``, replacing what was there as a whole (no
    file of an earlier run stays beside the new ones)."""
    import shutil

    path = os.fspath(path)
    previous = None
    if os.path.lexists(path):
        previous = tempfile.mkdtemp(dir=os.path.dirname(os.path.abspath(path)), prefix=".jaxcal-")
        os.rename(path, os.path.join(previous, "old"))
    try:
        os.rename(staging, path)
    except OSError:
        if previous is not None:
            os.rename(os.path.join(previous, "old"), path)
        raise
    finally:
        if previous is not None:
            shutil.rmtree(previous, ignore_errors=True)
    _PARTIAL_OUTPUT.discard(staging)


# Temporary files and directories being written: what an interrupted run removes.
_PARTIAL_OUTPUT = set()


def discard_partial_output() -> None:
    """Remove the temporary files (and directories) of writes still in progress: what the
    ``jaxcal`` command does when it is interrupted, so no partial output stays behind."""
    import shutil

    for path in list(_PARTIAL_OUTPUT):
        if os.path.isdir(path):
            shutil.rmtree(path, ignore_errors=True)
        else:
            try:
                os.unlink(path)
            except OSError:
                pass
        _PARTIAL_OUTPUT.discard(path)


def write_atomic(path: str, content, force: bool = False) -> None:
    """Write ``content`` (str, as UTF-8, or bytes, or an iterable of str written one after the
    other: a large file streamed) to ``path`` through a temporary file and a rename (see the
    module docstring for modes). Refuses to replace an existing file unless ``force``; raises
    :class:`jaxcal.JaxcalInputError` for a path that cannot be written."""
    path = os.fspath(path)
    check_output_path(path, force)
    mode = stat.S_IMODE(os.stat(path).st_mode) if os.path.exists(path) else 0o666 & ~_umask()
    directory = os.path.dirname(os.path.abspath(path))
    try:
        handle, temporary = tempfile.mkstemp(dir=directory, prefix=".jaxcal-", suffix=".tmp")
    except OSError as error:
        raise JaxcalInputError(f"cannot write {path}: {error.strerror}") from None
    _PARTIAL_OUTPUT.add(temporary)
    try:
        if isinstance(content, (str, bytes, bytearray)):
            pieces = [content]
        else:
            pieces = content
        with os.fdopen(handle, "wb") as stream:
            for piece in pieces:
                stream.write(piece.encode("utf-8") if isinstance(piece, str) else bytes(piece))
            os.fchmod(stream.fileno(), mode)
        os.replace(temporary, path)
    except OSError as error:  # a full disk, a file system gone read-only, ...
        raise JaxcalInputError(f"cannot write {path}: {error.strerror or error}") from None
    finally:
        if os.path.exists(temporary):
            os.unlink(temporary)
        _PARTIAL_OUTPUT.discard(temporary)


def _json_safe(value, where: str, non_finite: list):
    if isinstance(value, dict):
        return {k: _json_safe(v, f"{where}.{k}" if where else str(k), non_finite) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v, f"{where}[{i}]", non_finite) for i, v in enumerate(value)]
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        non_finite.append(where)
        return None
    return value


def json_text(payload: dict) -> str:
    """Strict JSON of ``payload``: non-finite numbers become ``null``, listed under
    ``"non_finite_values"``."""
    non_finite = []
    safe = _json_safe(payload, "", non_finite)
    if non_finite:
        safe["non_finite_values"] = non_finite
    return json.dumps(safe, indent=2, allow_nan=False) + "\n"


def write_json(path: str, payload: dict, force: bool = False) -> None:
    write_atomic(path, json_text(payload), force)


# Input: CSV.


def _read_text(path: str) -> str:
    try:
        with open(path, "rb") as handle:
            raw = handle.read()
    except IsADirectoryError:
        raise JaxcalInputError(f"cannot read {path}: it is a directory") from None
    except OSError as error:
        raise JaxcalInputError(f"cannot read {path}: {error.strerror}") from None
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise JaxcalInputError(f"{path}: the file is UTF-16 (it starts with a UTF-16 byte-order mark); save it as UTF-8")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as error:
        line = raw[: error.start].count(b"\n") + 1
        raise JaxcalInputError(
            f"{path}: line {line} is not UTF-8 (byte 0x{raw[error.start]:02x}); save the file as UTF-8"
        ) from None


def _split_unit(column: str):
    name = column.strip()
    if name.endswith("]") and "[" in name:
        name, unit = name[:-1].split("[", 1)
        return name.strip(), unit.strip()
    return name, None


class _CsvTable(NamedTuple):
    metadata: dict
    header_line: int
    columns: list  # [(name, unit)]
    rows: list  # [(line number, cells)]


def _parse_csv(path: str) -> _CsvTable:
    text = _read_text(path)
    metadata, rows = {}, []
    for line_number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            key, sep, value = stripped.lstrip("#").partition(":")
            if sep:
                metadata[key.strip()] = value.strip()
            continue
        if "\x00" in line:
            raise JaxcalInputError(f"{path}: line {line_number} holds a NUL byte: not a text file")
        rows.append((line_number, next(csv.reader([line]))))
    if not rows:
        raise JaxcalInputError(f"{path}: the file is empty (no header, no rows)")
    header_line, header = rows[0]
    if len(header) == 1:
        for delimiter, name in ((";", "semicolons"), ("\t", "tabs")):
            if delimiter in header[0]:
                raise JaxcalInputError(
                    f"{path}: the header (line {header_line}) is separated by {name}; jaxcal reads "
                    "comma-separated files"
                )
    columns = [_split_unit(c) for c in header]
    names = [n for n, _ in columns]
    for i, name in enumerate(names):
        if names.index(name) != i:
            raise JaxcalInputError(f"{path}: column {name!r} appears twice in the header")
    return _CsvTable(metadata, header_line, columns, rows[1:])


def _unit_scales(path: str, columns, kinds=None) -> list:
    """SI conversion factor of each column (angles: rad/deg, weight: none, else m/mm);
    ``kinds`` (name: ``"m"`` or ``"rad"``), where given, says which columns are angles."""
    scales = []
    for name, unit in columns:
        if name == "weight":
            table = {}
        elif (kinds.get(name) == "rad") if kinds is not None else name in ("alpha", "beta", "gamma"):
            table = _ANGLE_UNITS
        else:
            table = _LENGTH_UNITS
        if unit is None:
            scales.append(1.0)
        elif unit in table:
            scales.append(table[unit])
        else:
            allowed = " or ".join(f"[{u}]" for u in table) or "no unit"
            raise JaxcalInputError(f"{path}: column {name!r} has unit [{unit}]; use {allowed}")
    return scales


def _numeric_rows(path: str, columns, data_rows, scales):
    """(N, n_columns) values in SI units; ragged rows, non-numbers and NaN/inf are refused."""
    names = [n for n, _ in columns]
    if not data_rows:
        raise JaxcalInputError(f"{path}: the header has no rows of data under it")
    values = np.empty((len(data_rows), len(columns)))
    for r, (line_number, row) in enumerate(data_rows, start=1):
        if len(row) != len(columns):
            raise JaxcalInputError(
                f"{path}: row {r} (line {line_number}) has {len(row)} cells, the header has {len(columns)}"
            )
        for c, cell in enumerate(row):
            try:
                value = float(cell)
            except ValueError:
                raise JaxcalInputError(
                    f"{path}: row {r} (line {line_number}), column {names[c]!r}: "
                    f"{cell.strip()!r} is not a number"
                ) from None
            if not math.isfinite(value):
                raise JaxcalInputError(
                    f"{path}: row {r} (line {line_number}), column {names[c]!r}: "
                    f"{cell.strip()} is not a finite number"
                )
            values[r - 1, c] = value * scales[c]
    return values


class MeasurementFile(NamedTuple):
    """A measurement CSV read into SI units.

    - `path`: the file.
    - `data`: the :class:`jaxcal.CalibrationData` (actuators, measured components, weights).
    - `dof`: 6, 5 or 3, from the pose columns.
    - `metadata`: the ``# key: value`` comment lines.
    - `lines`: (N,) the file's line number of each pose.
    - `instrument`: the instrument its ``# measurement:`` line declares (an
      :class:`jaxcal.AbstractMeasurement`), or None for a pose measurement.
    """

    path: str
    data: CalibrationData
    dof: int
    metadata: dict
    lines: tuple
    instrument: object = None

    def measurement(self, manipulator, position_std=None, orientation_std=None):
        """The measurement model of the file: its declared instrument; or, for a pose file, a
        :class:`jaxcal.Measurement` of its DOF, its ``# measurement_point_m:`` (or the model's
        measurement point) and noise std (``# position_std_m:``, ``# orientation_std_rad:``,
        or the defaults), each overridden when given."""
        if self.instrument is not None:
            given = [n for n, v in (("position_std", position_std), ("orientation_std", orientation_std)) if v is not None]
            if given:
                raise JaxcalInputError(
                    f"{self.path}: {given[0]} applies to pose measurements; the std of the file's instrument is in "
                    "its '# measurement:' line"
                )
            return self.instrument

        def number(key, given, default):
            if given is not None:
                return given
            if key not in self.metadata:
                return default
            try:
                value = float(self.metadata[key])
            except ValueError:
                raise JaxcalInputError(f"{self.path}: '# {key}:' is {self.metadata[key]!r}, not a number") from None
            if not (math.isfinite(value) and value > 0):
                raise JaxcalInputError(f"{self.path}: '# {key}:' must be a positive number, got {value}")
            return value

        _, point, _ = self.frames(manipulator)
        if point is None:  # identified (jaxcal.measurement_setup): the model's point to start from
            point = manipulator.measurement_point
        return Measurement(
            dof=self.dof,
            position_std=number("position_std_m", position_std, 5e-6),
            orientation_std=number("orientation_std_rad", orientation_std, 2e-5),
            tool_point=point,
        )


    def frames(self, manipulator) -> tuple:
        """``(frame, point, point_std)`` of the file's header: ``"base"`` or ``"instrument"``;
        the measured point (3 numbers, m; the model's ``measurement_point`` when the header has
        none), or None where it is ``unknown``; its std (3 numbers, m) or None."""
        return _frame_header(self.path, self.metadata, manipulator)


#: The values of a measurement file's ``# frame:`` header.
FRAMES = ("base", "instrument")


def _frame_header(path, metadata, manipulator) -> tuple:
    frame = metadata.get("frame", "base").strip()
    if frame not in FRAMES:
        raise JaxcalInputError(f"{path}: '# frame:' is {frame!r}; it must be 'base' or 'instrument'")
    point = tuple(manipulator.measurement_point)
    text = metadata.get("measurement_point_m")
    if text is not None:
        if text.strip().lower() == "unknown":
            point = None
        else:
            try:
                point = tuple(parse_floats(text, f"{path}: '# measurement_point_m:'"))
            except JaxcalInputError:
                raise JaxcalInputError(
                    f"{path}: '# measurement_point_m:' is {text.strip()!r}; it must be 3 numbers (m) or 'unknown'"
                ) from None
            if len(point) != 3:
                raise JaxcalInputError(
                    f"{path}: '# measurement_point_m:' needs 3 numbers (m) or 'unknown', got {len(point)} numbers"
                )
    std = metadata.get("measurement_point_std_m")
    if std is not None:
        if point is None:
            raise JaxcalInputError(
                f"{path}: '# measurement_point_std_m:' needs a '# measurement_point_m:' of 3 numbers to be the std of "
                "(an 'unknown' point has no prior)"
            )
        values = parse_floats(std, f"{path}: '# measurement_point_std_m:'")
        if len(values) not in (1, 3) or not all(v > 0 for v in values):
            raise JaxcalInputError(f"{path}: '# measurement_point_std_m:' must be 1 or 3 positive numbers (m), got {std.strip()!r}")
        std = tuple(values * 3 if len(values) == 1 else values)
    return frame, point, std


def parse_floats(text: str, what: str) -> list:
    """Comma-separated finite numbers, or a clear error naming the entry."""
    values = []
    for i, item in enumerate(text.split(",")):
        try:
            value = float(item)
        except ValueError:
            raise JaxcalInputError(f"{what}: entry {i + 1} ({item.strip()!r}) is not a number") from None
        if not math.isfinite(value):
            raise JaxcalInputError(f"{what}: entry {i + 1} is {item.strip()}, not a finite number")
        values.append(value)
    return values


def _other_models_columns(path, manipulator, names):
    from .models import MODELS

    actuator_names = list(manipulator.actuator_names)
    for other_name, other in MODELS.items():
        if other_name != manipulator.name and set(other.actuator_names) <= set(names) and not (
            set(actuator_names) <= set(names)
        ):
            raise JaxcalInputError(
                f"{path}: the actuator columns {list(other.actuator_names)} are those of model "
                f"{other_name!r}, not {manipulator.name!r} (which needs {actuator_names})"
            )


#: Header lines of a pose file that a file declaring an instrument must not have: its own
#: line states its points and std.
_POSE_ONLY_KEYS = ("measurement_point_m", "measurement_point_std_m", "position_std_m", "orientation_std_rad")


def _declared_instrument(path: str, metadata: dict, given):
    """The instrument of a file's ``# measurement:`` line, or ``given`` where it has none; a
    file whose line disagrees with ``given`` is refused, as are pose-file lines beside it."""
    text = metadata.get("measurement")
    declared = None if text is None else parse_measurement(text, f"{path}: '# measurement:'")
    if declared is not None and given is not None and declared != given:
        raise JaxcalInputError(
            f"{path}: the file's '# measurement:' line declares {text}, not the instrument given "
            f"({type(given).__name__}); leave the instrument to the file, or give the one it declares"
        )
    instrument = declared if declared is not None else given
    if instrument is None:
        return None
    clash = [k for k in _POSE_ONLY_KEYS if k in metadata] + (
        ["frame"] if metadata.get("frame", "base").strip() != "base" else []
    )
    if clash:
        raise JaxcalInputError(
            f"{path}: '# {clash[0]}:' is a pose measurement's; a file of instrument {type(instrument).__name__} states "
            "its points and std in its '# measurement:' line and is measured in the base frame"
        )
    return instrument


def _component_columns(path, table, manipulator, names, instrument) -> tuple:
    """The measured columns of a file: those of its instrument (all of them), or a pose
    measurement's (one of :data:`_DOF_BY_COMPONENTS`)."""
    actuator_names = list(manipulator.actuator_names)
    if instrument is not None:
        expected = list(instrument.component_names)
        where = f"the declared measurement {type(instrument).__name__}"
        unknown = [n for n in names if n not in set(actuator_names) | set(expected) | {"weight"}]
        missing = [n for n in expected if n not in names]
        if unknown or missing:
            found = f"unknown column {unknown[0]!r}" if unknown else f"missing {missing}"
            raise JaxcalInputError(
                f"{path}: the columns (line {table.header_line}) do not match {where}: {found}; expected the "
                f"actuator columns {actuator_names}, its components {expected} and optionally 'weight'"
            )
        return tuple(expected)
    known = set(actuator_names) | set(POSE_COMPONENT_NAMES) | {"weight"}
    unknown = [n for n in names if n not in known]
    if unknown:
        raise JaxcalInputError(
            f"{path}: unknown column {unknown[0]!r} (line {table.header_line}); expected the actuator "
            f"columns {actuator_names}, pose components {list(POSE_COMPONENT_NAMES)} and optionally 'weight' "
            "(or a '# measurement:' line declaring the instrument whose columns they are)"
        )
    components = tuple(c for c in POSE_COMPONENT_NAMES if c in names)
    if components not in _DOF_BY_COMPONENTS:
        raise JaxcalInputError(
            f"{path}: pose columns {list(components)} are no measurement jaxcal knows; use "
            "x,y,z (3-DOF), x,y,z,alpha,beta (5-DOF) or x,y,z,alpha,beta,gamma (6-DOF), or declare the "
            "instrument in a '# measurement:' line (a probe reading z: Points(points=((0, 0, -0.1),), "
            "coordinates=('z',)))"
        )
    return components


def read_measurements(path: str, manipulator, measurement=None) -> MeasurementFile:
    """Read and validate a measurement CSV for ``manipulator`` (see the module docstring).

    ``measurement``, an instrument (:class:`jaxcal.AbstractMeasurement` other than the pose),
    gives the file's columns where its header has no ``# measurement:`` line; where it has
    one, the two must agree."""
    table = _parse_csv(path)
    metadata, columns, data_rows = table.metadata, table.columns, table.rows
    if "model" in metadata and metadata["model"] != manipulator.name:
        raise JaxcalInputError(
            f"{path}: the file is for model {metadata['model']!r} (its '# model:' line), not {manipulator.name!r}"
        )
    if isinstance(measurement, Measurement):
        measurement = None  # the pose: the columns say which
    instrument = _declared_instrument(path, metadata, measurement)
    names = [n for n, _ in columns]
    actuator_names = list(manipulator.actuator_names)
    _other_models_columns(path, manipulator, names)
    missing = [n for n in actuator_names if n not in names]
    if missing:
        present = [n for n in names if n.startswith("q")]
        raise JaxcalInputError(
            f"{path}: model {manipulator.name!r} has {len(actuator_names)} actuator columns "
            f"{actuator_names}; missing {missing}" + (f" (found {present})" if present else "")
        )
    components = _component_columns(path, table, manipulator, names, instrument)
    kinds = None if instrument is None else dict(zip(instrument.component_names, instrument.component_units))
    values = _numeric_rows(path, columns, data_rows, _unit_scales(path, columns, kinds))
    seen = {}
    for r, row in enumerate(values, start=1):
        key = row.tobytes()
        if key in seen:
            raise JaxcalInputError(f"{path}: row {r} (line {data_rows[r - 1][0]}) duplicates row {seen[key]}")
        seen[key] = r
    actuators = values[:, [names.index(n) for n in actuator_names]]
    lower, upper = (np.asarray(b) for b in zip(*manipulator.stroke))
    outside = np.argwhere((actuators < lower) | (actuators > upper))
    if outside.size:
        r, a = outside[0]
        raise JaxcalInputError(
            f"{path}: row {r + 1} (line {data_rows[r][0]}), column {actuator_names[a]!r}: "
            f"{actuators[r, a]:.6g} m is outside the stroke [{lower[a]}, {upper[a]}] m"
        )
    weights = values[:, names.index("weight")] if "weight" in names else np.ones(len(values))
    bad_weight = np.flatnonzero(weights <= 0)
    if bad_weight.size:
        r = bad_weight[0]
        raise JaxcalInputError(f"{path}: row {r + 1} (line {data_rows[r][0]}): weight must be positive")
    _frame_header(path, metadata, manipulator)  # refused now, not after a computation
    measured = values[:, [names.index(n) for n in components]]
    data = CalibrationData(actuators, measured, weights)
    dof = _DOF_BY_COMPONENTS[components] if instrument is None else instrument.dof
    return MeasurementFile(path, data, dof, metadata, tuple(line for line, _ in data_rows), instrument)


def read_targets(path: str, manipulator) -> np.ndarray:
    """Target task coordinates (N, n_task) in SI units from a CSV whose columns are the model's
    task coordinates (``z[mm],alpha[deg],beta[deg]`` for the 3-PRS, ``alpha,beta`` for the
    tracker), in any order, units as in measurement files."""
    table = _parse_csv(path)
    names = [n for n, _ in table.columns]
    wanted = list(manipulator.task_names)
    if sorted(names) != sorted(wanted):
        raise JaxcalInputError(
            f"{path}: target columns must be the task coordinates {wanted} of model "
            f"{manipulator.name!r}, got {names} (line {table.header_line})"
        )
    values = _numeric_rows(path, table.columns, table.rows, _unit_scales(path, table.columns))
    return values[:, [names.index(n) for n in wanted]]


# Output formats.


def measurement_csv(manipulator, measurement, data: CalibrationData, extra_metadata=None, measurement_name=None) -> str:
    """Text of a measurement CSV (SI units) of ``data``; ``extra_metadata`` may set
    ``"frame"`` and ``"measurement_point_m"`` (e.g. ``"unknown"``), written in their places.
    An instrument other than the pose is declared in a ``# measurement:`` line
    (:func:`jaxcal.measurements.measurement_text`; ``measurement_name`` is the
    ``path/to/instrument.py:ClassName`` of one of the user's own)."""
    out = io.StringIO()
    out.write("# jaxcal measurements (SI units: m, rad; R = Rx(alpha) Ry(beta) Rz(gamma))\n")
    out.write(f"# model: {manipulator.name}\n")
    extra_metadata = dict(extra_metadata or {})
    if isinstance(measurement, Measurement):
        point = extra_metadata.pop("measurement_point_m", ", ".join(repr(float(v)) for v in measurement.tool_point))
        if "frame" in extra_metadata:
            out.write(f"# frame: {extra_metadata.pop('frame')}\n")
        out.write(f"# measurement_point_m: {point}\n")
        out.write(f"# position_std_m: {measurement.position_std!r}\n")
        out.write(f"# orientation_std_rad: {measurement.orientation_std!r}\n")
    else:
        out.write(f"# measurement: {measurement_text(measurement, measurement_name)}\n")
    for key, value in (extra_metadata or {}).items():
        out.write(f"# {key}: {value}\n")
    header = [f"{n}[m]" for n in manipulator.actuator_names]
    header += [f"{n}[{u}]" for n, u in zip(measurement.component_names, measurement.component_units)]
    out.write(",".join(header) + "\n")
    for q, y in zip(np.asarray(data.actuators), np.asarray(data.measured)):
        out.write(",".join(repr(float(v)) for v in (*q, *y)) + "\n")
    return out.getvalue()


def write_measurements(
    path, manipulator, measurement, data: CalibrationData, extra_metadata=None, force=False, measurement_name=None
):
    """Write ``data`` as a measurement CSV (see the module docstring and :func:`measurement_csv`)."""
    write_atomic(path, measurement_csv(manipulator, measurement, data, extra_metadata, measurement_name), force)


def parameters_payload(manipulator, params, **extra) -> dict:
    """``{"model", "parameters": {name: value}, "units", **extra}``: a ``truth.json``. For a
    :class:`jaxcal.FramedParameters`, the geometry under ``"parameters"`` and the frames
    under ``"measurement_frames"``."""
    from ._frames import FramedParameters, frame_values
    from ._instrumented import InstrumentedParameters

    if isinstance(params, FramedParameters):
        return parameters_payload(manipulator, params.geometry, measurement_frames=frame_values(params), **extra)
    if isinstance(params, InstrumentedParameters):
        return parameters_payload(manipulator, params.geometry, instrument_parameters=_instrument_values(params), **extra)
    return {
        "model": manipulator.name,
        "parameters": parameters_as_dict(params),
        "units": dict(zip(parameter_names(params), parameter_units(params))),
        **extra,
    }


def _unique_keys(pairs):
    """``json.loads``'s object hook: an object whose key appears twice is refused (JSON allows
    it and Python keeps the last, silently)."""
    keys = [key for key, _ in pairs]
    for key in keys:
        if keys.count(key) > 1:
            raise _DuplicateKey(key)
    return dict(pairs)


class _DuplicateKey(ValueError):
    pass


def _load_json(path: str):
    text = _read_text(path)
    try:
        return json.loads(text, object_pairs_hook=_unique_keys)
    except _DuplicateKey as error:
        raise JaxcalInputError(f"{path}: the key {error.args[0]!r} appears twice in one object") from None
    except json.JSONDecodeError as error:
        raise JaxcalInputError(f"{path} is not valid JSON: {error}") from None
    except (ValueError, RecursionError) as error:  # an integer of over 4300 digits, deep nesting
        raise JaxcalInputError(f"{path} is not a JSON file jaxcal reads: {error}") from None


def _finite_number(value) -> bool:
    """A JSON number that is finite as a float: not ``true`` (Python's bool is an int), not an
    integer too large for a float."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def read_parameters(path: str, manipulator):
    """Parameters from a ``truth.json`` (``"parameters"``) or ``result.json``
    (``"identified_parameters"``), as the model's parameter pytree."""
    payload = _load_json(path)
    if not isinstance(payload, dict):
        raise JaxcalInputError(f"{path}: expected a JSON object")
    if payload.get("model") != manipulator.name:
        raise JaxcalInputError(f"{path} is for model {payload.get('model')!r}, not {manipulator.name!r}")
    if "identified_parameters" not in payload and "parameters" not in payload:
        diagnostics = payload.get("diagnostics")
        if isinstance(diagnostics, dict) and diagnostics.get("converged") is False:
            raise JaxcalInputError(
                f"{path}: the identification did not converge ({diagnostics.get('status')}), so the "
                "file holds no parameters to use"
            )
        raise JaxcalInputError(f"{path} has no 'parameters' or 'identified_parameters' object")
    values = payload.get("identified_parameters", payload.get("parameters"))
    if not isinstance(values, dict):
        raise JaxcalInputError(f"{path}: 'parameters' must be an object of name: value")
    for name, value in values.items():
        if not _finite_number(value):
            shown = json.dumps(value) if isinstance(value, (bool, type(None))) else repr(value)
            shown = shown if len(shown) <= 40 else shown[:37] + "..."
            raise JaxcalInputError(f"{path}: parameter {name!r} = {shown} is not a finite number")
    try:
        return parameters_from_dict(values, nominal_parameters_of(manipulator))
    except JaxcalInputError as error:
        raise JaxcalInputError(f"{path}: {error} (model {manipulator.name})") from None


_PRIOR_UNITS = {
    "m": (1.0, "m"), "mm": (1e-3, "m"), "um": (1e-6, "m"),
    "rad": (1.0, "rad"), "mrad": (1e-3, "rad"), "urad": (1e-6, "rad"), "deg": (math.pi / 180.0, "rad"),
}
PRIOR_FORMAT = """Prior JSON (jaxcal calibrate --prior): manufacturing tolerances as standard deviations,
a later section winning over an earlier one:

    {"default": {"m": "0.1 mm", "rad": "1 mrad"},        <- by unit, every parameter
     "kinds": {"link_length": "20 um"},                  <- by kind: a field of the parameters
     "parameters": {"platform_joint[0].x": "0.05 mm"}}   <- by name ('jaxcal params' lists them)

A value is a number in SI units (m, rad) or a string '<number> <unit>' with the unit one of
m, mm, um, rad, mrad, urad, deg, of the parameter's kind (a length for a length)."""


def _prior_value(path, where: str, value, unit_of_parameters) -> float:
    if isinstance(value, str):
        number, _, unit = value.strip().partition(" ")
        unit = unit.strip()
        if unit not in _PRIOR_UNITS:
            raise JaxcalInputError(
                f"{path}: {where}: {value!r} needs a unit among {', '.join(_PRIOR_UNITS)} ('0.1 mm'), or a number in SI units"
            )
        try:
            magnitude = float(number)
        except ValueError:
            raise JaxcalInputError(f"{path}: {where}: {number!r} is not a number") from None
        factor, kind = _PRIOR_UNITS[unit]
        wrong = sorted({u for u in unit_of_parameters if u != kind})
        if wrong:
            raise JaxcalInputError(f"{path}: {where}: the unit {unit} is not one of {wrong[0]!r} (the parameter's unit)")
        value = magnitude * factor
    if not _finite_number(value) or not value > 0:
        raise JaxcalInputError(f"{path}: {where}: the standard deviation must be a positive finite number, got {value!r}")
    return float(value)


def read_prior(path: str, manipulator) -> np.ndarray:
    """The prior std (n_params,) of every flat parameter of ``manipulator``, SI units, ``inf``
    where none is given, from a prior JSON (see :data:`PRIOR_FORMAT`). A unit, kind or
    parameter the model does not have is refused naming it."""
    from ._prior import prior_standard_deviations

    payload = _load_json(path)
    if not isinstance(payload, dict):
        raise JaxcalInputError(f"{path}: a prior is a JSON object with 'default', 'kinds' and 'parameters'")
    unknown = sorted(set(payload) - {"default", "kinds", "parameters", "model", "comment"})
    if unknown:
        raise JaxcalInputError(f"{path}: unknown key {unknown[0]!r}; a prior has 'default', 'kinds' and 'parameters'")
    if "model" in payload and payload["model"] != manipulator.name:
        raise JaxcalInputError(f"{path}: a prior for model {payload['model']!r}, not {manipulator.name!r}")
    nominal = nominal_parameters_of(manipulator)
    names, units = parameter_names(nominal), parameter_units(nominal)
    kinds_of = [n.split("[")[0].split(".")[0] for n in names]
    sections = {}
    for section in ("default", "kinds", "parameters"):
        entries = payload.get(section, {})
        if not isinstance(entries, dict):
            raise JaxcalInputError(f"{path}: {section!r} must be an object of name: std")
        converted = {}
        for key, value in entries.items():
            if section == "default":
                covered = [key] if key in ("m", "rad") else []
            elif section == "kinds":
                covered = [u for u, k in zip(units, kinds_of) if k == key]
            else:
                covered = [u for u, n in zip(units, names) if n == key]
            where = f"{section}.{key}"
            # An unknown name is refused by prior_standard_deviations, naming what the model has.
            converted[key] = _prior_value(path, where, value, covered) if covered else value
        sections[section] = converted
    if not any(sections.values()):
        raise JaxcalInputError(f"{path}: the prior gives no std ('default', 'kinds' and 'parameters' are all empty)")
    try:
        std = prior_standard_deviations(nominal, sections["parameters"], sections["kinds"], sections["default"])
    except JaxcalInputError as error:
        raise JaxcalInputError(f"{path}: {error} (model {manipulator.name})") from None
    # A std below what float64 resolves of the parameter would hold it fixed to rounding.
    flat = np.asarray(flatten_parameters(nominal)[0])
    resolution = np.finfo(np.float64).eps * np.maximum(np.abs(flat), 1.0)
    too_small = np.flatnonzero(np.isfinite(std) & (std < resolution))
    if too_small.size:
        i = int(too_small[0])
        raise JaxcalInputError(
            f"{path}: the prior std of {names[i]} is {std[i]:.3g} {units[i]}, below the float64 resolution of the "
            f"parameter ({resolution[i]:.3g} {units[i]}): give at least that"
        )
    return std


def commands_csv(manipulator, targets, inverse, in_output_range, sources: dict, tool=None) -> str:
    """Text of a ``jaxcal compensate`` commands CSV: the targets (SI), the actuator commands
    (empty where not in the workspace), ``in_workspace``, ``in_output_range`` and the full pose
    of the tool the calibrated model predicts (columns ``predicted_<component>``: ``tool``
    (N, 6), :func:`jaxcal.tool_pose`; its task components are the targets)."""
    reachable = np.asarray(inverse.converged & inverse.within_stroke)
    out = io.StringIO()
    out.write("# jaxcal actuator commands (SI units: m, rad)\n")
    out.write(f"# model: {manipulator.name}\n")
    for key, value in sources.items():
        out.write(f"# {key}: {value}\n")
    out.write("# in_workspace: 1 if the calibrated model reaches the target inside the stroke; "
              "commands are left empty where it does not\n")
    point = ", ".join(repr(v) for v in tool_point_of(manipulator))
    out.write(f"# tool_point_m: {point} (platform frame): the targets and the predicted pose are the tool's\n")
    header = [f"{n}[{u}]" for n, u in zip(manipulator.task_names, manipulator.task_units)]
    header += [f"{n}[m]" for n in manipulator.actuator_names]
    header += ["in_workspace", "in_output_range"]
    header += [f"predicted_{n}[{u}]" for n, u in zip(POSE_COMPONENT_NAMES, POSE_COMPONENT_UNITS)]
    out.write(",".join(header) + "\n")
    actuators = np.asarray(inverse.actuators)
    poses = np.asarray(inverse.pose if tool is None else tool)
    for k in range(targets.shape[0]):
        cells = [repr(float(v)) for v in targets[k]]
        if reachable[k]:
            cells += [repr(float(v)) for v in actuators[k]]
            tail = [repr(float(v)) for v in poses[k]]
        else:
            cells += [""] * manipulator.n_actuators
            tail = [""] * 6
        cells += [str(int(reachable[k])), str(int(in_output_range[k]))] + tail
        out.write(",".join(cells) + "\n")
    return out.getvalue()


#: Rows of a compensation table per piece of :func:`table_csv_pieces`.
TABLE_ROWS_PER_PIECE = 4096


def table_csv_pieces(manipulator, table, errors: dict, sources: dict):
    """The text of a ``jaxcal export`` compensation table, in pieces (the header, then blocks
    of rows) for :func:`write_atomic` to stream, so that the whole text is never held: one row
    per grid node, the task coordinates (SI), the calibrated model's commands and their
    corrections (commands minus the nominal model's; both empty where not reachable, flagged
    ``in_workspace=0``); the grid and its interpolation errors (``errors``: {"actuators" |
    "corrections": InterpolationError}) in the header."""
    out = io.StringIO()
    out.write("# jaxcal compensation table (SI units: m, rad): commands at a regular grid of the output range\n")
    out.write(f"# model: {manipulator.name}\n")
    for key, value in sources.items():
        out.write(f"# {key}: {value}\n")
    out.write("# grid: " + " x ".join(f"{g} {n}" for g, n in zip(table.shape, manipulator.task_names))
              + " nodes, the last coordinate varying fastest\n")
    for name, axis in zip(manipulator.task_names, (np.asarray(a) for a in table.axes)):
        out.write(f"# axis_{name}: {float(axis[0])!r} .. {float(axis[-1])!r}, step {float(axis[1] - axis[0])!r}\n")
    for values, error in errors.items():
        out.write(f"# interpolation_error_{values} (multilinear, at {error.evaluated} of {error.midpoints} cell "
                  f"midpoints): commands max {error.max_command_error!r} m; position max "
                  f"{error.max_position_error!r} m; tilt max {error.max_tilt_error!r} rad\n")
    header = [f"{n}[{u}]" for n, u in zip(manipulator.task_names, manipulator.task_units)]
    header += [f"{n}[m]" for n in manipulator.actuator_names]
    header += [f"correction_{n}[m]" for n in manipulator.actuator_names] + ["in_workspace"]
    out.write(",".join(header) + "\n")
    yield out.getvalue()
    reachable, tasks, actuators, corrections = (
        np.asarray(a) for a in (table.reachable, table.tasks, table.actuators, table.corrections)
    )
    for start in range(0, tasks.shape[0], TABLE_ROWS_PER_PIECE):
        out = io.StringIO()
        for k in range(start, min(start + TABLE_ROWS_PER_PIECE, tasks.shape[0])):
            cells = [repr(float(v)) for v in tasks[k]]
            for values in (actuators[k], corrections[k]):
                cells += [repr(float(v)) if np.isfinite(v) else "" for v in values] if reachable[k] else [""] * len(values)
            out.write(",".join(cells + [str(int(reachable[k]))]) + "\n")
        yield out.getvalue()


def _floats(values) -> list:
    return np.asarray(values, dtype=np.float64).tolist()


def _outliers_payload(problem, identification, lines) -> tuple:
    """``(robust, outliers)`` of ``result.json``: the robust loss and scale, and each
    down-weighted pose with its line in the file and its residual in um and urad."""
    from ._robust import OUTLIER_WEIGHT, pose_residuals

    report = pose_residuals(problem, identification)
    robust = problem.robust
    settings = {
        "loss": robust.loss,
        "tuning_constant": robust.tuning_constant,
        "scale": robust.scale,
        "scale_value": report.scale,
        "outlier_weight": OUTLIER_WEIGHT,
        # Poses whose weight the loss lowered at all (Huber lowers a clean tail a little).
        "down_weighted_poses": int(np.sum((np.asarray(problem.data.row_weights) > 0) & (report.weights < 1.0 - 1e-9))),
    }
    components = problem.measurement.component_names
    lengths = np.asarray([unit == "m" for unit in problem.measurement.component_units])
    outliers = []
    for k in report.outliers:
        residual = report.residuals[k]
        entry = {
            "line": int(lines[k]) if lines is not None else None,
            "row": k + 1,
            "weight": float(report.weights[k]),
            "standardised_residual": float(report.standardised_residuals[k]),
            # The lengths' and the angles' parts (for a pose: position and orientation).
            "position_residual_um": float(np.linalg.norm(residual[lengths]) * 1e6) if lengths.any() else None,
            "orientation_residual_urad": float(np.linalg.norm(residual[~lengths]) * 1e6) if (~lengths).any() else None,
            "residual": {
                f"{name}_{'um' if length else 'urad'}": float(value * 1e6)
                for name, length, value in zip(components, lengths, residual)
            },
        }
        outliers.append(entry)
    return settings, outliers


def result_payload(problem, calibration, uncertainty, lines=None, **sources) -> dict:
    """The ``result.json`` of ``jaxcal calibrate``: the method and its parameter, the
    identified set (the second stage's where there is one; ``diagnostics.first_stage`` says
    how the first ended), every diagnostic (``gap_ratio`` for TSVD with a rule), the
    uncertainty with the bias estimate (``uncertainty.bias``, null for LS), the warnings of
    :func:`jaxcal.calibrate` (``"warnings"``, a list of str), and the parameters (under
    ``"identified_parameters"`` only when the identification converged; otherwise the best
    iterate is kept for inspection under ``"best_iterate_parameters"``, which no command reads).
    A robust identification adds ``"robust"`` (loss, tuning constant, scale) and ``"outliers"``:
    each pose of weight below 0.5, with its ``line`` in the measurement file (``lines``: the
    file's line of each pose, :attr:`jaxcal.MeasurementFile.lines`), its weight, standardised
    residual and residual (``position_residual_um``, ``orientation_residual_urad``, and per
    component in um and urad). A prior adds ``"prior"``: the std of each parameter that has one."""
    from ._identification import status_names

    identification = calibration.identification
    iterations = int(identification.iterations)
    final, initial = identification.final, identification.initial
    diagnostics = {
        "status": str(status_names(identification.status)),
        "converged": bool(identification.converged),
        "diverged": bool(identification.diverged),
        "iterations": iterations,
        "rank": int(identification.rank),
        "condition_number": float(final.condition_number),
        "condition_number_at_start": float(initial.condition_number),
        "effective_rank": float(final.effective_rank),
        "singular_values": _floats(final.singular_values),
        "filter_factors": _floats(final.filter_factors),
        "residual_norm_before": float(identification.initial_residual_norm),
        "residual_norm_after": float(identification.final_residual_norm),
        "residual_history": _floats(np.asarray(identification.residual_history)[: iterations + 1]),
        "step_history": _floats(np.asarray(identification.step_history)[:iterations]),
    }
    choice = calibration.choice
    if choice is not None and choice.gap_ratio is not None:
        diagnostics["gap_ratio"] = choice.gap_ratio  # s_k / s_(k+1) at the chosen k
    first = calibration.first_stage
    if first is not None:
        diagnostics["first_stage"] = {
            "identified": calibration.first_stage_parameters,
            # The second stage's parameters the data does not resolve, held at this stage's values.
            "held_by_second_stage": held_names(problem),
            "status": str(status_names(first.status)),
            "converged": bool(first.converged),
            "iterations": int(first.iterations),
            "residual_norm_after": float(first.final_residual_norm),
        }
    names = problem.identified_names
    payload = {
        "model": problem.manipulator.name,
        **sources,
        "dof": problem.measurement.dof,
        "poses": int(np.sum(np.asarray(problem.data.row_weights) > 0)),  # not the padding
        "method": calibration.method,
        "parameter": calibration.parameter,
        "rule": calibration.rule,
        "identified": names,
        "diagnostics": diagnostics,
        "uncertainty": {
            "standard_errors": dict(zip(names, _floats(uncertainty.standard_errors))),
            "residual_variance": uncertainty.residual_variance,
            "degrees_of_freedom": uncertainty.degrees_of_freedom,
            "correlation_threshold": uncertainty.correlation_threshold,
            "correlations": [p._asdict() for p in uncertainty.correlations],
            # What the regularisation leaves: null for least squares, which filters nothing.
            "bias": None if uncertainty.bias is None else dict(zip(names, _floats(uncertainty.bias))),
        },
        "warnings": list(calibration.warnings),
    }
    if problem.robust is not None:
        payload["robust"], payload["outliers"] = _outliers_payload(problem, identification, lines)
    if problem.prior_precision is not None:
        all_names = parameter_names(identification.params)
        std = np.asarray(problem.prior_std)
        payload["prior"] = {all_names[i]: float(std[i]) for i in range(std.size) if np.isfinite(std[i])}
    payload |= {
        "units": dict(zip(parameter_names(identification.params), parameter_units(identification.params))),
    }
    params = identification.params
    frames = _frames_payload(problem, params)
    if frames is not None:
        payload["measurement_frames"] = frames
        params = params.geometry  # in the base frame: what evaluate, compensate and export read
    from ._instrumented import InstrumentedParameters

    if isinstance(params, InstrumentedParameters):  # the instrument's own, apart from the geometry
        payload["instrument_parameters"] = _instrument_values(params)
        params = params.geometry
    key = "identified_parameters" if diagnostics["converged"] else "best_iterate_parameters"
    payload[key] = parameters_as_dict(params)
    return payload


def _instrument_values(params) -> dict:
    """The instrument's own parameters of an :class:`jaxcal.InstrumentedParameters` by name
    (SI units), with their units."""
    own = params.instrument
    return {"values": parameters_as_dict(own), "units": dict(zip(parameter_names(own), parameter_units(own)))}


def _frames_payload(problem, params):
    """``result.json``'s ``"measurement_frames"`` where the problem identified them, else None."""
    from ._frames import FramedParameters, frame_values

    if not isinstance(params, FramedParameters):
        return None
    frames = problem.manipulator
    return {
        "frame": "instrument" if frames.instrument else "base",
        "target_point": "identified" if frames.target is not None else "known",
        **frame_values(params),
        "datum": (
            f"{0 if problem.datum_rows is None else int(problem.datum_rows.shape[0])} inner constraints: of the "
            "parameters that explain the measurements equally, the geometry closest to the nominal one in tolerance "
            "units (0.1 mm, 1 mrad) defines the base frame; the data fix it only to within the weakest geometric "
            "combinations, so judge the result with jaxcal evaluate --align"
        ),
    }


def write_result(path, problem, calibration, uncertainty, force: bool = False, lines=None, **sources) -> None:
    """Write the ``result.json`` of a calibration (see :func:`result_payload`)."""
    write_json(path, result_payload(problem, calibration, uncertainty, lines, **sources), force)


def write_parameters(path, manipulator, params, force: bool = False, **extra) -> None:
    """Write a parameters file (a ``truth.json``: see :func:`parameters_payload`)."""
    write_json(path, parameters_payload(manipulator, params, **extra), force)


# Plan files (jaxcal design poses): the poses a user takes to the machine.
#
# The plan file: the poses a user takes to the machine (CSV, SI units in the header).
#
# ::
#
#     # jaxcal measurement plan (SI units: m, rad; R = Rx(alpha) Ry(beta) Rz(gamma))
#     # model: 3prs
#     # dof: 5
#     # criterion: o1
#     z[m],alpha[rad],beta[rad],q0[m],q1[m],q2[m]
#     -0.2312,0.1021,-0.3349,0.1104,0.1432,0.0981
#
# One row per pose: the task coordinates (the model's ``task_names``), then the actuator commands
# the nominal inverse kinematics gives for them (the model's ``actuator_names``). On reading, the
# task coordinates are what counts (in any unit the measurement files accept: ``[mm]``,
# ``[deg]``); the actuator columns may be left out, and where they are present they must be this
# model's. The commands are recomputed from the task coordinates by whoever reads the plan, with
# the geometry they hold.


def plan_csv(manipulator, tasks, actuators, metadata: dict = None) -> str:
    """Text of a plan file of ``tasks`` (N, n_task) and their commands ``actuators``
    (N, n_actuators), SI units."""
    out = io.StringIO()
    out.write("# jaxcal measurement plan (SI units: m, rad; R = Rx(alpha) Ry(beta) Rz(gamma))\n")
    out.write(f"# model: {manipulator.name}\n")
    for key, value in (metadata or {}).items():
        out.write(f"# {key}: {value}\n")
    header = [f"{n}[{u}]" for n, u in zip(manipulator.task_names, manipulator.task_units)]
    header += [f"{n}[m]" for n in manipulator.actuator_names]
    out.write(",".join(header) + "\n")
    for t, q in zip(np.asarray(tasks), np.asarray(actuators)):
        out.write(",".join(repr(float(v)) for v in (*t, *q)) + "\n")
    return out.getvalue()


def write_plan(path: str, manipulator, tasks, actuators, metadata: dict = None, force: bool = False) -> None:
    """Write a plan file (atomically; an existing file only with ``force``)."""
    write_atomic(path, plan_csv(manipulator, tasks, actuators, metadata), force)


def read_plan(path: str, manipulator, with_commands: bool = False):
    """``(tasks (N, n_task) in SI units, metadata dict)`` of a plan file for ``manipulator``;
    with ``with_commands``, a third item: the file's command columns (N, n_actuators) in SI
    units where it has all of them, else None (the poses are the task coordinates; the commands
    are what the nominal inverse kinematics gave when the plan was written).

    Refused with a :class:`jaxcal.JaxcalInputError` naming the row or column: another model's
    file or columns, missing or unknown columns, values that are not numbers, and task
    coordinates outside the model's output range."""
    table = _parse_csv(path)
    if "model" in table.metadata and table.metadata["model"] != manipulator.name:
        raise JaxcalInputError(
            f"{path}: a plan for model {table.metadata['model']!r}, not {manipulator.name!r}"
        )
    names = [n for n, _ in table.columns]
    _other_models_columns(path, manipulator, names)
    tasks, actuators = list(manipulator.task_names), list(manipulator.actuator_names)
    missing = [n for n in tasks if n not in names]
    unknown = [n for n in names if n not in tasks + actuators]
    if missing or unknown:
        raise JaxcalInputError(
            f"{path}: a plan for {manipulator.name!r} has the columns {tasks} (task coordinates) and "
            f"optionally {actuators} (commands); "
            + (f"missing {missing}" if missing else "")
            + ("; " if missing and unknown else "")
            + (f"unknown {unknown}" if unknown else "")
            + f" (line {table.header_line})"
        )
    values = _numeric_rows(path, table.columns, table.rows, _unit_scales(path, table.columns))
    plan = values[:, [names.index(n) for n in tasks]]
    lower, upper = (np.asarray(b) for b in manipulator.output_range_bounds)
    slack = 1e-12  # as jaxcal.within_output_range: a grid point on a limit is inside
    outside = np.flatnonzero(np.any((plan < lower - slack) | (plan > upper + slack), axis=-1))
    if outside.size:
        row = int(outside[0])
        raise JaxcalInputError(
            f"{path}: row {row + 1} (line {table.rows[row][0]}) lies outside the output range of "
            f"{manipulator.name} ("
            + ", ".join(f"{n} in [{lo:.6g}, {hi:.6g}] {u}" for n, lo, hi, u in zip(tasks, lower, upper, manipulator.task_units))
            + ")"
            + (f"; {outside.size} rows in all" if outside.size > 1 else "")
        )
    if not with_commands:
        return plan, table.metadata
    given = [n for n in actuators if n in names]
    if given and len(given) != len(actuators):
        raise JaxcalInputError(f"{path}: a plan gives all of the command columns {actuators} or none, not {given} "
                               f"(line {table.header_line})")
    commands = values[:, [names.index(n) for n in actuators]] if given else None
    return plan, table.metadata, commands
