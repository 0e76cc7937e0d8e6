"""``jaxcal design poses``, ``next``, ``size`` and ``structure``: design studies
(:mod:`jaxcal.design`) on the command line."""

import os
import sys

from .._core.errors import JaxcalInputError
from .._core.seeds import key_from_seed
from .._measurement.simulation import keys_from_seed
from ..io import plan_files
from ._common import (
    MEASUREMENT_HELP, Progress, describe, emit, instrument, instrumented, model, refuse_with_instrument, seed_option,
    count_option,
)

#: Plan sizes of the random plans the Monte Carlo of ``--validate`` compares with, as
#: multiples of the optimised plan's N.
VALIDATION_MULTIPLES = (1.0, 1.5, 2.0, 3.0)


def add_parsers(command, model_option) -> None:
    """Register ``design`` (with its subcommands) through the parser's ``command`` helper."""
    from ..design import CRITERIA

    p = command("design", "design studies: measurement plans and structure dimensions by gradient")
    sub = p.add_subparsers(dest="design_command", required=True, metavar="STUDY")
    poses = sub.add_parser(
        "poses", help="a measurement plan of N poses for an index (greedy + exchange; optional gradient steps)",
        description="Choose a measurement plan of N poses in the output range for a criterion: greedy + "
        "exchange over the grid of candidate poses the predicted error is evaluated on, then, with --steps, "
        "projected Adam steps in continuous task space from that plan and from K random plans; compared with "
        "K random plans of the same size.",
    )
    poses.add_argument("--json", action="store_true", help="print JSON on stdout")
    model_option(poses)
    poses.add_argument("--dof", type=int, choices=(6, 5, 3), help="measured DOF (6)")
    poses.add_argument("--measurement", help=MEASUREMENT_HELP + " (instead of --dof; not a contact, whose poses are "
                       "wherever the machine touches): the plan for its readings, its unknowns identified with the geometry")
    poses.add_argument("--poses", type=count_option, required=True, help="N, poses in the plan")
    poses.add_argument("--criterion", default="d", help=f"one of {', '.join(CRITERIA)} (d)")
    poses.add_argument("--steps", type=count_option, default=0,
                       help="gradient steps from the exchange plan and the random plans (0: the exchange plan)")
    poses.add_argument("--starts", type=count_option, default=8, help="random plans K, compared with and started from (8)")
    poses.add_argument("--seed", type=seed_option, default=0, help="PRNG seed of the starts and the Monte Carlo (0)")
    poses.add_argument("--include", metavar="PLAN.csv",
                       help="poses the plan must contain (home, fixtures): a plan file's task coordinates")
    _constraint_options(poses)
    poses.add_argument("--holdout", type=count_option, default=0, metavar="H",
                       help="also choose H interior poses away from the plan, to measure for validation (0)")
    poses.add_argument("--holdout-out", metavar="HELD.csv", help="plan CSV of the held-out poses (with --holdout)")
    poses.add_argument("--predict", choices=("ls", "tsvd", "re", "map"), metavar="METHOD",
                       help="also predict the max position error after calibrating the plan with METHOD (ls, tsvd, "
                       "re at the expected-GCV parameter, map): median and p90 over simulated machines")
    poses.add_argument("--validate", type=count_option, default=0, metavar="T",
                       help="Monte Carlo of T >= 50 calibrations with the plan and with random plans (0: none)")
    poses.add_argument("--out", required=True, help="plan CSV to write")
    poses.add_argument("--force", action="store_true", help="overwrite an existing output file")
    following = sub.add_parser(
        "next", help="the next K poses to measure, given a measurement file of the poses measured so far",
        description="The K poses that add the most to the criterion to the poses of a measurement file (where "
        "the nominal machine's forward kinematics puts its commands): greedy + exchange over the candidate "
        "grid, the measured poses held in the plan. Writes them as a plan file for simulate --plan or the "
        "machine.",
    )
    following.add_argument("measurements", help="measurement CSV of the poses measured so far")
    following.add_argument("--json", action="store_true", help="print JSON on stdout")
    model_option(following)
    following.add_argument("--poses", type=count_option, required=True, help="K, new poses to choose")
    following.add_argument("--criterion", default="d", help=f"one of {', '.join(CRITERIA)} (d)")
    _constraint_options(following)
    following.add_argument("--out", required=True, help="plan CSV of the K new poses to write")
    following.add_argument("--force", action="store_true", help="overwrite an existing output file")
    size = sub.add_parser(
        "size", help="how many poses: the predicted error after calibration against N, and the N that reaches a target",
        description="For plan sizes N from the fewest that determine the identified set up to --max-poses, the "
        "predicted max position error after calibrating (median over simulated machines; design.estimator_error) "
        "with the exchange plan of N poses and with random plans of N poses, and the smallest N that reaches "
        "--target-error.",
    )
    size.add_argument("--json", action="store_true", help="print JSON on stdout")
    model_option(size)
    size.add_argument("--dof", type=int, choices=(6, 5, 3), default=6, help="measured DOF (6)")
    size.add_argument("--target-error", type=float, required=True, metavar="E",
                      help="the max position error to reach, m (e.g. 8e-6)")
    size.add_argument("--method", choices=("ls", "tsvd", "re", "map"), default="tsvd",
                      help="the estimator calibrate will run (tsvd, at the expected-GCV rank)")
    size.add_argument("--max-poses", type=count_option, help="the largest N tried (six times the fewest)")
    size.add_argument("--random", type=count_option, default=8, help="random plans per N (8)")
    size.add_argument("--seed", type=seed_option, default=0, help="PRNG seed of the random plans and the machines (0)")
    size.add_argument("--plot", metavar="PNG", help="also draw the curves into this PNG file")
    size.add_argument("--force", action="store_true", help="overwrite an existing --plot file")
    structure = sub.add_parser(
        "structure", help="gradient of the predicted error with respect to the design dimensions, and their optimisation",
        description="The predicted error after calibration with a plan optimised at the nominal geometry: its "
        "gradient with respect to the design dimensions (checked by central differences), and the dimensions "
        "optimised with optax under the workspace constraint (output range reached inside the stroke, "
        "loop-closure condition number below 1.5 x the nominal's worst).",
    )
    structure.add_argument("--json", action="store_true", help="print JSON on stdout")
    model_option(structure)
    structure.add_argument("--dof", type=int, choices=(6, 5, 3), default=5, help="measured DOF (5)")
    structure.add_argument("--poses", type=count_option, default=20, help="N, poses in the plan (20)")
    structure.add_argument("--criterion", default="error", help=f"the plan's criterion, one of {', '.join(CRITERIA)} (error)")
    structure.add_argument("--plan-steps", type=count_option, default=100, help="plan optimiser steps (100)")
    structure.add_argument("--steps", type=count_option, default=50, help="structure optimiser steps (50)")
    structure.add_argument("--jointly", action="store_true",
                           help="optimise the plan's poses together with the dimensions (the plan moves with each "
                           "structure step), instead of holding the plan fixed")
    structure.add_argument("--points-per-axis", type=count_option, default=4, help="targets per task axis (4)")
    structure.add_argument("--seed", type=seed_option, default=0, help="PRNG seed of the plan's starts (0)")


