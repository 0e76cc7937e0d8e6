"""``jaxcal calibrate``, ``evaluate``, ``compensate`` and ``export``: the calibration workflow."""

import os
import sys

from .._core.errors import JaxcalInputError
from .._kinematics.manipulator import nominal_parameters_of, tool_point_of
from .._calibration.methods import DEFAULT_RULE
from .._calibration.stages import held_names
from .._evaluation.output_errors import GRID_CHUNK, grid_output_error_statistics
from .._core.sizes import check_memory, kinematics_bytes
from ._common import Progress, ComputationFailed, describe, emit, error_line, instrument, model, task_error_line


#: The most targets ``jaxcal evaluate`` takes: its chunks keep the memory bounded, not the time.
MAX_EVALUATION_TARGETS = 10**9
#: Seconds a target of ``jaxcal evaluate``'s grid costs on a 2-core machine (low, high), for the
#: up-front estimate: measured 26 us on the 3-PRS (216,000 targets) and 38 us on the hexapod
#: (117,649), wall time less the command's start, with the programs in the cache.
SECONDS_PER_TARGET = (20e-6, 40e-6)


def calibrate(args) -> None:
    import numpy as np

    import jaxcal
    from .._measurement.data import pose_bucket
    from ..io.files import check_output_path, write_json
    from ..io.results import result_payload
    from ..io.tables import parse_floats

    # Options that mean nothing with the others given: refused before anything is read.
    if args.method == "ls" and args.param != "auto":
        raise JaxcalInputError("--param does not apply to --method ls")
    if args.rule is not None and args.param != "auto":
        raise JaxcalInputError(f"--rule chooses --param auto; with --param {args.param} it has nothing to choose")
    if args.robust_scale is not None and args.robust is None:
        raise JaxcalInputError("--robust-scale sets the scale of a robust loss: give --robust too")
    rule = DEFAULT_RULE if args.rule is None else args.rule
    manipulator = model(args)
    check_output_path(args.out, args.force)
    given, text = instrument(args)
    file = jaxcal.io.read_measurements(args.measurements, manipulator, given)
    setup = jaxcal.io.measurement_setup(file, manipulator, args.position_std, args.orientation_std)
    manipulator, measurement = setup.manipulator, setup.measurement  # with its frames, where the file asks
    second = jaxcal.internal.resolve_second_stage(manipulator, measurement, args.base) if args.second_stage == "auto" else ()
    identified = second or jaxcal.internal.resolve_identified(manipulator, measurement, args.base)
    if file.data.measured.size < len(identified):
        raise JaxcalInputError(
            f"{args.measurements}: {file.data.n_poses} poses x {file.dof} components = "
            f"{file.data.measured.size} measurements, fewer than the {len(identified)} parameters to identify"
        )
    parameter = args.param
    if parameter != "auto":
        values = parse_floats(args.param, "--param")
        if len(values) != 1:
            raise JaxcalInputError(f"--param takes 'auto' or one number, got {args.param!r}")
        parameter = values[0]
    prior = None if args.prior is None else jaxcal.io.read_prior(args.prior, manipulator)
    if setup.prior is not None:  # the header's target std, where the prior file gives none
        header = jaxcal.internal.prior_standard_deviations(setup.reference, parameters=setup.prior)
        prior = header if prior is None else np.where(np.isfinite(prior), prior, header)
    scale = {} if args.robust_scale is None else {"scale": args.robust_scale}  # else RobustLoss's default
    robust = None if args.robust is None else jaxcal.RobustLoss(args.robust, **scale)
    if args.max_iterations is not None and args.max_iterations < 1:
        raise JaxcalInputError(f"--max-iterations must be a positive integer, got {args.max_iterations}")
    options = {} if args.max_iterations is None else {"max_iterations": args.max_iterations}
    # Padded with zero-weight rows to its pose bucket: a file of another length in the same
    # bucket reuses every compiled program.
    data = file.data.padded_to(pose_bucket(file.data.n_poses))
    problem = jaxcal.CalibrationProblem(  # identified named: the stages are resolved
        manipulator, measurement, data, args.base, reference=setup.reference, robust=robust, prior=prior,
        second_stage=second,
    )
    result = jaxcal.calibrate(problem, args.method, parameter, rule, **options)
    uncertainty = jaxcal.parameter_uncertainty(result.problem, result.identification, result.pilot)
    sources = {"measurements": args.measurements, "base": args.base}
    if file.instrument is not None:
        sources["measurement"] = file.metadata.get("measurement", text)
    if args.prior is not None:
        sources["prior_file"] = args.prior
    payload = result_payload(result.problem, result, uncertainty, file.lines, **sources)
    if getattr(manipulator, "instrument", False):
        payload["warnings"].append(_instrument_frame_warning(payload))
    if prior is not None and args.method != "ls":
        payload["warnings"].append(
            f"--prior with --method {args.method}: the prior already regularises (MAP); {args.method} adds its "
            "own regularisation on top (--method ls gives the MAP estimate)"
        )
    write_json(args.out, payload, args.force)
    diagnostics = payload["diagnostics"]
    stages = ""
    if result.first_stage is not None:
        held = held_names(result.problem)
        kept = result.problem.n_identified - len(held)
        stages = (f"; {len(problem.identified)} then {kept} of {result.problem.n_identified} parameters (two stages: "
                  f"the first from {float(result.first_stage.initial_residual_norm):.4g} to "
                  f"{float(result.first_stage.final_residual_norm):.4g}"
                  + (f"; {len(held)} the data resolves to no better than 0.1 mm / 1 mrad held at the first stage's "
                     "values" if held else "") + ")")
    summary = (
        f"{args.method} on {file.data.n_poses} poses ({describe(measurement)}): {diagnostics['status']} after "
        f"{diagnostics['iterations']} iterations; weighted residual {diagnostics['residual_norm_before']:.4g} -> "
        f"{diagnostics['residual_norm_after']:.4g}"
        + (f"; {jaxcal.METHODS[args.method].parameter} = {result.parameter} ({result.rule or 'given'})"
           if args.method != "ls" else "")
        + stages
        + (f"; {' and '.join(w for w, on in (('instrument frame', getattr(manipulator, 'instrument', False)), ('target point', getattr(manipulator, 'target', None) is not None)) if on)} "
           f"identified ({problem.datum_rows.shape[0]} datum constraints)" if problem.datum_rows is not None else "")
        + (f"; {len(payload['outliers'])} outlier(s) down-weighted, lines "
           + ", ".join(str(o["line"]) for o in payload["outliers"]) if payload.get("outliers") else "")
        + f"; wrote {args.out}"
    )
    for warning in payload["warnings"]:
        print(f"warning: {warning}", file=sys.stderr)
    emit(args, payload, summary)
    if not diagnostics["converged"]:
        raise ComputationFailed(
            f"identification {diagnostics['status']} (condition number at the start "
            f"{diagnostics['condition_number_at_start']:.3g}); "
            f"{args.out} holds the diagnostics and no identified parameters"
        )


