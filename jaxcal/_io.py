"""Files: the measurement CSV format, parameter JSON files, and atomic writes.

Measurement CSV (one pose per row)::

    # jaxcal measurements                      <- comment lines start with '#', anywhere
    # model: 3prs                              <- optional; checked against --model
    # measurement_point_m: 0.0, 0.0, -0.1     <- optional; measured point, platform frame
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
  (5-DOF); plus gamma (6-DOF). Angles as in ``jaxcal``: ``R = Rx(alpha) Ry(beta) Rz(gamma)``.

Every problem with a file raises :class:`jaxcal.JaxcalInputError` naming the line, row or
column. Output files are written to a temporary file beside the target and renamed into place,
so no reader ever sees half a file; input files are only ever read.
"""

import csv
import io
import json
import math
import os
import tempfile

import numpy as np

from ._errors import JaxcalInputError
from ._manipulator import POSE_COMPONENT_NAMES

_LENGTH_UNITS = {"m": 1.0, "mm": 1e-3}
_ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0}
_DOF_BY_COMPONENTS = {
    ("x", "y", "z"): 3,
    ("x", "y", "z", "alpha", "beta"): 5,
    ("x", "y", "z", "alpha", "beta", "gamma"): 6,
}


class MeasurementFile:
    """A measurement CSV read into SI units.

    **Attributes:** ``actuators`` (N, n_actuators) m; ``measured`` (N, dof) m and rad;
    ``weights`` (N,); ``dof``; ``metadata`` (dict of the ``# key: value`` comment lines);
    ``path``.
    """

    def __init__(self, path, actuators, measured, weights, dof, metadata):
        self.path, self.actuators, self.measured = path, actuators, measured
        self.weights, self.dof, self.metadata = weights, dof, metadata


def _split_unit(column: str):
    name = column.strip()
    if name.endswith("]") and "[" in name:
        name, unit = name[:-1].split("[", 1)
        return name.strip(), unit.strip()
    return name, None


def _parse_csv(path: str):
    """``(metadata, header_line, columns [(name, unit)], data_rows [(line, cells)])``."""
    try:
        with open(path, newline="") as handle:
            text = handle.read()
    except OSError as error:
        raise JaxcalInputError(f"cannot read {path}: {error.strerror}") from None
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
        rows.append((line_number, next(csv.reader([line]))))
    if not rows:
        raise JaxcalInputError(f"{path}: the file is empty (no header, no rows)")
    header_line, header = rows[0]
    columns = [_split_unit(c) for c in header]
    names = [n for n, _ in columns]
    for i, name in enumerate(names):
        if names.index(name) != i:
            raise JaxcalInputError(f"{path}: column {name!r} appears twice in the header")
    return metadata, header_line, columns, rows[1:]


def _unit_scales(path: str, columns) -> list:
    """SI conversion factor of each column (angles: rad/deg, weight: none, else m/mm)."""
    scales = []
    for name, unit in columns:
        if name in ("alpha", "beta", "gamma"):
            table = _ANGLE_UNITS
        elif name == "weight":
            table = {}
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


def read_measurements(path: str, manipulator) -> MeasurementFile:
    """Read and validate a measurement CSV for ``manipulator`` (see the module docstring)."""
    from .models import MODELS

    metadata, header_line, columns, data_rows = _parse_csv(path)
    if "model" in metadata and metadata["model"] != manipulator.name:
        raise JaxcalInputError(
            f"{path}: the file is for model {metadata['model']!r} (its '# model:' line), "
            f"not {manipulator.name!r}"
        )
    names = [n for n, _ in columns]
    actuator_names = list(manipulator.actuator_names)
    for other_name, other in MODELS.items():
        if other_name != manipulator.name and set(other.actuator_names) <= set(names) and not (
            set(actuator_names) <= set(names)
        ):
            raise JaxcalInputError(
                f"{path}: the actuator columns {list(other.actuator_names)} are those of model "
                f"{other_name!r}, not {manipulator.name!r} (which needs {actuator_names})"
            )
    known = set(actuator_names) | set(POSE_COMPONENT_NAMES) | {"weight"}
    unknown = [n for n in names if n not in known]
    if unknown:
        raise JaxcalInputError(
            f"{path}: unknown column {unknown[0]!r} (line {header_line}); expected the actuator "
            f"columns {actuator_names}, pose components {list(POSE_COMPONENT_NAMES)} and "
            "optionally 'weight'"
        )
    missing = [n for n in actuator_names if n not in names]
    if missing:
        present = [n for n in names if n.startswith("q")]
        raise JaxcalInputError(
            f"{path}: model {manipulator.name!r} has {len(actuator_names)} actuator columns "
            f"{actuator_names}; missing {missing}" + (f" (found {present})" if present else "")
        )
    components = tuple(c for c in POSE_COMPONENT_NAMES if c in names)
    if components not in _DOF_BY_COMPONENTS:
        raise JaxcalInputError(
            f"{path}: pose columns {list(components)} are no measurement jaxcal knows; use "
            "x,y,z (3-DOF), x,y,z,alpha,beta (5-DOF) or x,y,z,alpha,beta,gamma (6-DOF)"
        )
    values = _numeric_rows(path, columns, data_rows, _unit_scales(path, columns))
    seen = {}
    for r, row in enumerate(values, start=1):
        key = row.tobytes()
        if key in seen:
            raise JaxcalInputError(
                f"{path}: row {r} (line {data_rows[r - 1][0]}) duplicates row {seen[key]}"
            )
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
    measured = values[:, [names.index(n) for n in components]]
    return MeasurementFile(path, actuators, measured, weights, _DOF_BY_COMPONENTS[components], metadata)