def _constraint_options(parser) -> None:
    parser.add_argument("--stroke-margin", type=float, default=0.0, metavar="M",
                        help="keep every command at least M (m, or rad for a rotary actuator) inside the stroke (0)")
    parser.add_argument("--min-separation", type=float, default=0.0, metavar="F",
                        help="every two poses differ in some task coordinate by at least F of its range (0)")
    parser.add_argument("--visible", metavar="path.py:function",
                        help="the instrument's line of sight or reach: a function of the platform poses (C, 6; m, rad) "
                        "returning (C,) booleans")


def _constraints(args) -> dict:
    """The exchange plan's constraints of the command line, checked."""
    from .._core.user_code import load_user_function

    if not args.stroke_margin >= 0:
        raise JaxcalInputError(f"--stroke-margin must be at least 0 (m or rad), got {args.stroke_margin}")
    if not 0 <= args.min_separation <= 1:
        raise JaxcalInputError(f"--min-separation is a fraction of the output range in [0, 1], got {args.min_separation}")
    visible = None if args.visible is None else load_user_function(args.visible, "visibility function", "sight.py")
    return {"stroke_margin": args.stroke_margin, "min_separation": args.min_separation, "visible": visible}


def _constraint_metadata(args) -> dict:
    return {**({"stroke_margin": args.stroke_margin} if args.stroke_margin else {}),
            **({"min_separation": args.min_separation} if args.min_separation else {}),
            **({"visible": args.visible} if args.visible else {})}


