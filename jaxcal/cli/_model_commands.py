"""``jaxcal models``, ``params``, ``fk`` and ``identifiability``: what a model is."""

from .._core.errors import JaxcalError, JaxcalInputError
from .._kinematics.manipulator import nominal_parameters_of
from ._common import ComputationFailed, emit, instrument, instrumented, model, refuse_with_instrument


def models(args) -> None:
    from ..models import MODELS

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
    emit(args, payload, text)


def params(args) -> None:
    import jaxcal

    manipulator = model(args)
    params = nominal_parameters_of(manipulator)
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
            for name, unit, (lo, hi) in zip(manipulator.task_names, manipulator.task_units, manipulator.output_range)
        },
    }
    lines = [f"nominal parameters of {manipulator.name} ({len(names)}):"]
    lines += [f"  {n:<36} {values[n]: .9f} {u}" for n, u in zip(names, units)]
    lines.append("stroke (m):")
    lines += [f"  {n:<36} [{lo:g}, {hi:g}]" for n, (lo, hi) in zip(manipulator.actuator_names, manipulator.stroke)]
    lines.append("output range:")
    lines += [f"  {name:<36} [{lo:g}, {hi:g}] {unit}" for name, unit, (lo, hi)
              in zip(manipulator.task_names, manipulator.task_units, manipulator.output_range)]
    emit(args, payload, "\n".join(lines))


def fk(args) -> None:
    import jax.numpy as jnp

    import jaxcal
    from ..io.tables import parse_floats

    manipulator = model(args)
    q = parse_floats(args.q, "--q")
    if len(q) != manipulator.n_actuators:
        raise JaxcalInputError(
            f"--q: model {manipulator.name!r} has {manipulator.n_actuators} actuators "
            f"{manipulator.actuator_names}, got {len(q)} values"
        )
    for name, value, (lower, upper) in zip(manipulator.actuator_names, q, manipulator.stroke):
        if not lower <= value <= upper:
            raise JaxcalInputError(f"--q: actuator {name} = {value} m is outside its stroke [{lower}, {upper}] m")
    fk = jaxcal.forward_kinematics(manipulator, nominal_parameters_of(manipulator), jnp.asarray(q))
    if not bool(fk.converged):
        raise ComputationFailed(
            f"forward kinematics did not converge for --q {args.q} (model {manipulator.name}; "
            f"loop-closure residual {float(fk.residual_norm):.3e} m)"
        )
    pose = [float(v) for v in fk.pose]
    payload = {
        "model": manipulator.name,
        "actuators_m": q,
        "pose": dict(zip(jaxcal.internal.POSE_COMPONENT_NAMES, pose)),
        "units": dict(zip(jaxcal.internal.POSE_COMPONENT_NAMES, jaxcal.internal.POSE_COMPONENT_UNITS)),
        "orientation_convention": "R = Rx(alpha) Ry(beta) Rz(gamma)",
        "converged": True,
        "residual_norm_m": float(fk.residual_norm),
    }
    lines = [f"pose of {manipulator.name} at q = {q} m (converged):"]
    lines += [f"  {n:<6} {v: .12f} {u}" for n, v, u in zip(jaxcal.internal.POSE_COMPONENT_NAMES, pose, jaxcal.internal.POSE_COMPONENT_UNITS)]
    emit(args, payload, "\n".join(lines))


def _calibrated_set(manipulator, measurement, payload, rank: int) -> str:
    """The line (and ``payload["calibrate"]``) saying which set ``jaxcal calibrate`` identifies
    under its defaults (``--base complete``, ``--second-stage auto``), and why."""
    import jaxcal

    names = jaxcal.parameter_names(nominal_parameters_of(manipulator))
    first = jaxcal.internal.resolve_identified(manipulator, measurement, "complete")
    second = jaxcal.internal.resolve_second_stage(manipulator, measurement, "complete")
    payload["calibrate"] = {
        "identified": [names[i] for i in first],
        "second_stage": [names[i] for i in second],
        "second_stage_adds": [names[i] for i in second if i not in set(first)],
        "second_stage_keeps": "each added parameter whose standard error at the first stage's result is at most "
                              "0.1 mm or 1 mrad; the others held",
    }
    which = ("the 6-DOF base set of the complete model" if isinstance(measurement, jaxcal.Measurement)
             else f"the base set {type(measurement).__name__} sees")
    line = f"  calibrate identifies {which} at the nominal geometry: {len(first)} parameters"
    if rank < len(first):
        line += (f", of which this measurement sees {rank} directions (the rest: held at their reference by TSVD "
                 "and RE, left free by LS)")
    if second:
        added = payload["calibrate"]["second_stage_adds"]
        line += (f"; then, from that first stage's result, the generic base set ({len(second)}: the nominal geometry "
                 f"hides {len(added)} that a real machine shows: {', '.join(added)}), each of those {len(added)} kept "
                 "only where the data resolves it to 0.1 mm / 1 mrad (its standard error there, from the stated noise "
                 "and the poses measured) and held at the first stage's value otherwise; --second-stage off keeps "
                 f"the {len(first)}")
    return line


