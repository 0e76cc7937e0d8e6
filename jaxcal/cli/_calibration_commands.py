"""``jaxcal simulate``, ``calibrate``, ``evaluate`` and ``compensate``: the calibration workflow."""

import os
import sys

from .._errors import JaxcalInputError
from ._common import ComputationFailed, emit, error_line, model


def check_simulation_options(args) -> None:
    """The checks every ``jaxcal simulate`` makes before computing: error and noise sizes
    ``>= 0``, two distinct output files, both writable."""
    from .._io import check_output_path

    for option in ("length_error", "angle_error", "position_std", "orientation_std"):
        value = getattr(args, option)
        if value is not None and not value >= 0:
            raise JaxcalInputError(f"--{option.replace('_', '-')} must be >= 0")
    if os.path.abspath(args.out) == os.path.abspath(args.truth):
        raise JaxcalInputError("--out and --truth name the same file")
    for path in (args.out, args.truth):
        check_output_path(path, args.force)


def simulate(args) -> None:
    import jax

    import jaxcal

    manipulator = model(args)
    if args.poses < 1:
        raise JaxcalInputError(f"--poses must be a positive integer, got {args.poses}")
    check_simulation_options(args)
    measurement = jaxcal.Measurement(
        dof=args.dof,
        position_std=5e-6 if args.position_std is None else args.position_std,
        orientation_std=2e-5 if args.orientation_std is None else args.orientation_std,
        tool_point=manipulator.measurement_point,
    )
    error_key, data_key = jax.random.split(jax.random.PRNGKey(args.seed))
    true = jaxcal.perturb_parameters(manipulator.nominal_parameters(), error_key, args.length_error, args.angle_error)
    data, ok = jaxcal.simulate_measurements(manipulator, true, measurement, data_key, args.poses)
    if not bool(ok):
        raise ComputationFailed("the simulated machine failed to reach some sampled pose")
    write_simulation(args, manipulator, measurement, true, data, {"poses": args.poses, "dof": args.dof})


def write_simulation(args, manipulator, measurement, true, data, settings: dict, where: str = "") -> None:
    """Write a simulation's measurements (``--out``) and true parameters (``--truth``), the
    settings recorded in both, and report it; ``where`` says at which poses (text only)."""
    import jaxcal

    settings = {"seed": args.seed, **settings, "length_error_m": args.length_error, "angle_error_rad": args.angle_error}
    jaxcal.write_measurements(args.out, manipulator, measurement, data, settings, args.force)
    jaxcal.write_parameters(args.truth, manipulator, true, args.force, simulation=settings)
    emit(
        args,
        {"measurements": args.out, "truth": args.truth, **settings, "model": manipulator.name},
        f"wrote {settings['poses']} simulated {settings['dof']}-DOF measurements of {manipulator.name}{where} to "
        f"{args.out} and the true parameters to {args.truth}",
    )