def _criterion(name):
    from ..design import CRITERIA

    if name not in CRITERIA:
        raise JaxcalInputError(f"unknown criterion {name!r}; known criteria: {', '.join(CRITERIA)}")
    return CRITERIA[name]


def _check_plan_size(manipulator, measurement, n_poses) -> None:
    """Refuse a plan too small for the identified set before anything is compiled
    (``measurement``: a DOF, or an instrument)."""
    from .._identification.identifiability import resolve_identified
    from .._measurement.measurement import Measurement

    if isinstance(measurement, int):
        measurement = Measurement(dof=measurement)
    n, dof = len(resolve_identified(manipulator, measurement, "measured")), measurement.dof
    minimum = -(-n // dof)
    if n_poses < minimum:
        raise JaxcalInputError(
            f"--poses {n_poses} gives {n_poses * dof} measured rows ({describe(measurement)}), fewer than the {n} "
            f"parameters {manipulator.name} identifies: at least {minimum} poses are needed"
        )


def design_poses(args) -> None:
    import jax
    import numpy as np

    from .. import design
    from ..io.files import check_output_path

    manipulator = model(args)
    criterion = _criterion(args.criterion)
    check_output_path(args.out, args.force)
    for option, least in (("steps", 0), ("starts", 1)):
        if getattr(args, option) < least:
            raise JaxcalInputError(f"--{option} must be at least {least}, got {getattr(args, option)}")
    constraints = _constraints(args)
    if args.holdout < 0 or bool(args.holdout) != bool(args.holdout_out):
        raise JaxcalInputError("--holdout H (H >= 1) and --holdout-out FILE go together")
    if args.holdout_out:
        check_output_path(args.holdout_out, args.force)
        if os.path.abspath(args.holdout_out) == os.path.abspath(args.out):
            raise JaxcalInputError("--holdout-out must differ from --out")
    if args.validate and args.validate < 50:
        raise JaxcalInputError(f"--validate takes T >= 50 trials, got {args.validate}")
    given, text = instrument(args)
    if given is not None:
        refuse_with_instrument(args, (("--dof", args.dof is not None),))
        if given.touches:
            raise JaxcalInputError(f"{type(given).__name__} is a contact: its poses are wherever the machine touches, so "
                                   "there is no plan of poses to design")
        robot, measurement = instrumented(manipulator, given), given
    else:
        args.dof = 6 if args.dof is None else args.dof
        robot, measurement = manipulator, args.dof
    _check_plan_size(robot, measurement, args.poses)
    problem = (design.design_problem(manipulator, dof=args.dof) if given is None
               else design.design_problem(robot, measurement=given))
    optimisation_key, validation_key = keys_from_seed(args.seed)
    include = None if args.include is None else plan_files.read_plan(args.include, manipulator)[0]
    if args.steps:  # long work says so
        sys.stderr.write(f"jaxcal design poses: {args.steps} gradient steps from {args.starts + 1} starting plans of "
                         f"{args.poses} poses (its program alone takes tens of seconds to compile)\n")
        sys.stderr.flush()
    result = design.optimise_plan(problem, args.poses, args.criterion, args.steps, args.starts, optimisation_key,
                                  include=include, **constraints)
    candidates = len(design.default_candidates(problem, args.poses))
    optimised = result.indices
    random_index = jax.tree_util.tree_map(lambda a: a[1], result.start_indices)
    payload = {
        "model": manipulator.name,
        "dof": problem.measurement.dof,
        **({} if given is None else {"measurement": text}),
        "poses": args.poses,
        "identified_parameters": problem.n_identified,
        "criterion": args.criterion,
        "title": criterion.title,
        "unit": criterion.unit,
        "higher_is_better": criterion.higher_is_better,
        "initial": float(result.random_values[0]),
        "random_median": float(result.random_median),
        "random_best": float(result.random_best),
        "exchange": float(result.exchange_value),
        "candidates": candidates,
        "optimised": float(result.value),
        "random_values": [float(v) for v in np.asarray(result.random_values)],
        "optimised_values": [float(v) for v in np.asarray(result.values)],
        "steps": args.steps,
        "starts": args.starts,
        "seed": args.seed,
        "predicted_error": {"initial": random_index.predicted.as_dict(), "optimised": optimised.predicted.as_dict()},
        "condition_number": {"initial": float(random_index.condition_number),
                             "optimised": float(optimised.condition_number)},
        "out": args.out,
    }
    if args.predict:
        prediction = design.estimator_error(problem, result.tasks, args.predict, key=validation_key)
        payload["estimator_prediction"] = {
            "method": args.predict, "parameter": prediction.parameter,
            "median_max_position_m": prediction.median_max_position, "p90_max_position_m": prediction.p90_max_position,
            "median_max_tilt_rad": prediction.median_max_tilt, "p90_max_tilt_rad": prediction.p90_max_tilt,
        }
    if args.validate:
        payload["validation"] = _validate(problem, result.tasks, args.poses, args.validate, validation_key)
    metadata = {"dof": problem.measurement.dof, **({} if given is None else {"measurement": text}),
                "criterion": args.criterion, "value": repr(float(result.value)),
                "steps": args.steps, "starts": args.starts, "seed": args.seed,
                **({"include": args.include} if args.include else {}), **_constraint_metadata(args)}
    if args.holdout:
        held, held_actuators = design.holdout_poses(problem, result.tasks, args.holdout,
                                                    stroke_margin=constraints["stroke_margin"],
                                                    visible=constraints["visible"])
        payload["holdout"] = {"poses": args.holdout, "out": args.holdout_out}
    plan_files.write_plan(args.out, manipulator, result.tasks, result.actuators, metadata, args.force)
    if args.holdout:
        plan_files.write_plan(args.holdout_out, manipulator, held, held_actuators,
                          {**metadata, "role": "held-out poses for validation (not for calibrate)", "plan": args.out},
                          args.force)
    better = "higher" if criterion.higher_is_better else "lower"
    lines = [
        f"{args.criterion} ({criterion.title}; {better} is better) of plans of {args.poses} poses of "
        f"{manipulator.name} ({describe(problem.measurement)}, {problem.n_identified} identified parameters):",
        f"  a random plan              {result.random_values[0]:.6g}",
        f"  best of {args.starts} random plans    {result.random_best:.6g}",
        f"  exchange ({candidates} candidates) {result.exchange_value:.6g}",
        *([f"  optimised                  {result.value:.6g}  ({args.steps} projected Adam steps from the "
           f"exchange plan and the {args.starts} random plans)"] if args.steps else []),
        f"  least-squares noise floor (max over the output range of the position error's RMS): random "
        f"{float(random_index.predicted.max_position) * 1e6:.3f} um, this plan "
        f"{float(optimised.predicted.max_position) * 1e6:.3f} um",
    ]
    if args.predict:
        p = payload["estimator_prediction"]
        at = "" if p["parameter"] is None else f" at {'k' if args.predict == 'tsvd' else 'mu'} = {p['parameter']:g}"
        lines.append(f"  predicted max position error after {args.predict.upper()}{at} (over the machines): median "
                     f"{p['median_max_position_m'] * 1e6:.3f} um, p90 {p['p90_max_position_m'] * 1e6:.3f} um; max tilt "
                     f"median {p['median_max_tilt_rad'] * 1e6:.1f} urad")
    if args.validate:
        lines += _validation_lines(payload["validation"])
    lines.append(f"wrote {args.out}" + (f" and {args.holdout} held-out poses to {args.holdout_out}" if args.holdout else ""))
    emit(args, payload, "\n".join(lines))


def _validate(problem, tasks, n_poses, trials, key) -> dict:
    """The Monte Carlo of ``--validate``: the optimised plan against random plans of N and more
    poses, the same T machines for each."""
    import jax
    import numpy as np

    from .. import design

    sizes = sorted({max(n_poses, int(round(m * n_poses))) for m in VALIDATION_MULTIPLES})
    machines_key, poses_key = jax.random.split(key)
    # Long work says so: one Monte Carlo (a pipeline compiled anew) per plan size.
    progress = Progress("design poses", f"Monte Carlo of {trials} machines per plan, plans")
    runs = {"optimised": design.validate_plan(problem, tasks, machines_key, trials)}
    progress(1, 1 + len(sizes))
    for done, size in enumerate(sizes, start=2):
        plans = design.random_plans(problem.manipulator, jax.random.fold_in(poses_key, size), trials, size)
        runs[f"random_{size}"] = design.validate_plan(problem, plans, machines_key)
        progress(done, 1 + len(sizes))
    figures = {
        name: {method: design.error_distribution(run, method).as_dict() for method in ("before", "ls", "tsvd")}
        for name, run in runs.items()
    }
    match = {}
    for method in ("ls", "tsvd"):
        medians = [figures[f"random_{s}"][method]["median_position_m"] for s in sizes]
        target = figures["optimised"][method]["median_position_m"]
        match[method] = design.poses_to_match(sizes, medians, target)
    return {"trials": trials, "random_sizes": sizes, "figures": figures,
            "random_poses_to_match_median_position": {k: (None if not np.isfinite(v) else v) for k, v in match.items()}}


def _validation_lines(validation) -> list:
    lines = [f"Monte Carlo, {validation['trials']} machines (errors and noise), max errors over the output range:"]
    for name, figures in validation["figures"].items():
        for method in ("ls", "tsvd"):
            f = figures[method]
            lines.append(
                f"  {name:<12} {method:<4} position median {f['median_position_m'] * 1e6:8.3f} um, p90 "
                f"{f['p90_position_m'] * 1e6:8.3f} um; tilt median {f['median_tilt_rad'] * 1e6:8.3f} urad, p90 "
                f"{f['p90_tilt_rad'] * 1e6:8.3f} urad ({f['converged_trials']} converged)"
            )
    for method, n in validation["random_poses_to_match_median_position"].items():
        lines.append(f"  random poses to match the optimised plan's median position error ({method}): "
                     + ("more than the largest size tried" if n is None else f"{n:.1f}"))
    return lines


def design_next(args) -> None:
    import numpy as np

    from .. import design
    from ..io.measurement_files import measurement_setup
    from ..io.files import check_output_path
    from ..io.measurement_files import read_measurements

    manipulator = model(args)
    criterion = _criterion(args.criterion)
    check_output_path(args.out, args.force, inputs=(args.measurements,))
    if args.poses < 1:
        raise JaxcalInputError(f"--poses must be at least 1, got {args.poses}")
    constraints = _constraints(args)
    file = read_measurements(args.measurements, manipulator)
    setup = measurement_setup(file, manipulator)
    problem = design.design_problem(setup.manipulator, measurement=setup.measurement)
    rows = np.asarray(file.data.row_weights) > 0
    result = design.next_poses(problem, np.asarray(file.data.actuators)[rows], args.poses, args.criterion,
                               **constraints)
    before, after = result.measured_indices, result.plan.plan_indices
    value = lambda indices: float(criterion.pick(indices))
    payload = {
        "model": manipulator.name, "measurements": args.measurements, "measured_poses": int(rows.sum()),
        "poses": args.poses, "identified_parameters": problem.n_identified, "criterion": args.criterion,
        "title": criterion.title, "higher_is_better": criterion.higher_is_better,
        "measured": value(before), "with_next": value(after),
        "predicted_max_position_m": {"measured": float(before.predicted.max_position),
                                     "with_next": float(after.predicted.max_position)},
        "out": args.out,
    }
    metadata = {"dof": problem.measurement.dof, "criterion": args.criterion, "after": args.measurements,
                "value": repr(value(after)), **_constraint_metadata(args)}
    if file.instrument is not None:
        metadata["measurement"] = file.metadata.get("measurement")
    plan_files.write_plan(args.out, manipulator, result.tasks, result.actuators, metadata, args.force)
    emit(args, payload, "\n".join([
        f"{args.criterion} ({criterion.title}) of {manipulator.name} ({describe(problem.measurement)}, "
        f"{problem.n_identified} identified parameters):",
        f"  the {int(rows.sum())} poses of {args.measurements}  {value(before):.6g}  (predicted max position error "
        f"{float(before.predicted.max_position) * 1e6:.3f} um)",
        f"  with the next {args.poses}  {value(after):.6g}  ({float(after.predicted.max_position) * 1e6:.3f} um)",
        f"wrote {args.out} ({args.poses} poses)",
    ]))


def _size_figure(result, manipulator, path) -> None:
    import io

    from matplotlib.figure import Figure

    from ..io.files import write_atomic

    figure = Figure(figsize=(6.4, 4.2))
    axis = figure.subplots()
    axis.plot(result.sizes, result.exchange * 1e6, "o-", label="exchange plan (median over machines)")
    axis.fill_between(result.sizes, result.exchange * 1e6, result.exchange_p90 * 1e6, alpha=0.2,
                      label="exchange plan, median to p90")
    axis.plot(result.sizes, result.random * 1e6, "s--", label="random plans (median)")
    axis.axhline(result.target_error * 1e6, color="k", lw=1, ls=":", label="target")
    axis.set_xlabel("poses N"); axis.set_ylabel(f"predicted max position error after {result.method.upper()} (um)")
    axis.set_title(manipulator.name); axis.set_yscale("log"); axis.legend(fontsize=8)
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, dpi=110, format="png")
    write_atomic(path, buffer.getvalue(), force=True)


