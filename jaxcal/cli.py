"""The ``jaxcal`` command line. All quantities in SI units (m, rad); ``--json`` prints JSON.

Exit status: 0 on success, 1 when a computation fails (for example forward kinematics does not
converge), 2 for bad input (unknown model, malformed or out-of-range values).
"""

import argparse
import json
import math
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
    return parser


_COMMANDS = {
    "models": _cmd_models,
    "params": _cmd_params,
    "fk": _cmd_fk,
    "identifiability": _cmd_identifiability,
}


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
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
