"""What a cheap instrument buys (issue 27, item 5): a ballbar campaign on the hexapod and a
height-probe campaign on the 3-PRS, each against a 6-DOF pose campaign at the same poses, over
the same T simulated machines (errors 0.1 mm / 1 mrad on every parameter, each instrument's
own noise), calibrated by TSVD (GCV) and LS on each instrument's base set, and judged by the
tool's max position and tilt errors over the output range, in the base frame and after the
best rigid alignment (what a part set-up removes; an instrument that cannot see the base
frame can only be judged so).

    python docs/examples/instrument_campaigns.py [--trials 50]

Prints one Markdown table (medians and 90th percentiles over the trials; only trials whose
identification converged; "n/a" where none did).
"""

import argparse

import jax
import numpy as np

import jaxcal
from jaxcal import design
from jaxcal.measurements import Ballbar, Points


def campaigns():
    hexapod, three_prs = jaxcal.Hexapod(), jaxcal.ThreePRS()
    return [
        ("hexapod", hexapod, 60, [
            ("6-DOF pose (5 um, 20 urad)", jaxcal.Measurement(dof=6, tool_point=hexapod.measurement_point)),
            ("ballbar, one set-up (1 um)", Ballbar((0.05, 0.0, 0.3), hexapod.measurement_point)),
        ]),
        ("3prs", three_prs, 40, [
            ("6-DOF pose (5 um, 20 urad)", jaxcal.Measurement(dof=6, tool_point=three_prs.measurement_point)),
            ("height probe (1 um)", Points(three_prs.measurement_point, coordinates=("z",), std=1e-6)),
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
    print("| model | poses | instrument | identified | method | max position error, m (median / p90) "
          "| aligned | max tilt error, rad | aligned | converged |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, robot, n_poses, instruments in campaigns():
        tasks = jaxcal.sample_tasks(robot, jax.random.PRNGKey(1), n_poses)
        for label, instrument in instruments:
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
                print(f"| {name} | {n_poses} | {label} | {problem.n_identified} | {title} | "
                      + " | ".join(cells) + f" | {int(ok.sum())}/{args.trials} |", flush=True)


if __name__ == "__main__":
    main()