def _instrument_frame_warning(payload) -> str:
    """What instrument-frame data leave open: the base frame, to within the instrument
    transform's standard errors (and, for TSVD and RE, its bias)."""
    errors = payload["uncertainty"]["standard_errors"]
    position = max(errors[f"instrument_position.{a}"] for a in "xyz")
    angle = max(errors[f"instrument_angles.{a}"] for a in ("alpha", "beta", "gamma"))
    return (
        f"measured in the instrument's frame: the datum fixes the base frame only as well as the data fix the "
        f"geometry's weakest combinations (instrument transform standard errors up to {position * 1e6:.3g} um and "
        f"{angle * 1e6:.3g} urad, beside the bias); compensate and export work in the frame the datum defines, and "
        "jaxcal evaluate --align shows the errors once a set-up fixes the frame"
    )


def _evaluate_held_out(args, manipulator, identified) -> None:
    """``evaluate --measurements``: the residuals of held-out measurements against the nominal
    and the calibrated model (a pose file in the base frame at a declared point)."""
    import numpy as np

    import jaxcal
    from ..io.measurement_files import read_measurements

    file = read_measurements(args.measurements, manipulator)
    frame, point, point_std = file.frames(manipulator)
    if file.instrument is not None or frame != "base" or point is None or point_std is not None:
        raise JaxcalInputError(f"{args.measurements}: evaluate --measurements takes pose measurements in the base "
                               "frame at a declared point (no '# measurement:' instrument, '# frame: instrument' or "
                               "unknown point)")
    measurement = file.measurement(manipulator)
    actuators, measured = np.asarray(file.data.actuators), np.asarray(file.data.measured)
    units = ["um" if u == "m" else "urad" for u in measurement.component_units]  # both 1e6 of SI
    stds = np.asarray(measurement.standard_deviations)
    rows, payload = [], {"model": manipulator.name, "measurements": args.measurements, "poses": int(len(actuators)),
                         "components": list(measurement.component_names)}
    for label, params in (("before", nominal_parameters_of(manipulator)), ("after", identified)):
        predicted, ok = (np.asarray(a) for a in jaxcal.predict_measurements(manipulator, params, actuators, measurement))
        if not np.all(ok):
            raise ComputationFailed(f"the {label} model's forward kinematics does not reach row "
                                    f"{int(np.flatnonzero(~ok)[0]) + 1} of {args.measurements}")
        residual = measured - predicted
        rms, largest = np.sqrt(np.mean(residual**2, axis=0)), np.max(np.abs(residual), axis=0)
        in_std = float(np.sqrt(np.mean((residual / stds) ** 2)))
        payload[label] = {"rms": rms.tolist(), "max_abs": largest.tolist(), "rms_in_noise_std": in_std}
        cells = ", ".join(f"{n} {r * 1e6:.3f} / {m * 1e6:.3f} {u}" for n, r, m, u
                          in zip(measurement.component_names, rms, largest, units))
        rows.append(f"  {label:<6} {cells}; RMS {in_std:.3g} noise std")
    emit(args, payload, "\n".join(
        [f"residuals of the {len(actuators)} held-out measurements of {args.measurements} against {manipulator.name}'s "
         f"predictions (RMS / max |r|; the noise alone gives an RMS of 1 noise std):", *rows]))