def calibrate(args) -> None:
    import jaxcal
    from .._io import check_output_path, parse_floats, result_payload, write_json

    manipulator = model(args)
    check_output_path(args.out, args.force)
    file = jaxcal.read_measurements(args.measurements, manipulator)
    measurement = file.measurement(manipulator, args.position_std, args.orientation_std)
    identified = jaxcal.resolve_second_stage(manipulator, measurement, args.base) or jaxcal.resolve_identified(
        manipulator, measurement, args.base
    )
    if file.data.measured.size < len(identified):
        raise JaxcalInputError(
            f"{args.measurements}: {file.data.n_poses} poses x {file.dof} components = "
            f"{file.data.measured.size} measurements, fewer than the {len(identified)} parameters to identify"
        )
    if args.method == "ls" and args.param != "auto":
        raise JaxcalInputError("--param does not apply to --method ls")
    parameter = args.param
    if parameter != "auto":
        values = parse_floats(args.param, "--param")
        if len(values) != 1:
            raise JaxcalInputError(f"--param takes 'auto' or one number, got {args.param!r}")
        parameter = values[0]
    prior = None if args.prior is None else jaxcal.read_prior(args.prior, manipulator)
    robust = None if args.robust is None else jaxcal.RobustLoss(args.robust, scale=args.robust_scale)
    if args.max_iterations is not None and args.max_iterations < 1:
        raise JaxcalInputError(f"--max-iterations must be a positive integer, got {args.max_iterations}")
    options = {} if args.max_iterations is None else {"max_iterations": args.max_iterations}
    problem = jaxcal.CalibrationProblem(  # identified named: the stages are resolved
        manipulator, measurement, file.data, args.base, robust=robust, prior=prior
    )
    result = jaxcal.calibrate(problem, args.method, parameter, args.rule, **options)
    uncertainty = jaxcal.parameter_uncertainty(result.problem, result.identification, result.pilot)
    sources = {"measurements": args.measurements, "base": args.base}
    if args.prior is not None:
        sources["prior_file"] = args.prior
    payload = result_payload(result.problem, result, uncertainty, file.lines, **sources)
    if prior is not None and args.method != "ls":
        payload["warnings"].append(
            f"--prior with --method {args.method}: the prior already regularises (MAP); {args.method} adds its "
            "own regularisation on top (--method ls gives the MAP estimate)"
        )
    write_json(args.out, payload, args.force)
    diagnostics = payload["diagnostics"]
    stages = ""
    if result.first_stage is not None:
        stages = f"; {len(problem.identified)} then {result.problem.n_identified} parameters (two stages)"
    summary = (
        f"{args.method} on {file.data.n_poses} poses ({file.dof}-DOF): {diagnostics['status']} after "
        f"{diagnostics['iterations']} iterations; weighted residual {diagnostics['residual_norm_before']:.4g} -> "
        f"{diagnostics['residual_norm_after']:.4g}"
        + (f"; {jaxcal.METHODS[args.method].parameter} = {result.parameter} ({result.rule or 'given'})"
           if args.method != "ls" else "")
        + stages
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


def evaluate(args) -> None:
    import jaxcal

    manipulator = model(args)
    if args.points_per_axis < 2:
        raise JaxcalInputError("--points-per-axis must be at least 2")
    identified = jaxcal.read_parameters(args.params, manipulator)
    true = jaxcal.read_parameters(args.truth, manipulator)
    targets = jaxcal.task_grid(manipulator, args.points_per_axis)
    before = jaxcal.output_errors(manipulator, manipulator.nominal_parameters(), true, targets).statistics()
    after = jaxcal.output_errors(manipulator, identified, true, targets).statistics()
    payload = {
        "model": manipulator.name,
        "targets": int(targets.shape[0]),
        "measurement_point_m": list(manipulator.measurement_point),
        "before": before.as_dict(),
        "after": after.as_dict(),
    }
    lines = [f"output errors of {manipulator.name} over {targets.shape[0]} targets of the output range "
             "(tilt: of the tool axis, spin: about it):"]
    for label, errors in (("before", before), ("after", after)):
        if int(errors.n_failed):  # statistics over the rest would read as if they covered all
            lines.append(f"  {label:<6} {int(errors.n_failed)} of {targets.shape[0]} targets not reached: no statistics")
        else:
            lines.append(f"  {label:<6} {error_line(errors)}")
    emit(args, payload, "\n".join(lines))
    failed = [f"{int(e.n_failed)} of {targets.shape[0]} targets not reached {label} calibration"
              for label, e in (("before", before), ("after", after)) if int(e.n_failed)]
    if failed:
        raise ComputationFailed("; ".join(failed) + " (inverse kinematics of the model or forward "
                                "kinematics of the truth failed: check both parameter files)")


def compensate(args) -> None:
    import jax.numpy as jnp
    import numpy as np

    import jaxcal
    from .._io import check_output_path, commands_csv, write_atomic

    manipulator = model(args)
    check_output_path(args.out, args.force)
    params = jaxcal.read_parameters(args.params, manipulator)
    targets = jaxcal.read_targets(args.targets, manipulator)
    ik = jaxcal.inverse_kinematics(manipulator, params, jnp.asarray(targets))
    reachable = np.asarray(ik.converged & ik.within_stroke)
    in_range = np.asarray(jaxcal.within_output_range(manipulator, jnp.asarray(targets)))
    if not reachable.any():
        raise ComputationFailed(
            f"none of the {targets.shape[0]} targets of {args.targets} is in the workspace of the calibrated "
            f"model (inverse kinematics failed or left the stroke); {args.out} was not written"
        )
    text = commands_csv(manipulator, targets, ik, in_range, {"parameters": args.params, "targets": args.targets})
    # What the compensation corrects: the errors the nominal commands would leave on the
    # machine the identified parameters describe.
    correction = jaxcal.output_errors(manipulator, manipulator.nominal_parameters(), params, jnp.asarray(targets))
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


def export(args) -> None:
    import jaxcal
    from .._io import check_output_path, parse_floats, table_csv, write_atomic

    manipulator = model(args)
    check_output_path(args.out, args.force)
    params = jaxcal.read_parameters(args.params, manipulator)
    sizes = parse_floats(args.grid, "--grid")
    if len(sizes) == 1:
        sizes = sizes[0]
    table = jaxcal.compensation_table(manipulator, params, sizes)
    reachable = int(table.reachable.sum())
    if not reachable:
        raise ComputationFailed(f"no node of the grid is in the workspace of the calibrated model; {args.out} was not written")
    errors = {values: jaxcal.interpolation_error(manipulator, params, table, values)
              for values in ("actuators", "corrections")}
    text = table_csv(manipulator, table, errors, {"parameters": args.params})
    write_atomic(args.out, text, args.force)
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
