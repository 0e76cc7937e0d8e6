"""The error predicted for the estimator a user runs (:func:`jaxcal.design.estimator_error`)
against calibrations: an exchange plan and a random plan of N poses, each calibrated over the
same 50 simulated machines (:func:`jaxcal.design.validate_plan`: LS on the measured base set,
TSVD with GCV on the complete model's).

    python docs/examples/estimator_prediction.py MODEL DOF N     (e.g. 3prs 6 20)

Prints, per plan and method, the predicted median and p90 of the max position error over the
targets (um) against the Monte Carlo's, the tilt's medians (urad), the expected-GCV rank
against the ranks GCV chose, and the least-squares noise floor of jaxcal.design.predicted_error.
"""

import sys

import jax
import numpy as np

import jaxcal
from jaxcal import design


def main(argv=None):
    model, dof, n = (argv or sys.argv[1:])[:3]
    dof, n = int(dof), int(n)
    jaxcal.internal.limit_threads()  # jaxlib 0.10's deadlock; a no-op elsewhere
    jaxcal.configure()
    robot = jaxcal.get_model(model)
    problem = design.design_problem(robot, dof=dof)
    plans = {"exchange": design.exchange_plan(problem, n, "d").tasks,
             "random": np.asarray(jaxcal.sample_tasks(robot, jax.random.PRNGKey(5), n))}
    for name, tasks in plans.items():
        prediction = {m: design.estimator_error(problem, tasks, m, key=jax.random.PRNGKey(1)) for m in ("ls", "tsvd")}
        run = design.validate_plan(problem, tasks, jax.random.PRNGKey(2), 50)
        print(f"{model} {dof}-DOF, {name} plan of {n}: expected-GCV rank {prediction['tsvd'].parameter}, GCV chose "
              f"median {np.median(run.truncation_rank):g} (10-90 %: {np.percentile(run.truncation_rank, [10, 90])})")
        for method in ("ls", "tsvd"):
            f, p = design.error_distribution(run, method), prediction[method]
            print(f"  {method}: predicted {p.median_max_position * 1e6:.2f} / {p.p90_max_position * 1e6:.2f} um, "
                  f"calibrated {f.median_position_m * 1e6:.2f} / {f.p90_position_m * 1e6:.2f} um "
                  f"({f.converged_trials} of 50 converged); tilt {p.median_max_tilt * 1e6:.1f} against "
                  f"{f.median_tilt_rad * 1e6:.1f} urad")
        print(f"  least-squares noise floor: {float(design.predicted_error(problem, tasks).max_position) * 1e6:.2f} um")
        jax.clear_caches()


if __name__ == "__main__":
    main()