def read_targets(path: str, manipulator):
    """Target task coordinates (N, n_task) in SI units from a CSV whose columns are the model's
    task coordinates (``z[mm],alpha[deg],beta[deg]`` for the 3-PRS, ``alpha,beta`` for the
    tracker), in any order, units as in measurement files."""
    _, header_line, columns, data_rows = _parse_csv(path)
    names = [n for n, _ in columns]
    wanted = list(manipulator.task_names)
    if sorted(names) != sorted(wanted):
        raise JaxcalInputError(
            f"{path}: target columns must be the task coordinates {wanted} of model "
            f"{manipulator.name!r}, got {names} (line {header_line})"
        )
    values = _numeric_rows(path, columns, data_rows, _unit_scales(path, columns))
    return values[:, [names.index(n) for n in wanted]]


def measurement_csv(manipulator, measurement, actuators, measured, extra_metadata=None) -> str:
    """Text of a measurement CSV (SI units) for ``measured`` (N, dof) at ``actuators``."""
    out = io.StringIO()
    out.write("# jaxcal measurements (SI units: m, rad; R = Rx(alpha) Ry(beta) Rz(gamma))\n")
    out.write(f"# model: {manipulator.name}\n")
    out.write("# measurement_point_m: " + ", ".join(repr(float(v)) for v in measurement.tool_point) + "\n")
    out.write(f"# position_std_m: {measurement.position_std!r}\n")
    out.write(f"# orientation_std_rad: {measurement.orientation_std!r}\n")
    for key, value in (extra_metadata or {}).items():
        out.write(f"# {key}: {value}\n")
    units = measurement.component_units
    header = [f"{n}[m]" for n in manipulator.actuator_names]
    header += [f"{n}[{u}]" for n, u in zip(measurement.component_names, units)]
    out.write(",".join(header) + "\n")
    for q, y in zip(np.asarray(actuators), np.asarray(measured)):
        out.write(",".join(repr(float(v)) for v in (*q, *y)) + "\n")
    return out.getvalue()


def write_atomic(path: str, text: str, force: bool = False) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename.

    Refuses to replace an existing file unless ``force``.
    """
    if os.path.exists(path) and not force:
        raise JaxcalInputError(f"{path} exists; pass --force to overwrite it")
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise JaxcalInputError(f"cannot write {path}: no directory {directory}")
    handle, temporary = tempfile.mkstemp(dir=directory, prefix=".jaxcal-", suffix=".tmp")
    try:
        with os.fdopen(handle, "w") as stream:
            stream.write(text)
        os.replace(temporary, path)
    except BaseException:
        if os.path.exists(temporary):
            os.unlink(temporary)
        raise


def write_json(path: str, payload: dict, force: bool = False) -> None:
    write_atomic(path, json.dumps(payload, indent=2) + "\n", force)


def read_parameters_json(path: str, manipulator):
    """Parameters from a ``truth.json`` (``"parameters"``) or ``result.json``
    (``"identified_parameters"``), as the model's parameter pytree."""
    from ._manipulator import flatten_parameters, parameter_names

    try:
        with open(path) as handle:
            payload = json.load(handle)
    except OSError as error:
        raise JaxcalInputError(f"cannot read {path}: {error.strerror}") from None
    except json.JSONDecodeError as error:
        raise JaxcalInputError(f"{path} is not valid JSON: {error}") from None
    if not isinstance(payload, dict):
        raise JaxcalInputError(f"{path}: expected a JSON object")
    if payload.get("model") != manipulator.name:
        raise JaxcalInputError(
            f"{path} is for model {payload.get('model')!r}, not {manipulator.name!r}"
        )
    values = payload.get("identified_parameters", payload.get("parameters"))
    if not isinstance(values, dict):
        raise JaxcalInputError(f"{path} has no 'parameters' or 'identified_parameters' object")
    nominal = manipulator.nominal_parameters()
    names = parameter_names(nominal)
    unknown = sorted(set(values) - set(names))
    if unknown:
        raise JaxcalInputError(f"{path}: unknown parameter {unknown[0]!r} for model {manipulator.name}")
    missing = [n for n in names if n not in values]
    if missing:
        raise JaxcalInputError(f"{path}: parameter {missing[0]!r} is missing")
    flat = []
    for name in names:
        value = values[name]
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            raise JaxcalInputError(f"{path}: parameter {name!r} = {value!r} is not a finite number")
        flat.append(float(value))
    _, unflatten = flatten_parameters(nominal)
    import jax.numpy as jnp

    return unflatten(jnp.asarray(flat))
