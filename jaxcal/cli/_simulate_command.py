"""``jaxcal simulate``: measurements of a "real" machine (the nominal geometry plus random
errors) at random poses (``--poses``), at a plan's poses (``--plan``), or an instrument's readings
(``--measurement``), with its true parameters (``--truth``)."""

import os

from .._core.errors import JaxcalInputError
from .._core.seeds import key_from_seed
from .._kinematics.manipulator import nominal_parameters_of
from .._measurement.simulation import keys_from_seed
from ..io import plan_files
from ._common import ComputationFailed, describe, emit, instrument, instrumented, model, refuse_with_instrument


#: How far (m, or rad for a rotary actuator) a plan file's commands may be from the nominal
#: inverse kinematics of its task coordinates (they are written with every digit).
PLAN_COMMAND_TOLERANCE = 1e-9


def simulate(args) -> None:
    """``jaxcal simulate``: at random poses (``--poses``), or at a plan's poses (``--plan``)."""
    if args.measurement is not None and args.plan is None:
        return simulate_instrument(args, *instrument(args))
    if args.plan is None:
        args.dof = 6 if args.dof is None else args.dof
        args.poses = 50 if args.poses is None else args.poses
        return simulate_random(args)
    return _simulate_plan(args)


def _simulate_plan(args) -> None:
    import jax
    import jax.numpy as jnp
    import numpy as np

    import jaxcal
    from .. import design

    manipulator = model(args)
    if args.poses is not None:
        raise JaxcalInputError("--poses and --plan exclude each other: a plan sets the poses")
    for option, given in (("--frame instrument", args.frame != "base"), ("--target-offset", args.target_offset is not None),
                          ("--clean-out", args.clean_out is not None), ("--blunders", args.blunders != 0)):
        if given:
            raise JaxcalInputError(f"{option} is for random poses, not with --plan")
    check_simulation_options(args)
    tasks, metadata, commands = plan_files.read_plan(args.plan, manipulator, with_commands=True)
    given, text = _plan_instrument(args, metadata)
    dof = args.dof if given is None else given.dof
    if dof is None:
        try:
            dof = int(metadata.get("dof", 6))
        except ValueError:
            raise JaxcalInputError(f"{args.plan}: 'dof: {metadata['dof']}' is not 6, 5 or 3") from None
        if dof not in (6, 5, 3):
            raise JaxcalInputError(f"{args.plan}: 'dof: {dof}' is not 6, 5 or 3")
    measurement = given if given is not None else jaxcal.Measurement(
        dof=dof,
        position_std=5e-6 if args.position_std is None else args.position_std,
        orientation_std=2e-5 if args.orientation_std is None else args.orientation_std,
        tool_point=manipulator.measurement_point,
    )
    robot = instrumented(manipulator, given)
    ik = jaxcal.inverse_kinematics(manipulator, nominal_parameters_of(manipulator), jnp.asarray(tasks))
    unreached = np.flatnonzero(~np.asarray(ik.converged & ik.within_stroke))
    if unreached.size:
        raise JaxcalInputError(
            f"{args.plan}: the pose of row {int(unreached[0]) + 1} is not reached by {manipulator.name} "
            "inside its stroke"
        )
    if commands is not None:  # read, not ignored: they must be the commands of the poses
        gap = np.max(np.abs(commands - np.asarray(ik.actuators)), axis=-1)
        off = np.flatnonzero(gap > PLAN_COMMAND_TOLERANCE)
        if off.size:
            raise JaxcalInputError(
                f"{args.plan}: the commands of row {int(off[0]) + 1} differ by {gap[off[0]]:.3g} (m or rad) from the nominal "
                f"inverse kinematics of its task coordinates ({off.size} rows in all); a plan's poses are its task "
                "coordinates: delete the command columns or make them agree"
            )
    # The keys as in jaxcal simulate: the same seed, the same machine.
    error_key, data_key = keys_from_seed(args.seed)
    true = jaxcal.perturb_parameters(nominal_parameters_of(robot), error_key, args.length_error, args.angle_error)
    data, ok = design.measurements_at(robot, true, measurement, jax.random.split(data_key)[1], ik.actuators)
    if not bool(ok):
        raise ComputationFailed("the simulated machine failed to reach some pose of the plan")
    write_simulation(args, manipulator, measurement, true, data,
                     {"poses": int(tasks.shape[0]), "dof": dof, "plan": args.plan}, f" at the poses of {args.plan}",
                     measurement_name=None if text is None else user_instrument_name(text))


