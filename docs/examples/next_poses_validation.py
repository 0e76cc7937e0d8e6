"""Proof by calibration of ``jaxcal design next``: M poses measured so far, then K more chosen by
:func:`jaxcal.design.next_poses` or drawn at random, each campaign of M + K poses calibrated
over the same T simulated machines (TSVD with GCV, and LS).

    python docs/examples/next_poses_validation.py [--model 3prs] [--dof 6] [--measured 12]
        [--next 8] [--trials 50] [--seed 0]

Prints the median and p90 of the max position error over the output range's targets (um) and
how many trials converged: the measured poses alone, with the next K, with K random ones (a
fresh random set per trial).
"""

import argparse

import jax
import numpy as np

import jaxcal
from jaxcal import design


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="3prs")
    parser.add_argument("--dof", type=int, default=6)
    parser.add_argument("--measured", type=int, default=12)
    parser.add_argument("--next", type=int, default=8)
    parser.add_argument("--trials", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    jaxcal.internal.limit_threads()  # jaxlib 0.10's deadlock; a no-op elsewhere
    jaxcal.configure()
    robot = jaxcal.get_model(args.model)
    problem = design.design_problem(robot, dof=args.dof)
    measured_key, random_key, machines_key = jax.random.split(jax.random.PRNGKey(args.seed), 3)
    measured = np.asarray(jaxcal.sample_tasks(robot, measured_key, args.measured))
    commands = jaxcal.inverse_kinematics(robot, robot.nominal_parameters(), measured).actuators
    chosen = design.next_poses(problem, commands, args.next, "d")
    extra = np.asarray(design.random_plans(robot, random_key, args.trials, args.next))
    campaigns = {
        f"the {args.measured} measured poses alone": np.broadcast_to(measured, (args.trials, *measured.shape)),
        f"with the next {args.next} (design next)": np.broadcast_to(np.asarray(chosen.plan.tasks),
                                                                   (args.trials, args.measured + args.next, measured.shape[1])),
        f"with {args.next} random poses": np.concatenate(
            [np.broadcast_to(measured, (args.trials, *measured.shape)), extra], axis=1),
    }
    print(f"{args.model}, {args.dof}-DOF, T = {args.trials} machines; max position error over "
          f"{problem.targets.shape[0]} targets after calibration, um (median / p90, converged trials):")
    for name, plans in campaigns.items():
        run = design.validate_plan(problem, plans, machines_key)
        cells = []
        for method in ("ls", "tsvd"):
            f = design.error_distribution(run, method)
            cells.append(f"{method.upper()} {f.median_position_m * 1e6:.2f} / {f.p90_position_m * 1e6:.2f} "
                         f"({f.converged_trials})")
        print(f"  {name:40s} " + "   ".join(cells))
        jax.clear_caches()


if __name__ == "__main__":
    main()