def design_size(args) -> None:
    import jax

    from .. import design
    from ..io.files import check_output_path

    manipulator = model(args)
    if not args.target_error > 0:
        raise JaxcalInputError(f"--target-error must be a positive length (m), got {args.target_error}")
    if args.random < 1:
        raise JaxcalInputError(f"--random must be at least 1, got {args.random}")
    if args.plot:
        check_output_path(args.plot, args.force)
    problem = design.design_problem(manipulator, dof=args.dof)
    if args.max_poses is not None and args.max_poses < problem.minimum_poses:
        raise JaxcalInputError(f"--max-poses must be at least {problem.minimum_poses} (the fewest poses that "
                               f"determine the {problem.n_identified} identified parameters), got {args.max_poses}")
    key, _ = keys_from_seed(args.seed)
    result = design.plan_size(problem, args.target_error, key, args.method, args.max_poses, args.random)
    if args.plot:
        _size_figure(result, manipulator, args.plot)
    payload = {
        "model": manipulator.name, "dof": args.dof, "method": args.method, "target_error_m": args.target_error,
        "sizes": [int(n) for n in result.sizes],
        "exchange_median_m": [float(v) for v in result.exchange],
        "exchange_p90_m": [float(v) for v in result.exchange_p90],
        "random_median_m": [float(v) for v in result.random],
        "exchange_poses": result.exchange_poses, "random_poses": result.random_poses,
        **({"plot": args.plot} if args.plot else {}),
    }
    reach = lambda n: f"{n} poses" if n is not None else f"more than the {int(result.sizes[-1])} tried"
    lines = [f"predicted max position error after {args.method.upper()} calibration of {manipulator.name} "
             f"({args.dof}-DOF, {problem.n_identified} identified parameters; median over simulated machines), um:",
             "      N   exchange (p90)      random plans"]
    lines += [f"  {int(n):5d}   {e * 1e6:8.3f} ({p * 1e6:.3f})   {r * 1e6:8.3f}"
              for n, e, p, r in zip(result.sizes, result.exchange, result.exchange_p90, result.random)]
    lines.append(f"to reach {args.target_error * 1e6:g} um: the exchange plan needs {reach(result.exchange_poses)}, "
                 f"random plans {reach(result.random_poses)}")
    if args.plot:
        lines.append(f"wrote {args.plot}")
    emit(args, payload, "\n".join(lines))