def _plan_instrument(args, metadata):
    """``(instrument, text)`` of ``simulate --plan``: ``--measurement``, or the plan's own
    ``# measurement:`` line (a plan of ``design poses --measurement``); ``(None, None)`` for a
    pose plan. The two must agree where both are given; a contact is refused."""
    from ..io.instruments import parse_measurement

    given, text = instrument(args)
    declared = metadata.get("measurement")
    if declared is not None:
        planned = parse_measurement(declared, f"{args.plan}: '# measurement:'")
        if given is not None and given != planned:
            raise JaxcalInputError(f"{args.plan} is a plan for {declared}, not for --measurement {text}")
        given, text = planned, declared
    if given is None:
        return None, None
    refuse_with_instrument(args, (("--dof", args.dof is not None), ("--position-std", args.position_std is not None),
                                  ("--orientation-std", args.orientation_std is not None)))
    if given.touches:
        raise JaxcalInputError(f"{type(given).__name__} is a contact: its poses are wherever the machine touches, "
                               "not a plan's (simulate it at random poses, without --plan)")
    return given, text


def check_simulation_options(args) -> None:
    """The checks every ``jaxcal simulate`` makes before computing: error sizes ``>= 0`` (the
    noise stds, ``> 0``, are checked by ``main`` for every command), two distinct output files,
    both writable."""
    from ..io.files import check_output_path

    for option, unit in (("length_error", "m"), ("angle_error", "rad")):
        value = getattr(args, option)
        if value is not None and not value >= 0:
            raise JaxcalInputError(f"--{option.replace('_', '-')} must be >= 0 ({unit}), got {value!r}")
    if getattr(args, "blunders", 0) < 0:
        raise JaxcalInputError(f"--blunders must be >= 0, got {args.blunders}")
    if getattr(args, "blunder_size", 1.0) is not None and not getattr(args, "blunder_size", 1.0) > 0:
        raise JaxcalInputError("--blunder-size must be > 0 (m)")
    if os.path.abspath(args.out) == os.path.abspath(args.truth):
        raise JaxcalInputError("--out and --truth name the same file")
    for path in (args.out, args.truth):
        check_output_path(path, args.force)


def simulate_random(args) -> None:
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
    if args.clean_out is not None:
        if args.frame == "base" and args.target_offset is None:
            raise JaxcalInputError("--clean-out needs --frame instrument or --target-offset (it is their clean twin)")
        if os.path.abspath(args.clean_out) in (os.path.abspath(args.out), os.path.abspath(args.truth)):
            raise JaxcalInputError("--clean-out names the same file as --out or --truth")
        from ..io.files import check_output_path

        check_output_path(args.clean_out, args.force)
    if args.blunders > args.poses:
        raise JaxcalInputError(f"--blunders {args.blunders} is more than the {args.poses} poses")
    frames = simulation_frames(args, manipulator)
    error_key, data_key = keys_from_seed(args.seed)
    true = jaxcal.perturb_parameters(nominal_parameters_of(manipulator), error_key, args.length_error, args.angle_error)
    settings = {"poses": args.poses, "dof": args.dof}
    if frames is None:
        data, ok = jaxcal.simulate_measurements(manipulator, true, measurement, data_key, args.poses)
        metadata = {}
    else:
        frames, pose, point = frames
        true = jaxcal.internal.datum_true_parameters(frames, true)
        framed = frames.framed(true, pose, point)
        if frames.target is not None:
            measurement = jaxcal.Measurement(measurement.dof, measurement.position_std, measurement.orientation_std)
        data, ok = jaxcal.simulate_measurements(frames, framed, measurement, data_key, args.poses)
        metadata = {"frame": args.frame} | ({"measurement_point_m": "unknown"} if frames.target is not None else {})
        if args.clean_out is not None:
            clean = _clean_measurements(manipulator, frames, framed, measurement, data)
    if not bool(ok):
        raise ComputationFailed("the simulated machine failed to reach some sampled pose")
    if args.blunders:
        data, rows = jaxcal.internal.plant_blunders(data, jax.random.fold_in(key_from_seed(args.seed), 7), args.blunders,
                                           args.blunder_size)
        settings |= {"blunder_rows": [int(r) + 1 for r in rows], "blunder_size_m": args.blunder_size}
    if args.clean_out is None:
        clean = None
    write_simulation(args, manipulator, measurement, true if frames is None else framed, data, settings,
                     metadata=metadata, clean=clean)


def user_instrument_name(text):
    """The ``path/to/instrument.py:ClassName`` of a ``--measurement`` of the user's own, else None."""
    name = text.partition("(")[0].strip()
    return name if ":" in name else None


