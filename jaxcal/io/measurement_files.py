"""Measurement and target CSV files (the format: :data:`MEASUREMENT_FORMAT`), and the
measurement setup a file asks for (:func:`measurement_setup`)."""

import io
import math
from typing import NamedTuple, Optional

import numpy as np

from .._measurement.data import CalibrationData
from .._core.errors import JaxcalInputError
from .._kinematics.manipulator import POSE_COMPONENT_NAMES, AbstractManipulator, nominal_parameters_of
from .._kinematics.parameters import AbstractParameters
from .._measurement.instrumented import Instrumented
from .._measurement.measurement import Measurement
from .._identification.frames import MeasurementFrames, initial_alignment
from .instruments import measurement_text, parse_measurement
from .files import write_atomic
from .tables import numeric_rows, parse_csv, parse_floats, unit_scales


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
  datum (see jaxcal/_identification/frames.py and docs/file_formats.md).
"""


_DOF_BY_COMPONENTS = {
    ("x", "y", "z"): 3,
    ("x", "y", "z", "alpha", "beta"): 5,
    ("x", "y", "z", "alpha", "beta", "gamma"): 6,
}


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
        if point is None:  # identified (jaxcal.io.measurement_setup): the model's point to start from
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


def other_models_columns(path, manipulator, names):
    from ..models import MODELS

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
    table = parse_csv(path)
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
    other_models_columns(path, manipulator, names)
    missing = [n for n in actuator_names if n not in names]
    if missing:
        present = [n for n in names if n.startswith("q")]
        raise JaxcalInputError(
            f"{path}: model {manipulator.name!r} has {len(actuator_names)} actuator columns "
            f"{actuator_names}; missing {missing}" + (f" (found {present})" if present else "")
        )
    components = _component_columns(path, table, manipulator, names, instrument)
    kinds = None if instrument is None else dict(zip(instrument.component_names, instrument.component_units))
    values = numeric_rows(path, columns, data_rows, unit_scales(path, columns, kinds))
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
    table = parse_csv(path)
    names = [n for n, _ in table.columns]
    wanted = list(manipulator.task_names)
    if sorted(names) != sorted(wanted):
        raise JaxcalInputError(
            f"{path}: target columns must be the task coordinates {wanted} of model "
            f"{manipulator.name!r}, got {names} (line {table.header_line})"
        )
    values = numeric_rows(path, table.columns, table.rows, unit_scales(path, table.columns))
    return values[:, [names.index(n) for n in wanted]]


# Output formats.


def measurement_csv(manipulator, measurement, data: CalibrationData, extra_metadata=None, measurement_name=None) -> str:
    """Text of a measurement CSV (SI units) of ``data``; ``extra_metadata`` may set
    ``"frame"`` and ``"measurement_point_m"`` (e.g. ``"unknown"``), written in their places.
    An instrument other than the pose is declared in a ``# measurement:`` line
    (:func:`jaxcal.io.measurement_text`; ``measurement_name`` is the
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


class MeasurementSetup(NamedTuple):
    """What a measurement file asks to identify (:func:`measurement_setup`).

    - `manipulator`: the manipulator, or a :class:`MeasurementFrames` around it where the file
      is in the instrument frame or its target point is not known.
    - `measurement`: the measurement model.
    - `reference`: the reference (and start) of the identification: the nominal parameters,
      with the instrument transform of :func:`initial_alignment` where there is one.
    - `prior`: ``{name: std}`` of the target point where the file gives it with a standard
      deviation (SI units), else None.
    """

    manipulator: AbstractManipulator
    measurement: Measurement
    reference: AbstractParameters
    prior: Optional[dict]


def measurement_setup(file, manipulator: AbstractManipulator, position_std=None, orientation_std=None) -> MeasurementSetup:
    """The :class:`MeasurementSetup` of a :class:`jaxcal.io.MeasurementFile` for ``manipulator``:
    its ``# frame:``, ``# measurement_point_m:`` (numbers, or ``unknown``) and
    ``# measurement_point_std_m:``; noise std as :meth:`jaxcal.io.MeasurementFile.measurement`.
    A file that declares an instrument with unknowns of its own (``# measurement:``) is
    identified with it: the manipulator is then :class:`jaxcal.Instrumented`."""
    measurement = file.measurement(manipulator, position_std, orientation_std)
    if file.instrument is not None:
        if measurement.nominal_parameters() is not None:
            manipulator = Instrumented(manipulator, measurement)
        return MeasurementSetup(manipulator, measurement, nominal_parameters_of(manipulator), None)
    frame, point, point_std = file.frames(manipulator)
    identify_target = point is None or point_std is not None
    if frame == "base" and not identify_target:
        return MeasurementSetup(manipulator, measurement, nominal_parameters_of(manipulator), None)
    start = manipulator.measurement_point if point is None else point
    frames = MeasurementFrames(manipulator, instrument=frame == "instrument", target=tuple(start) if identify_target else None)
    if identify_target:
        measurement = Measurement(measurement.dof, measurement.position_std, measurement.orientation_std, (0.0, 0.0, 0.0))
    prior = None
    if point_std is not None:
        prior = {f"target_point.{axis}": float(s) for axis, s in zip(("x", "y", "z"), point_std)}
    reference = initial_alignment(frames, file.data, measurement)
    return MeasurementSetup(frames, measurement, reference, prior)

