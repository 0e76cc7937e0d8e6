"""Proof by calibration of a structure study: a model as designed and as the structure
optimisation would build it, each measured with its plan and calibrated over the same simulated
machines' errors and noise (TSVD with GCV, and LS).

    python docs/examples/structure_validation.py [--model 3prs] [--dof 5] [--poses 20]
        [--steps 50] [--trials 50] [--coarse 3]

Three designs, judged by the max position error over the model's default target grid after
calibration (median and p90 over the trials, the same machines for each):

- *as designed*: the nominal dimensions, measured with their own exchange plan (D);
- *structure, plan fixed*: the dimensions optimised (``jaxcal.design.optimise_structure``, the
  predicted mean position error under the workspace constraint, on a coarse target grid of
  ``--coarse`` points per task axis) with the nominal design's exchange plan for the predicted
  error held fixed, then measured with their own exchange plan (D);
- *structure and plan jointly*: the same optimisation with ``move_plan=True`` (the plan's poses
  move with the dimensions), measured with the plan it moved to, and with its own exchange
  plan (D) too (which tells the geometry's gain from the plan's).

Prints the dimensions, the predicted errors and the calibrated medians / p90s.
"""

import argparse

import jax
import numpy as np

import jaxcal
from jaxcal import design


def _calibrated(label, machine, tasks, args, key):
    problem = design.design_problem(machine, dof=args.dof)
    predicted = design.estimator_error(problem, tasks, "tsvd", key=jax.random.PRNGKey(1))
    run = design.validate_plan(problem, tasks, key, args.trials)
    cells = []
    for method in ("ls", "tsvd"):
        f = design.error_distribution(run, method)
        cells.append(f"{method.upper()} {f.median_position_m * 1e6:.2f} / {f.p90_position_m * 1e6:.2f} um "
                     f"({f.converged_trials} of {args.trials})")
    print(f"  {label:27s} predicted TSVD median {predicted.median_max_position * 1e6:.2f} um; "
          "calibrated median / p90 " + ", ".join(cells), flush=True)
    jax.clear_caches()


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="3prs")
    parser.add_argument("--dof", type=int, default=5)
    parser.add_argument("--poses", type=int, default=20)
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--trials", type=int, default=50)
    parser.add_argument("--coarse", type=int, default=3, help="target points per task axis of the optimisation")
    args = parser.parse_args(argv)
    jaxcal.internal.limit_threads()  # jaxlib 0.10's deadlock; a no-op elsewhere
    jaxcal.configure()
    robot = jaxcal.get_model(args.model)
    names = design.design_dimensions(robot)
    units = [design.DIMENSION_UNITS[n] for n in names]
    coarse = design.design_problem(robot, dof=args.dof, points_per_axis=args.coarse)
    plan = design.exchange_plan(coarse, args.poses, "error").tasks
    studies = {"fixed": design.optimise_structure(coarse, plan, steps=args.steps),
               "jointly": design.optimise_structure(coarse, plan, steps=args.steps, move_plan=True)}
    built = {}
    for how, study in studies.items():
        built[how] = design.with_dimensions(robot, names, [float(v) for v in np.asarray(study.optimised)])
        print(f"structure, plan {how}: predicted mean position error {float(study.nominal_loss) * 1e6:.3f} -> "
              f"{float(study.optimised_loss) * 1e6:.3f} um; "
              + ", ".join(f"{n} {float(a):.4f} -> {float(b):.4f} {u}"
                          for n, u, a, b in zip(names, units, study.nominal, study.optimised)), flush=True)
    key = jax.random.PRNGKey(3)
    print(f"{robot.name}, {args.dof}-DOF, plans of {args.poses} poses, {args.trials} machines:")
    for label, machine in (("as designed", robot), ("structure, plan fixed", built["fixed"]),
                           ("jointly", built["jointly"])):
        tasks = design.exchange_plan(design.design_problem(machine, dof=args.dof), args.poses, "d").tasks
        _calibrated(label + " (exchange plan)", machine, tasks, args, key)
    _calibrated("jointly (its moved plan)", built["jointly"], studies["jointly"].tasks, args, key)


if __name__ == "__main__":
    main()
