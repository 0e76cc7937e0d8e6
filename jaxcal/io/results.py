"""The command line's output tables and the calibration report: actuator commands, the
compensation table (streamed), and ``result.json``."""

import io

import numpy as np

from .._kinematics.manipulator import POSE_COMPONENT_NAMES, POSE_COMPONENT_UNITS, tool_point_of
from .._kinematics.parameters import parameters_as_dict, parameter_names, parameter_units
from .._calibration.stages import held_names
from .files import write_json


def commands_csv(manipulator, targets, inverse, in_output_range, sources: dict, tool=None) -> str:
    """Text of a ``jaxcal compensate`` commands CSV: the targets (SI), the actuator commands
    (empty where not in the workspace), ``in_workspace``, ``in_output_range`` and the full pose
    of the tool the calibrated model predicts (columns ``predicted_<component>``: ``tool``
    (N, 6), :func:`jaxcal.internal.tool_pose`; its task components are the targets)."""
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
    from .._identification.robust import OUTLIER_WEIGHT, pose_residuals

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
    file's line of each pose, :attr:`jaxcal.io.MeasurementFile.lines`), its weight, standardised
    residual and residual (``position_residual_um``, ``orientation_residual_urad``, and per
    component in um and urad). A prior adds ``"prior"``: the std of each parameter that has one."""
    from .._calibration.identify import status_names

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
    from .._measurement.instrumented import InstrumentedParameters

    if isinstance(params, InstrumentedParameters):  # the instrument's own, apart from the geometry
        payload["instrument_parameters"] = instrument_values(params)
        params = params.geometry
    key = "identified_parameters" if diagnostics["converged"] else "best_iterate_parameters"
    payload[key] = parameters_as_dict(params)
    return payload


def instrument_values(params) -> dict:
    """The instrument's own parameters of an :class:`jaxcal.internal.InstrumentedParameters` by name
    (SI units), with their units."""
    own = params.instrument
    return {"values": parameters_as_dict(own), "units": dict(zip(parameter_names(own), parameter_units(own)))}


def _frames_payload(problem, params):
    """``result.json``'s ``"measurement_frames"`` where the problem identified them, else None."""
    from .._identification.frames import FramedParameters, frame_values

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