def evaluate(args) -> None:
    import jaxcal

    manipulator = model(args)
    if (args.truth is None) == (args.measurements is None):
        raise JaxcalInputError("evaluate takes --truth truth.json (a simulation) or --measurements HELD.csv "
                               "(held-out measurements), one of the two")
    if args.points_per_axis < 2:
        raise JaxcalInputError("--points-per-axis must be at least 2")
    identified = jaxcal.io.read_parameters(args.params, manipulator)
    if args.measurements is not None:
        return _evaluate_held_out(args, manipulator, identified)
    true = jaxcal.io.read_parameters(args.truth, manipulator)
    count = args.points_per_axis ** len(manipulator.output_range)
    if count > MAX_EVALUATION_TARGETS:  # computed in chunks, but for hours on end
        raise JaxcalInputError(
            f"--points-per-axis {args.points_per_axis} gives {count:.3g} targets, more than the "
            f"{MAX_EVALUATION_TARGETS:.0e} jaxcal evaluates ({SECONDS_PER_TARGET[0] * 1e6:.0f}-"
            f"{SECONDS_PER_TARGET[1] * 1e6:.0f} us a target on a 2-core machine: hours); "
            "lower --points-per-axis")
    chunk = min(GRID_CHUNK, count)
    check_memory(kinematics_bytes(manipulator, count if args.align else chunk),
                 f"evaluating {count} targets of {manipulator.name}" + (" with --align (all at once)" if args.align else ""),
                 "lower --points-per-axis")
    long = count > chunk  # long work says so
    if long:
        low, high = (2 * count * per_target for per_target in SECONDS_PER_TARGET)
        sys.stderr.write(f"jaxcal evaluate: {count} targets, before and after calibration, in chunks of {chunk}: "
                         f"about {low:.0f}-{high:.0f} s on a 2-core machine\n")
    before = grid_output_error_statistics(manipulator, nominal_parameters_of(manipulator), true, args.points_per_axis,
                                          chunk, Progress("evaluate", "targets before calibration") if long else None)
    after = grid_output_error_statistics(manipulator, identified, true, args.points_per_axis, chunk,
                                         Progress("evaluate", "targets after calibration") if long else None)
    payload = {
        "model": manipulator.name,
        "targets": count,
        "measurement_point_m": list(manipulator.measurement_point),
        "tool_point_m": list(tool_point_of(manipulator)),
        "before": before.as_dict(manipulator),
        "after": after.as_dict(manipulator),
    }
    rows = [("before", before), ("after", after)]
    if args.align:
        targets = jaxcal.task_grid(manipulator, args.points_per_axis)
        aligned = jaxcal.output_errors(manipulator, identified, true, targets, align=True).statistics()
        payload["after_aligned"] = aligned.as_dict(manipulator)
        rows.append(("aligned", aligned))
    tool = ", ".join(f"{v:g}" for v in tool_point_of(manipulator))
    lines = [f"output errors of {manipulator.name} over {count} targets of the output range, at the tool "
             f"point ({tool}) m of the platform frame (against the pose the model predicts; tilt: of the tool axis, "
             "spin: about it" + ("; aligned: after calibration, less the best rigid motion" if args.align else "") + "):"]
    if _instrument_frame(args.params) and not args.align:
        lines.append("  (the result is from instrument-frame data, whose base frame the datum fixes only to within the "
                     "weakest geometric combinations: --align shows the errors that remain once a set-up fixes the frame)")
    for label, errors in rows:
        if int(errors.n_failed):  # statistics over the rest would read as if they covered all
            lines.append(f"  {label:<6} {int(errors.n_failed)} of {count} targets not reached: no statistics")
        else:
            lines.append(f"  {label:<6} {error_line(errors)}")
            lines.append(f"  {'':<6} {task_error_line(errors, manipulator)}")
    emit(args, payload, "\n".join(lines))
    failed = [f"{int(e.n_failed)} of {count} targets not reached {label} calibration"
              for label, e in (("before", before), ("after", after)) if int(e.n_failed)]
    if failed:
        raise ComputationFailed("; ".join(failed) + " (inverse kinematics of the model or forward "
                                "kinematics of the truth failed: check both parameter files)")


