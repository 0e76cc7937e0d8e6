"""Measurement plan files (``jaxcal design poses``): the poses to measure, as task
coordinates and the actuator commands that reach them."""

import io

import numpy as np

from .._core.errors import JaxcalInputError
from .files import write_atomic
from .measurement_files import other_models_columns
from .tables import numeric_rows, parse_csv, unit_scales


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
    table = parse_csv(path)
    if "model" in table.metadata and table.metadata["model"] != manipulator.name:
        raise JaxcalInputError(
            f"{path}: a plan for model {table.metadata['model']!r}, not {manipulator.name!r}"
        )
    names = [n for n, _ in table.columns]
    other_models_columns(path, manipulator, names)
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
    values = numeric_rows(path, table.columns, table.rows, unit_scales(path, table.columns))
    plan = values[:, [names.index(n) for n in tasks]]
    lower, upper = (np.asarray(b) for b in manipulator.output_range_bounds)
    slack = 1e-12  # as jaxcal.internal.within_output_range: a grid point on a limit is inside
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