def simulate_instrument(args, measurement, text) -> None:
    """``jaxcal simulate --measurement``: an instrument's readings at random poses (for a
    contact, the nearest poses where the real machine touches), its own unknowns drawn with
    the geometry's (``--length-error``, ``--angle-error``) and recorded in ``truth.json``."""
    import jaxcal

    manipulator = model(args)
    refuse_with_instrument(args, (
        ("--dof", args.dof is not None), ("--position-std", args.position_std is not None),
        ("--orientation-std", args.orientation_std is not None), ("--frame instrument", args.frame != "base"),
        ("--target-offset", args.target_offset is not None), ("--clean-out", args.clean_out is not None),
        ("--blunders", args.blunders != 0),
    ))
    poses = 50 if args.poses is None else args.poses
    if poses < 1:
        raise JaxcalInputError(f"--poses must be a positive integer, got {poses}")
    check_simulation_options(args)
    robot = instrumented(manipulator, measurement)
    error_key, data_key = keys_from_seed(args.seed)
    true = jaxcal.perturb_parameters(nominal_parameters_of(robot), error_key, args.length_error, args.angle_error)
    data, ok = jaxcal.simulate_measurements(robot, true, measurement, data_key, poses)
    if not bool(ok):
        what = f"make the contact {type(measurement).__name__} at" if measurement.touches else "reach"
        raise ComputationFailed(f"the simulated machine failed to {what} some sampled pose")
    write_simulation(args, manipulator, measurement, true, data, {"poses": poses, "dof": measurement.dof},
                     measurement_name=user_instrument_name(text))


def _clean_measurements(manipulator, frames, framed, measurement, data):
    """``(measurement, data)`` of the campaign's clean twin: the same commands and noise draws,
    measured in the base frame at the true measured point, without blunders."""
    import jax.numpy as jnp
    import numpy as np

    import jaxcal

    point = manipulator.measurement_point if framed.target_point is None else tuple(np.asarray(framed.target_point).tolist())
    twin = jaxcal.Measurement(measurement.dof, measurement.position_std, measurement.orientation_std, tuple(point))
    noise = data.measured - jaxcal.predict_measurements(frames, framed, data.actuators, measurement)[0]
    exact, _ = jaxcal.predict_measurements(manipulator, framed.geometry, data.actuators, twin)
    return twin, jaxcal.CalibrationData(data.actuators, exact + jnp.asarray(noise), data.row_weights)


def simulation_frames(args, manipulator):
    """``(frames, instrument_pose, target_point)`` that ``jaxcal simulate --frame instrument``
    / ``--target-offset`` asks for, or None for base-frame measurements at the known point."""
    import jaxcal
    from ..io.tables import parse_floats

    if args.frame == "base" and args.target_offset is None:
        return None
    pose = parse_floats(args.instrument_pose, "--instrument-pose")
    if len(pose) != 6:
        raise JaxcalInputError(f"--instrument-pose needs 6 numbers (x,y,z in m, alpha,beta,gamma in rad), got {len(pose)}")
    if max(abs(pose[3]), abs(pose[5])) > 3.0 or abs(pose[4]) > 1.5:
        raise JaxcalInputError("--instrument-pose: |alpha|, |gamma| must stay below 3 rad and |beta| below 1.5 rad "
                               "(measured angles would wrap)")
    point = None
    if args.target_offset is not None:
        offset = parse_floats(args.target_offset, "--target-offset")
        if len(offset) != 3:
            raise JaxcalInputError(f"--target-offset needs 3 numbers (m), got {len(offset)}")
        point = [a + b for a, b in zip(manipulator.measurement_point, offset)]
    frames = jaxcal.MeasurementFrames(manipulator, args.frame == "instrument",
                                      manipulator.measurement_point if point is not None else None)
    return frames, pose if args.frame == "instrument" else None, point


def write_simulation(args, manipulator, measurement, true, data, settings: dict, where: str = "", metadata=None,
                     clean=None, measurement_name=None) -> None:
    """Write a simulation's measurements (``--out``) and true parameters (``--truth``; for a
    :class:`jaxcal.internal.FramedParameters` the geometry and the true frames), the settings recorded
    in both, and report it; ``where`` says at which poses (text only); ``metadata`` adds header
    lines to the measurements, ``clean`` (measurement, data) the clean twin to ``--clean-out``."""
    import jaxcal

    settings = {"seed": args.seed, **settings, "length_error_m": args.length_error, "angle_error_rad": args.angle_error}
    jaxcal.io.write_measurements(args.out, manipulator, measurement, data, {**(metadata or {}), **settings}, args.force,
                              measurement_name)
    extra = {}
    if clean is not None:
        twin = {k: v for k, v in settings.items() if not k.startswith("blunder")}
        jaxcal.io.write_measurements(args.clean_out, manipulator, *clean, {"frame": "base", **twin, "clean_twin_of": args.out},
                                  args.force)
        extra["clean_measurements"] = args.clean_out
        where += (f" (and their clean twin, in the base frame at the true point without blunders, to {args.clean_out})")
    jaxcal.io.write_parameters(args.truth, manipulator, true, args.force, simulation=settings, **extra)
    emit(
        args,
        {"measurements": args.out, "truth": args.truth, **settings, "model": manipulator.name, **extra},
        f"wrote {settings['poses']} simulated "
        + (f"{settings['dof']}-DOF measurements" if isinstance(measurement, jaxcal.Measurement) else
           f"readings of {describe(measurement)}")
        + f" of {manipulator.name}{where} to "
        f"{args.out} and the true parameters to {args.truth}",
    )