def _instrument_frame(path) -> bool:
    """Whether a result.json was identified from instrument-frame measurements."""
    import json

    try:
        with open(path, encoding="utf-8") as file:
            frames = json.load(file).get("measurement_frames")
    except (OSError, ValueError, AttributeError):
        return False
    return isinstance(frames, dict) and frames.get("frame") == "instrument"


def compensate(args) -> None:
    import jax
    import numpy as np

    import jaxcal
    from .._core.arrays import device_array
    from .._measurement.data import pose_bucket
    from ..io.files import check_output_path, write_atomic
    from ..io.results import commands_csv

    manipulator = model(args)
    check_output_path(args.out, args.force)
    params = jaxcal.io.read_parameters(args.params, manipulator)
    targets = jaxcal.io.read_targets(args.targets, manipulator)
    # Computed for the targets padded to their bucket (copies of the first, dropped after):
    # a file of another length in the same bucket reuses the programs.
    count = targets.shape[0]
    padded = device_array(np.concatenate([targets, np.repeat(targets[:1], pose_bucket(count) - count, axis=0)]))

    def first(tree):
        return jax.tree_util.tree_map(lambda a: np.asarray(a)[:count], tree)

    padded_ik = jaxcal.inverse_kinematics(manipulator, params, padded)
    ik = first(padded_ik)
    reachable = ik.converged & ik.within_stroke
    in_range = first(jaxcal.internal.within_output_range(manipulator, padded))
    if not reachable.any():
        raise ComputationFailed(
            f"none of the {targets.shape[0]} targets of {args.targets} is in the workspace of the calibrated "
            f"model (inverse kinematics failed or left the stroke); {args.out} was not written"
        )
    tool = first(jaxcal.internal.tool_poses(manipulator, padded_ik.pose))
    text = commands_csv(manipulator, targets, ik, in_range, {"parameters": args.params, "targets": args.targets}, tool)
    # What the compensation corrects: the errors the nominal commands would leave on the
    # machine the identified parameters describe.
    correction = first(jaxcal.output_errors(manipulator, nominal_parameters_of(manipulator), params, padded))
    write_atomic(args.out, text, args.force)
    payload = {
        "model": manipulator.name,
        "targets": int(targets.shape[0]),
        "in_workspace": int(reachable.sum()),
        "outside_workspace_rows": [int(i) + 1 for i in np.flatnonzero(~reachable)],
        "corrected_errors": correction.statistics().as_dict(),
        "out": args.out,
    }
    emit(args, payload, f"{int(reachable.sum())} of {targets.shape[0]} targets in the workspace; wrote {args.out}\n"
         f"the nominal commands' errors on the calibrated model, which the commands correct:\n"
         f"  {error_line(correction.statistics())}")