def identifiability(args) -> None:
    import jaxcal

    manipulator = model(args)
    if args.poses < 1:
        raise JaxcalInputError(f"--poses must be a positive integer, got {args.poses}")
    own = manipulator
    given, _ = instrument(args)
    if given is not None:
        refuse_with_instrument(args, (("--dof", args.dof is not None), ("--frame instrument", args.frame != "base"),
                                      ("--target unknown", args.target != "known")))
        manipulator, measurement = instrumented(own, given), given
    else:
        args.dof = 6 if args.dof is None else args.dof
        if args.frame == "instrument" or args.target == "unknown":
            manipulator = jaxcal.MeasurementFrames(
                own, args.frame == "instrument", own.measurement_point if args.target == "unknown" else None
            )
        measurement = jaxcal.Measurement(dof=args.dof, tool_point=manipulator.measurement_point)
    try:
        report = jaxcal.model_identifiability(manipulator, measurement, args.poses, args.seed, args.rtol)
    except JaxcalInputError:
        raise
    except JaxcalError as error:
        raise ComputationFailed(str(error)) from None
    payload = {
        "model": manipulator.name,
        "dof": measurement.dof,
        "measured_components": list(measurement.component_names),
        **({"measurement_point_m": list(measurement.tool_point)} if given is None else {"measurement": args.measurement.strip()}),
        "poses": args.poses,
        "seed": args.seed,
        **report.as_dict(),
    }
    described = (f"{args.dof}-DOF measurement ({', '.join(measurement.component_names)})" if given is None else
                 f"{type(given).__name__} ({', '.join(measurement.component_names)}"
                 + (f"; {len(jaxcal.parameter_names(given.nominal_parameters()))} parameters of its own, identified "
                    "with the geometry)" if given.nominal_parameters() is not None else ")"))
    lines = [
        f"{manipulator.name}, {described}, {args.poses} poses, seed {args.seed}:",
        f"  rank {report.rank} of {report.n_params} parameters"
        f" (singular values below {args.rtol:g} x the largest count as zero)",
        f"  condition number of the identifiable set: {report.condition_number:.4g}",
    ]
    if report.limited_by_rows:
        lines.append(
            f"  {args.poses} poses x {len(measurement.component_names)} components = {report.n_rows} rows, "
            f"fewer than the {report.n_params} parameters: the rows cap the rank at {report.n_rows}; "
            "use more poses for the model's own rank"
        )
    if given is None and manipulator is not own:  # measurement frames
        gauge = len(manipulator.gauge_parameters)
        own_rank = jaxcal.model_identifiability(own, jaxcal.Measurement(dof=args.dof, tool_point=own.measurement_point),
                                                args.poses, args.seed, args.rtol).rank
        added = report.rank - own_rank
        what = [w for w, on in (("the instrument transform", args.frame == "instrument"),
                                ("the target point", args.target == "unknown")) if on]
        payload["frames"] = {"frame": args.frame, "target": args.target, "frame_parameters": gauge,
                             "rank_without_frames": own_rank, "datum_constraints": gauge - added}
        lines.append(
            f"  measurement frames: {gauge} parameters ({' and '.join(what)}) add {added} to the rank "
            f"({own_rank} -> {report.rank}); {gauge - added} duplicate freedoms of the geometry (a rigid motion of the "
            f"base, of the platform frame), which calibrate fixes by as many datum constraints (the geometry closest "
            "to nominal in tolerance units; jaxcal/_identification/frames.py)"
        )
    lines.append(_calibrated_set(manipulator, measurement, payload, report.rank))
    lines.append("  singular values: " + " ".join(f"{float(v):.4g}" for v in report.singular_values))
    lines.append("  unidentifiable:")
    for item in report.unidentifiable:
        if item.absorbed_by:
            terms = " ".join(f"{c:+.6g} {n}" for n, c in item.absorbed_by.items())
            lines.append(f"    {item.name:<34} absorbed by {terms}")
        else:
            lines.append(f"    {item.name:<34} no effect on the measurements")
    emit(args, payload, "\n".join(lines))
