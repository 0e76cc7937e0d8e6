"""The ``jaxcal`` command line. All quantities in SI units (m, rad); ``--json`` prints JSON.

Exit status: 0 on success, 1 when a computation fails (for example forward kinematics does not
converge), 2 for bad input (unknown model, malformed or out-of-range values).
"""

import argparse
import json
import math
import os
import sys

from ._errors import JaxcalInputError

_EPILOG = "Units: lengths in m, angles in rad; orientation angles (alpha, beta, gamma) are the " \
    "intrinsic x-y'-z'' sequence, R = Rx(alpha) Ry(beta) Rz(gamma)."


class _ComputationFailed(RuntimeError):
    """A computation on valid input did not succeed (reported with exit status 1)."""


def _parse_floats(text: str, what: str) -> list:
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


def _emit(args, payload: dict, text: str) -> None:
    if args.json:
        json.dump(payload, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(text)


def _cmd_models(args) -> None:
    from .models import MODELS

    payload = {
        "models": [
            {
                "name": name,
                "description": cls.description,
                "actuators": list(cls.actuator_names),
                "task_coordinates": [("x", "y", "z", "alpha", "beta", "gamma")[i] for i in cls.task_components],
            }
            for name, cls in sorted(MODELS.items())
        ]
    }
    text = "\n".join(f"{m['name']:<12} {m['description']}" for m in payload["models"])
    _emit(args, payload, text)


def _cmd_params(args) -> None:
    import jaxcal

    manipulator = jaxcal.get_model(args.model)
    params = manipulator.nominal_parameters()
    names = jaxcal.parameter_names(params)
    units = jaxcal.parameter_units(params)
    values = jaxcal.parameters_as_dict(params)
    payload = {
        "model": manipulator.name,
        "n_params": len(names),
        "parameters": [{"name": n, "value": values[n], "unit": u} for n, u in zip(names, units)],
        "stroke_m": [list(s) for s in manipulator.stroke],
        "output_range": {
            name: {"lower": lo, "upper": hi, "unit": unit}
            for name, unit, (lo, hi) in zip(
                manipulator.task_names, manipulator.task_units, manipulator.output_range
            )
        },
    }
    lines = [f"nominal parameters of {manipulator.name} ({len(names)}):"]
    lines += [f"  {n:<36} {values[n]: .9f} {u}" for n, u in zip(names, units)]
    _emit(args, payload, "\n".join(lines))


def _cmd_fk(args) -> None:
    import jax.numpy as jnp

    import jaxcal

    manipulator = jaxcal.get_model(args.model)
    q = _parse_floats(args.q, "--q")
    if len(q) != manipulator.n_actuators:
        raise JaxcalInputError(
            f"--q: model {manipulator.name!r} has {manipulator.n_actuators} actuators "
            f"{manipulator.actuator_names}, got {len(q)} values"
        )
    for name, value, (lower, upper) in zip(manipulator.actuator_names, q, manipulator.stroke):
        if not lower <= value <= upper:
            raise JaxcalInputError(
                f"--q: actuator {name} = {value} m is outside its stroke [{lower}, {upper}] m"
            )
    fk = jaxcal.forward_kinematics(manipulator, manipulator.nominal_parameters(), jnp.asarray(q))
    if not bool(fk.converged):
        raise _ComputationFailed(
            f"forward kinematics did not converge for --q {args.q} (model {manipulator.name}; "
            f"loop-closure residual {float(fk.residual_norm):.3e} m)"
        )
    pose = [float(v) for v in fk.pose]
    payload = {
        "model": manipulator.name,
        "actuators_m": q,
        "pose": dict(zip(jaxcal.POSE_COMPONENT_NAMES, pose)),
        "units": dict(zip(jaxcal.POSE_COMPONENT_NAMES, jaxcal.POSE_COMPONENT_UNITS)),
        "orientation_convention": "R = Rx(alpha) Ry(beta) Rz(gamma)",
        "converged": True,
        "residual_norm_m": float(fk.residual_norm),
    }
    lines = [f"pose of {manipulator.name} at q = {q} m (converged):"]
    lines += [
        f"  {n:<6} {v: .12f} {u}"
        for n, v, u in zip(jaxcal.POSE_COMPONENT_NAMES, pose, jaxcal.POSE_COMPONENT_UNITS)
    ]
    _emit(args, payload, "\n".join(lines))


def _cmd_identifiability(args) -> None:
    import jax

    import jaxcal

    manipulator = jaxcal.get_model(args.model)
    if args.poses < 1:
        raise JaxcalInputError(f"--poses must be a positive integer, got {args.poses}")
    params = manipulator.nominal_parameters()
    measurement = jaxcal.Measurement(dof=args.dof, tool_point=manipulator.measurement_point)
    tasks = jaxcal.sample_tasks(manipulator, jax.random.PRNGKey(args.seed), args.poses)
    ik = jaxcal.inverse_kinematics(manipulator, params, tasks)
    if not bool((ik.converged & ik.within_stroke).all()):
        raise _ComputationFailed("inverse kinematics failed at some sampled pose")
    jac = jaxcal.identification_jacobian(manipulator, params, ik.actuators, measurement)
    if not bool(jac.converged.all()):
        raise _ComputationFailed("forward kinematics failed at some sampled pose")
    report = jaxcal.identifiability(
        jac.weighted(measurement), jaxcal.parameter_names(params), rtol=args.rtol
    )
    payload = {
        "model": manipulator.name,
        "dof": args.dof,
        "measured_components": list(measurement.component_names),
        "measurement_point_m": list(measurement.tool_point),
        "poses": args.poses,
        "seed": args.seed,
        **report.as_dict(),
    }
    lines = [
        f"{manipulator.name}, {args.dof}-DOF measurement ({', '.join(measurement.component_names)}),"
        f" {args.poses} poses, seed {args.seed}:",
        f"  rank {report.rank} of {report.n_params} parameters"
        f" (singular values below {args.rtol:g} x the largest count as zero)",
        f"  condition number of the identifiable set: {report.condition_number:.4g}",
        "  unidentifiable:",
    ]
    for item in report.unidentifiable:
        if item["absorbed_by"]:
            terms = " ".join(f"{c:+.6g} {n}" for n, c in item["absorbed_by"].items())
            lines.append(f"    {item['name']:<34} absorbed by {terms}")
        else:
            lines.append(f"    {item['name']:<34} no effect on the measurements")
    _emit(args, payload, "\n".join(lines))


def _measurement_from_options(args, manipulator, dof, metadata=None):
    import jaxcal

    metadata = metadata or {}

    def number(option, key, default):
        value = getattr(args, option, None)
        if value is None and key in metadata:
            try:
                value = float(metadata[key])
            except ValueError:
                raise JaxcalInputError(f"'# {key}:' is {metadata[key]!r}, not a number") from None
        return default if value is None else value

    point = manipulator.measurement_point
    if "measurement_point_m" in metadata:
        point = tuple(_parse_floats(metadata["measurement_point_m"], "'# measurement_point_m:'"))
    return jaxcal.Measurement(
        dof=dof,
        position_std=number("position_std", "position_std_m", 5e-6),
        orientation_std=number("orientation_std", "orientation_std_rad", 2e-5),
        tool_point=point,
    )


def _cmd_simulate(args) -> None:
    import jax

    import jaxcal
    from ._io import measurement_csv, write_atomic, write_json

    manipulator = jaxcal.get_model(args.model)
    if args.poses < 1:
        raise JaxcalInputError(f"--poses must be a positive integer, got {args.poses}")
    for option in ("length_error", "angle_error"):
        if not getattr(args, option) >= 0:
            raise JaxcalInputError(f"--{option.replace('_', '-')} must be >= 0")
    for path in (args.out, args.truth):
        if not args.force and os.path.exists(path):
            raise JaxcalInputError(f"{path} exists; pass --force to overwrite it")
    measurement = _measurement_from_options(args, manipulator, args.dof)
    error_key, data_key = jax.random.split(jax.random.PRNGKey(args.seed))
    nominal = manipulator.nominal_parameters()
    true = jaxcal.perturb_parameters(nominal, error_key, args.length_error, args.angle_error)
    data, ok = jaxcal.simulate_measurements(manipulator, true, measurement, data_key, args.poses)
    if not bool(ok):
        raise _ComputationFailed("the simulated machine failed to reach some sampled pose")
    settings = {
        "seed": args.seed,
        "poses": args.poses,
        "dof": args.dof,
        "length_error_m": args.length_error,
        "angle_error_rad": args.angle_error,
    }
    write_atomic(
        args.out,
        measurement_csv(manipulator, measurement, data.actuators, data.measured, settings),
        args.force,
    )
    truth = {
        "model": manipulator.name,
        "parameters": jaxcal.parameters_as_dict(true),
        "units": dict(zip(jaxcal.parameter_names(true), jaxcal.parameter_units(true))),
        "simulation": settings,
    }
    write_json(args.truth, truth, args.force)
    _emit(
        args,
        {"measurements": args.out, "truth": args.truth, **settings, "model": manipulator.name},
        f"wrote {args.poses} simulated {args.dof}-DOF measurements of {manipulator.name} to "
        f"{args.out} and the true parameters to {args.truth}",
    )


def _cmd_calibrate(args) -> None:
    import numpy as np

    import jaxcal
    from ._io import read_measurements, write_json

    manipulator = jaxcal.get_model(args.model)
    if not args.force and os.path.exists(args.out):
        raise JaxcalInputError(f"{args.out} exists; pass --force to overwrite it")
    file = read_measurements(args.measurements, manipulator)
    measurement = _measurement_from_options(args, manipulator, file.dof, file.metadata)
    base = jaxcal.resolve_base(manipulator, measurement, args.base)
    if file.measured.size < len(base):
        raise JaxcalInputError(
            f"{args.measurements}: {file.measured.shape[0]} poses x {file.dof} components = "
            f"{file.measured.size} measurements, fewer than the {len(base)} parameters to identify"
        )
    if args.method == "ls" and args.param != "auto":
        raise JaxcalInputError("--param does not apply to --method ls")
    parameter = args.param
    if parameter != "auto":
        parameter = _parse_floats(parameter, "--param")[0]
    data = jaxcal.CalibrationData(file.actuators, file.measured, file.weights)
    result = jaxcal.calibrate(
        manipulator, measurement, data, args.method, parameter, args.rule, base,
        max_iterations=args.max_iterations,
    )
    identification = result.identification
    s = np.asarray(identification.singular_values)
    status = jaxcal.STATUS_NAMES[int(identification.status)]
    params = jaxcal.parameters_as_dict(identification.params)
    names = jaxcal.parameter_names(identification.params)
    iterations = int(identification.iterations)
    diagnostics = {
        "status": status,
        "converged": bool(identification.converged),
        "diverged": bool(identification.diverged),
        "iterations": iterations,
        "rank": int(np.sum(s > jaxcal.RANK_RTOL * s[0])),
        "condition_number": float(identification.condition_number),
        "condition_number_at_start": float(identification.initial_condition_number),
        "effective_rank": float(identification.effective_rank),
        "singular_values": s.tolist(),
        "filter_factors": np.asarray(identification.filter_factors).tolist(),
        "residual_norm_before": float(identification.initial_residual_norm),
        "residual_norm_after": float(identification.final_residual_norm),
        "residual_history": np.asarray(identification.residual_history)[: iterations + 1].tolist(),
        "step_history": np.asarray(identification.step_history)[:iterations].tolist(),
    }
    from ._uncertainty import parameter_uncertainty

    uncertainty = parameter_uncertainty(manipulator, measurement, data, identification, result.base_indices)
    payload = {
        "model": manipulator.name,
        "measurements": args.measurements,
        "dof": file.dof,
        "poses": int(file.measured.shape[0]),
        "method": args.method,
        "parameter": result.parameter,
        "rule": result.rule,
        "base": args.base,
        "identified": [names[i] for i in result.base_indices],
        "diagnostics": diagnostics,
        "uncertainty": uncertainty,
        "units": dict(zip(names, jaxcal.parameter_units(identification.params))),
    }
    # Only a converged identification hands out parameters to use; otherwise the last
    # iterate is kept for inspection under a name no command reads.
    key = "identified_parameters" if diagnostics["converged"] else "last_iterate_parameters"
    payload[key] = params
    write_json(args.out, payload, args.force)
    summary = (
        f"{args.method} on {file.measured.shape[0]} poses ({file.dof}-DOF): {status} after "
        f"{iterations} iterations; weighted residual {diagnostics['residual_norm_before']:.4g} -> "
        f"{diagnostics['residual_norm_after']:.4g}"
        + (f"; {'mu' if args.method == 're' else 'k'} = {result.parameter} ({result.rule or 'given'})"
           if args.method != "ls" else "")
        + f"; wrote {args.out}"
    )
    _emit(args, payload, summary)
    if not diagnostics["converged"]:
        raise _ComputationFailed(
            f"identification {status} (condition number at the start "
            f"{diagnostics['condition_number_at_start']:.3g}); "
            f"{args.out} holds the diagnostics and no identified parameters"
        )


def _cmd_evaluate(args) -> None:
    import jaxcal
    from ._io import read_parameters_json

    manipulator = jaxcal.get_model(args.model)
    if args.points_per_axis < 2:
        raise JaxcalInputError("--points-per-axis must be at least 2")
    identified = read_parameters_json(args.params, manipulator)
    true = read_parameters_json(args.truth, manipulator)
    targets = jaxcal.task_grid(manipulator, args.points_per_axis)
    before = jaxcal.output_errors(manipulator, manipulator.nominal_parameters(), true, targets).summary()
    after = jaxcal.output_errors(manipulator, identified, true, targets).summary()
    payload = {
        "model": manipulator.name,
        "targets": int(targets.shape[0]),
        "measurement_point_m": list(manipulator.measurement_point),
        "before": before,
        "after": after,
    }
    lines = [f"output errors of {manipulator.name} over {targets.shape[0]} targets of the output range:"]
    for label, errors in (("before", before), ("after", after)):
        lines.append(
            f"  {label:<6} position max {errors['max_position_error_m'] * 1e6:9.3f} um, mean "
            f"{errors['mean_position_error_m'] * 1e6:9.3f} um; orientation max "
            f"{errors['max_orientation_error_rad'] * 1e6:9.3f} urad, mean "
            f"{errors['mean_orientation_error_rad'] * 1e6:9.3f} urad"
        )
    _emit(args, payload, "\n".join(lines))


def _cmd_reproduce(args) -> None:
    import time

    from .study import StudySettings, reproduce

    if args.trials < 0:
        raise JaxcalInputError(f"--trials must be >= 0, got {args.trials}")
    settings = StudySettings.quick(args.trials) if args.quick else StudySettings(trials=args.trials)
    start = time.perf_counter()

    def progress(message):
        print(f"[{time.perf_counter() - start:6.1f} s] {message}", file=sys.stderr, flush=True)

    summary = reproduce(args.out, settings, progress)
    lines = [f"reproduced the study in {summary['seconds']:.0f} s; wrote {args.out}/report.md", ""]
    for finding in summary["findings"]:
        lines.append(f"- {finding['claim']}: {finding['verdict']}")
    _emit(args, summary, "\n".join(lines))


def _cmd_compensate(args) -> None:
    import io

    import jax.numpy as jnp
    import numpy as np

    import jaxcal
    from ._io import read_parameters_json, read_targets, write_atomic

    manipulator = jaxcal.get_model(args.model)
    if not args.force and os.path.exists(args.out):
        raise JaxcalInputError(f"{args.out} exists; pass --force to overwrite it")
    params = read_parameters_json(args.params, manipulator)
    targets = read_targets(args.targets, manipulator)
    ik = jaxcal.inverse_kinematics(manipulator, params, jnp.asarray(targets))
    reachable = np.asarray(ik.converged & ik.within_stroke)
    lower, upper = (np.asarray(b) for b in manipulator.output_range_bounds)
    in_range = np.all((targets >= lower - 1e-12) & (targets <= upper + 1e-12), axis=1)
    out = io.StringIO()
    out.write("# jaxcal actuator commands (SI units: m, rad)\n")
    out.write(f"# model: {manipulator.name}\n# parameters: {args.params}\n# targets: {args.targets}\n")
    out.write("# in_workspace: 1 if the calibrated model reaches the target inside the stroke; "
              "commands are left empty where it does not\n")
    header = [f"{n}[{u}]" for n, u in zip(manipulator.task_names, manipulator.task_units)]
    header += [f"{n}[m]" for n in manipulator.actuator_names]
    header += ["in_workspace", "in_output_range"]
    header += [f"{n}[{u}]" for n, u in zip(jaxcal.POSE_COMPONENT_NAMES, jaxcal.POSE_COMPONENT_UNITS)]
    out.write(",".join(header) + "\n")
    for k in range(targets.shape[0]):
        cells = [repr(float(v)) for v in targets[k]]
        if reachable[k]:
            cells += [repr(float(v)) for v in np.asarray(ik.actuators[k])]
            tail = [repr(float(v)) for v in np.asarray(ik.pose[k])]
        else:
            cells += [""] * manipulator.n_actuators
            tail = [""] * 6
        cells += [str(int(reachable[k])), str(int(in_range[k]))] + tail
        out.write(",".join(cells) + "\n")
    write_atomic(args.out, out.getvalue(), args.force)
    payload = {
        "model": manipulator.name,
        "targets": int(targets.shape[0]),
        "in_workspace": int(reachable.sum()),
        "outside_workspace_rows": [int(i) + 1 for i in np.flatnonzero(~reachable)],
        "out": args.out,
    }
    _emit(args, payload, f"{int(reachable.sum())} of {targets.shape[0]} targets in the workspace; "
          f"wrote {args.out}")


def build_parser() -> argparse.ArgumentParser:
    from .models import MODELS

    parser = argparse.ArgumentParser(
        prog="jaxcal",
        description="Kinematic calibration of parallel manipulators (JAX).",
        epilog=_EPILOG,
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def command(name, help_text):
        p = sub.add_parser(name, help=help_text, description=help_text, epilog=_EPILOG)
        p.add_argument("--json", action="store_true", help="print JSON on stdout")
        return p

    def model_option(p):
        p.add_argument("--model", required=True, help=f"one of: {', '.join(sorted(MODELS))}")

    command("models", "list the available manipulator models")
    p = command("params", "print the nominal geometric parameters (m, rad)")
    model_option(p)
    p = command("fk", "forward kinematics: actuator inputs (m) to the full 6-DOF pose")
    model_option(p)
    p.add_argument("--q", required=True, help="actuator inputs in m, comma separated")
    p = command("identifiability", "numerical rank and base parameter set of the complete model")
    model_option(p)
    p.add_argument("--dof", type=int, choices=(6, 5, 3), default=6, help="measured DOF (6)")
    p.add_argument("--poses", type=int, default=50, help="number of random poses (50)")
    p.add_argument("--seed", type=int, default=0, help="PRNG seed for the poses (0)")
    p.add_argument(
        "--rtol", type=float, default=1e-8, help="relative singular-value tolerance (1e-8)"
    )
    p = command("simulate", "simulate measurements of a real machine (nominal + random errors)")
    model_option(p)
    p.add_argument("--dof", type=int, choices=(6, 5, 3), default=6, help="measured DOF (6)")
    p.add_argument("--poses", type=int, default=50, help="number of poses (50)")
    p.add_argument("--seed", type=int, default=0, help="PRNG seed (0)")
    p.add_argument("--out", required=True, help="measurement CSV to write")
    p.add_argument("--truth", required=True, help="JSON file for the true parameters")
    p.add_argument("--length-error", type=float, default=1e-4, help="std of length errors, m (1e-4)")
    p.add_argument("--angle-error", type=float, default=1e-3, help="std of angle errors, rad (1e-3)")
    p.add_argument("--position-std", type=float, help="measurement noise std, m (5e-6)")
    p.add_argument("--orientation-std", type=float, help="measurement noise std, rad (2e-5)")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")

    from ._io import __doc__ as file_format

    p = sub.add_parser(
        "calibrate",
        help="identify the geometric parameters from a measurement CSV",
        description="Identify the geometric parameters from a measurement CSV.\n\n" + file_format,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=_EPILOG,
    )
    p.add_argument("--json", action="store_true", help="print JSON on stdout")
    p.add_argument("measurements", help="measurement CSV")
    model_option(p)
    p.add_argument("--method", choices=("ls", "re", "tsvd"), default="tsvd", help="(tsvd)")
    p.add_argument("--param", default="auto", help="'auto' or the ridge mu / TSVD rank k (auto)")
    p.add_argument("--rule", choices=("gcv", "lcurve", "discrepancy", "holdout"), default="gcv",
                   help="how --param auto chooses (gcv)")
    p.add_argument("--base", choices=("complete", "measured"), default="complete",
                   help="identify the 6-DOF base set of the complete model, or the base set of "
                   "the measurement used (complete)")
    p.add_argument("--max-iterations", type=int, default=20, help="(20)")
    p.add_argument("--position-std", type=float, help="noise std for weighting, m (file or 5e-6)")
    p.add_argument("--orientation-std", type=float, help="noise std, rad (file or 2e-5)")
    p.add_argument("--out", required=True, help="result JSON to write")
    p.add_argument("--force", action="store_true", help="overwrite an existing output file")

    p = command("evaluate", "output errors before and after calibration over the output range")
    model_option(p)
    p.add_argument("--params", required=True, help="result.json of jaxcal calibrate")
    p.add_argument("--truth", required=True, help="truth.json of jaxcal simulate")
    p.add_argument("--points-per-axis", type=int, default=7, help="target grid size per axis (7)")
    p = command("compensate", "actuator commands that bring the calibrated machine to targets")
    model_option(p)
    p.add_argument("--params", required=True, help="result.json of jaxcal calibrate")
    p.add_argument("--targets", required=True,
                   help="CSV of target task coordinates, e.g. z[mm],alpha[deg],beta[deg]")
    p.add_argument("--out", required=True, help="commands CSV to write")
    p.add_argument("--force", action="store_true", help="overwrite an existing output file")

    p = command("reproduce", "reproduce the reference study: tables, figures and report.md")
    p.add_argument("--out", default="reproduction", help="output directory (reproduction)")
    p.add_argument("--quick", action="store_true", help="a small run (tests, a first look)")
    p.add_argument("--trials", type=int, default=0, help="Monte Carlo trials (0: none)")
    return parser


_COMMANDS = {
    "reproduce": _cmd_reproduce,
    "compensate": _cmd_compensate,
    "simulate": _cmd_simulate,
    "calibrate": _cmd_calibrate,
    "evaluate": _cmd_evaluate,
    "models": _cmd_models,
    "params": _cmd_params,
    "fk": _cmd_fk,
    "identifiability": _cmd_identifiability,
}


def _enable_compilation_cache() -> None:
    """Keep compiled XLA programs between runs in ``JAXCAL_CACHE_DIR``, if it is set.

    Off by default: with jax 0.10.2 on the CPU, writing some of jaxcal's executables to JAX's
    persistent cache crashed the process (a segmentation fault in the cache write).
    """
    import jax

    directory = os.environ.get("JAXCAL_CACHE_DIR", "")
    if directory:
        jax.config.update("jax_compilation_cache_dir", directory)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    _enable_compilation_cache()
    try:
        _COMMANDS[args.command](args)
    except JaxcalInputError as error:
        print(f"jaxcal {args.command}: error: {error}", file=sys.stderr)
        return 2
    except _ComputationFailed as error:
        print(f"jaxcal {args.command}: failed: {error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