def _check_table_file_fits(path, manipulator, points_per_axis) -> None:
    """Refuse a table whose file would not fit on its disk (about 24 bytes a value: the task
    coordinates, the commands and their corrections of every node)."""
    import shutil

    import numpy as np

    from .._core.sizes import format_bytes
    from .._evaluation.compensation_table import grid_sizes

    nodes = int(np.prod(grid_sizes(manipulator, points_per_axis), dtype=object))
    estimate = nodes * (len(manipulator.task_components) + 2 * manipulator.n_actuators) * 24
    free = shutil.disk_usage(os.path.dirname(os.path.abspath(path))).free
    if estimate > free:
        raise JaxcalInputError(f"a table of {nodes} nodes would be a file of about {format_bytes(estimate)}, more than "
                               f"the {format_bytes(free)} free where {path} goes: fewer points per axis (--grid)")


def export(args) -> None:
    import numpy as np

    import jaxcal
    from ..io.files import check_output_path, write_atomic
    from ..io.results import table_csv_pieces
    from ..io.tables import parse_floats

    manipulator = model(args)
    check_output_path(args.out, args.force)
    params = jaxcal.io.read_parameters(args.params, manipulator)
    sizes = parse_floats(args.grid, "--grid")
    if len(sizes) == 1:
        sizes = sizes[0]
    _check_table_file_fits(args.out, manipulator, sizes)
    table = jaxcal.compensation_table(manipulator, params, sizes)
    reachable = int(np.asarray(table.reachable).sum())
    if not reachable:
        raise ComputationFailed(f"no node of the grid is in the workspace of the calibrated model; {args.out} was not written")
    errors = {values: jaxcal.internal.interpolation_error(manipulator, params, table, values)
              for values in ("actuators", "corrections")}
    write_atomic(args.out, table_csv_pieces(manipulator, table, errors, {"parameters": args.params}), args.force)
    nodes = int(table.tasks.shape[0])
    payload = {
        "model": manipulator.name,
        "grid": list(table.shape),
        "nodes": nodes,
        "in_workspace": reachable,
        "interpolation_error": {values: error.as_dict() for values, error in errors.items()},
        "out": args.out,
    }
    shape = " x ".join(map(str, table.shape))
    lines = [f"{shape} grid: {reachable} of {nodes} nodes in the workspace; wrote {args.out}",
             "interpolation error (multilinear vs exact compensation, at the cell midpoints; about 4 times less "
             "per doubling of the grid):"]
    for values, label in (("actuators", "commands   "), ("corrections", "corrections")):
        e = errors[values]
        lines.append(
            f"  interpolating the {label}: commands max {e.max_command_error * 1e6:9.3f} um; position max "
            f"{e.max_position_error * 1e6:9.3f} um, mean {e.mean_position_error * 1e6:9.3f} um; tilt max "
            f"{e.max_tilt_error * 1e6:9.3f} urad ({e.evaluated} of {e.midpoints} midpoints)"
        )
    emit(args, payload, "\n".join(lines))
