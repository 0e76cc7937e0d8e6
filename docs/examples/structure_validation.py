"""Proof by calibration of a structure study: the 3-PRS as designed and as the structure
optimisation would build it, each measured with its own exchange plan and calibrated over the
same 50 simulated machines' errors and noise (TSVD with GCV, and LS).

    python docs/examples/structure_validation.py [--dof 5] [--poses 20] [--steps 50] [--trials 50]

The dimensions are optimised (``jaxcal.design.optimise_structure``, the predicted mean position
error, under the workspace constraint) with the exchange plan of the nominal design held fixed,
on a 3 x 3 x 3 target grid; each geometry then gets the exchange plan (D) of its own kinematics
over the 7 x 7 x 7 grid, and is judged by the max position error over that grid after
calibration. Prints the dimensions, the predicted errors and the calibrated medians / p90s.
"""

import argparse

import jax
import numpy as np

import jaxcal
from jaxcal import design


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dof", type=int, default=5)
    parser.add_argument("--poses", type=int, default=20)
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--trials", type=int, default=50)
    args = parser.parse_args(argv)
    jaxcal.configure()
    robot = jaxcal.get_model("3prs")
    names = design.design_dimensions(robot)
    coarse = design.design_problem(robot, dof=args.dof, points_per_axis=3)
    plan = design.exchange_plan(coarse, args.poses, "error").tasks
    study = design.optimise_structure(coarse, plan, steps=args.steps)
    built = design.with_dimensions(robot, names, [float(v) for v in np.asarray(study.optimised)])
    print(f"structure: predicted mean position error {float(study.nominal_loss) * 1e6:.3f} -> "
          f"{float(study.optimised_loss) * 1e6:.3f} um with the nominal design's plan; "
          + ", ".join(f"{n} {float(a):.4f} -> {float(b):.4f}" for n, a, b in zip(names, study.nominal, study.optimised)))
    key = jax.random.PRNGKey(3)
    for label, machine in (("as designed", robot), ("as optimised", built)):
        problem = design.design_problem(machine, dof=args.dof)
        tasks = design.exchange_plan(problem, args.poses, "d").tasks
        predicted = design.estimator_error(problem, tasks, "tsvd", key=jax.random.PRNGKey(1))
        run = design.validate_plan(problem, tasks, key, args.trials)
        cells = []
        for method in ("ls", "tsvd"):
            f = design.error_distribution(run, method)
            cells.append(f"{method.upper()} {f.median_position_m * 1e6:.2f} / {f.p90_position_m * 1e6:.2f} um "
                         f"({f.converged_trials} of {args.trials})")
        print(f"  {label:13s} its exchange plan of {args.poses}: predicted TSVD median {predicted.median_max_position * 1e6:.2f} um; "
              "calibrated median / p90 " + ", ".join(cells))
        jax.clear_caches()


if __name__ == "__main__":
    main()
