"""What a cheap instrument buys (issue 27, item 5): ballbar campaigns on the hexapod (one
set-up; three set-ups, the base cup moved) and a height-probe campaign on the 3-PRS, each
against 6-DOF pose campaigns at the same poses and with as many readings, over the same T
simulated machines (errors 0.1 mm / 1 mrad on every parameter, each instrument's own noise),
calibrated by TSVD (GCV) and LS on each instrument's base set, and judged by the tool's max
position and tilt errors over the output range, in the base frame and after the best rigid
alignment (what a part set-up removes; an instrument that cannot see the base frame can only
be judged so).

    python docs/examples/instrument_campaigns.py [--trials 50]

Prints one Markdown table (medians and 90th percentiles over the trials; only trials whose
identification converged; "n/a" where none did). The poses of a campaign are the first N of
one random draw per model.
"""

import argparse

import jax
import numpy as np

import jaxcal
from jaxcal import design
from jaxcal.measurements import Ballbar, Points


def campaigns():
    """``(model name, manipulator, [(label, instrument, poses)])``."""
    hexapod, three_prs = jaxcal.Hexapod(), jaxcal.ThreePRS()
    pose_h = jaxcal.Measurement(dof=6, tool_point=hexapod.measurement_point)
    pose_p = jaxcal.Measurement(dof=6, tool_point=three_prs.measurement_point)
    base = np.array([0.05, 0.0, 0.3])
    three = tuple(tuple(base + d) for d in ((0.0, 0.0, 0.0), (0.2, 0.0, 0.0), (0.0, 0.2, 0.0)))
    return [
        ("hexapod", hexapod, [
            ("6-DOF pose (5 um, 20 urad)", pose_h, 60),
            ("6-DOF pose, as many readings as one set-up", pose_h, 10),
            ("6-DOF pose, as many readings as three set-ups", pose_h, 30),
            ("ballbar, one set-up (1 um)", Ballbar(tuple(base), hexapod.measurement_point), 60),
            ("ballbar, three set-ups (1 um)", Ballbar(three, hexapod.measurement_point), 60),
        ]),
        ("3prs", three_prs, [
            ("6-DOF pose (5 um, 20 urad)", pose_p, 40),
            ("6-DOF pose, as many readings as the probe", pose_p, 7),
            ("height probe (1 um)", Points(three_prs.measurement_point, coordinates=("z",), std=1e-6), 40),
        ]),
    ]


def _figure(values):
    values = np.asarray(values)
    return "n/a" if values.size == 0 else f"{np.median(values):.1e} / {np.percentile(values, 90):.1e}"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=50)
    args = parser.parse_args(argv)
    jaxcal.configure()
    print("| model | poses (readings) | instrument | identified | method | max position error, m (median / p90) "
          "| aligned | max tilt error, rad | aligned | converged |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, robot, instruments in campaigns():
        drawn = jaxcal.sample_tasks(robot, jax.random.PRNGKey(1), max(n for *_, n in instruments))
        for label, instrument, n_poses in instruments:
            tasks = drawn[:n_poses]
            model = jaxcal.Instrumented(robot, instrument) if instrument.nominal_parameters() is not None else robot
            problem = design.design_problem(model, measurement=instrument)
            runs = {
                align: design.validate_plan(problem, tasks, jax.random.PRNGKey(0), trials=args.trials,
                                            settings=design.ValidationSettings(align=align))
                for align in (False, True)
            }
            for method, status in (("before", None), ("least_squares", "least_squares_status"), ("tsvd", "tsvd_status")):
                ok = np.ones(args.trials, bool) if status is None else np.asarray(getattr(runs[False], status)) == "converged"
                cells = []
                for field in ("max_position_error", "max_tilt_error"):
                    for align in (False, True):
                        cells.append(_figure(np.asarray(getattr(getattr(runs[align], method), field))[ok]))
                title = {"before": "nominal", "least_squares": "LS", "tsvd": "TSVD"}[method]
                readings = n_poses * instrument.dof
                print(f"| {name} | {n_poses} ({readings}) | {label} | {problem.n_identified} | {title} | "
                      + " | ".join(cells) + f" | {int(ok.sum())}/{args.trials} |", flush=True)


if __name__ == "__main__":
    main()