def design(args) -> None:
    """``jaxcal design STUDY``."""
    {"poses": design_poses, "next": design_next, "size": design_size,
     "structure": design_structure}[args.design_command](args)


def design_structure(args) -> None:
    import jax
    import numpy as np

    from .. import design

    manipulator = model(args)
    _criterion(args.criterion)
    names = design.design_dimensions(manipulator)
    for option, least in (("plan_steps", 0), ("steps", 0), ("points_per_axis", 2)):
        if getattr(args, option) < least:
            raise JaxcalInputError(f"--{option.replace('_', '-')} must be at least {least}")
    _check_plan_size(manipulator, args.dof, args.poses)
    problem = design.design_problem(manipulator, dof=args.dof, points_per_axis=args.points_per_axis)
    plan = design.optimise_plan(problem, args.poses, args.criterion, args.plan_steps, 4, key_from_seed(args.seed))
    gradient = design.structure_gradient(problem, plan.tasks, names)
    result = design.optimise_structure(problem, plan.tasks, names, args.steps, move_plan=args.jointly)

    def floats(a):
        return [float(v) for v in np.asarray(a)]

    payload = {
        "model": manipulator.name, "dof": args.dof, "poses": args.poses, "plan_criterion": args.criterion,
        "targets": int(problem.targets.shape[0]), "dimensions": list(names),
        "units": [design.DIMENSION_UNITS[n] for n in names],
        "nominal": floats(gradient.values),
        "predicted_mean_position_error_m": float(gradient.loss),
        "gradient_m_per_unit": floats(gradient.gradient),
        "central_differences_m_per_unit": floats(gradient.differences),
        "relative_error": floats(gradient.relative_error),
        "optimised": floats(result.optimised),
        "optimised_predicted_mean_position_error_m": float(result.optimised_loss),
        "condition_bound": float(result.condition_bound),
        "nominal_condition": float(result.nominal_condition),
        "optimised_condition": float(result.optimised_condition),
        "steps": args.steps,
        "jointly": args.jointly,
        "plan": [floats(row) for row in np.asarray(result.tasks)],
    }
    lines = [f"predicted mean position error after calibration of {manipulator.name} ({args.dof}-DOF, a plan of "
             f"{args.poses} poses optimised for {args.criterion}): {float(gradient.loss) * 1e6:.3f} um",
             "  dimension         nominal  unit   gradient (um per unit)   central differences   rel. error"]
    for n, u, v, g, d, e in zip(names, payload["units"], payload["nominal"], payload["gradient_m_per_unit"],
                                payload["central_differences_m_per_unit"], payload["relative_error"]):
        lines.append(f"  {n:<16} {v:9.5f}  {u:<4}  {g * 1e6:14.6f}          {d * 1e6:14.6f}   {e:9.2e}")
    moved = "the plan moving with the dimensions" if args.jointly else "the plan held fixed"
    lines.append(f"optimised ({args.steps} Adam steps, {moved}; condition number <= {payload['condition_bound']:.4g}, "
                 f"nominal worst {payload['nominal_condition']:.4g}): "
                 + ", ".join(f"{n} {v:.5f}" for n, v in zip(names, payload["optimised"]))
                 + f"; predicted error {float(result.optimised_loss) * 1e6:.3f} um "
                 f"(condition {payload['optimised_condition']:.4g})")
    emit(args, payload, "\n".join(lines))
