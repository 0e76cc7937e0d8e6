"""Exact data recover everything an instrument sees (issue 27, item 5), for every built-in model
and every instrument of the table of ranks of docs/measurements.md.

For each pair: a machine with errors on every parameter (0.1 mm, 1 mrad; seed 3), exact
readings (std 1e-9 m, so that the second stage keeps every direction a generic geometry shows)
at 80 random poses (for a contact, the nearest poses where the machine touches), LS on the
instrument's base set (TSVD where LS does not converge: it is then named), and the calibrated
model's readings at 40 poses it never saw, against the truth's.

    python docs/examples/instrument_recovery.py [--ranks]

Prints one Markdown table: the largest reading error (m or rad) of the nominal and of the
calibrated model at the unseen poses. A pair whose machine makes its contact at no pose
(or only at isolated ones) says so instead. ``--ranks`` prints the table of ranks of
docs/measurements.md instead: each pair's base set at the nominal geometry and at a generic one
(:func:`jaxcal.internal.base_parameter_indices`, :func:`jaxcal.internal.generic_base_indices`; 50 random poses,
seed 0), and its parameter count.
"""

import argparse

import jax
import jax.numpy as jnp
import numpy as np

import jaxcal
from jaxcal.measurements import Ballbar, FixedPoint, Plane, Points

#: The ballbar's base pivot of each model, m (the table of ranks of docs/measurements.md).
BASE_PIVOTS = {"3prs": (0.05, 0.0, -0.6), "ru-pus-prs": (0.3, 0.0, 1.0), "hexapod": (0.05, 0.0, 0.3)}


def _rotation(angles):
    return np.asarray(jaxcal.internal.rotation_from_angles(jnp.asarray(angles)))


def _centre(robot):
    """Where the measurement point is at the middle of the output range, base frame (m)."""
    params = robot.nominal_parameters()
    pose = np.asarray(robot.platform_pose(robot.home_configuration(), params))
    return pose[:3] + _rotation(pose[3:]) @ np.asarray(robot.measurement_point)


def instruments(robot):
    """``[(label, instrument)]`` of the table of docs/measurements.md, with exact readings (1e-9)."""
    m = np.asarray([float(v) for v in robot.measurement_point])
    reflectors = (tuple(m), tuple(m + (0.1, 0.0, 0.0)), tuple(m + (0.0, 0.1, 0.0)))
    b = np.asarray(BASE_PIVOTS[robot.name])
    setups = tuple(tuple(b + d) for d in ((0.0, 0.0, 0.0), (0.2, 0.0, 0.0), (0.0, 0.2, 0.0)))
    c = _centre(robot)
    offset = float((c[0] + c[2]) / np.sqrt(2.0))
    exact = 1e-9
    return [
        ("6-DOF pose", jaxcal.Measurement(dof=6, position_std=exact, orientation_std=exact, tool_point=tuple(m))),
        ("three reflectors, known", Points(reflectors, std=exact)),
        ("three reflectors, unknown", Points(reflectors, std=exact, unknown=True)),
        ("one point, known", Points(tuple(m), std=exact)),
        ("one point, unknown", Points(tuple(m), std=exact, unknown=True)),
        ("point x, y", Points(tuple(m), coordinates=("x", "y"), std=exact)),
        ("point z (probe)", Points(tuple(m), coordinates=("z",), std=exact)),
        ("ballbar, one set-up", Ballbar(tuple(b), tuple(m), std=exact)),
        ("ballbar, three set-ups", Ballbar(setups, tuple(m), std=exact)),
        ("ballbar, three set-ups, a second platform pivot",
         Ballbar(setups, (tuple(m), tuple(m), tuple(m + (0.1, 0.0, 0.0))), std=exact)),
        ("plane, tilt and offset unknown", Plane((1.0, 0.0, 1.0), offset, tuple(m), std=exact)),
        ("plane, point unknown too",
         Plane((1.0, 0.0, 1.0), offset, tuple(m), std=exact, unknown=("tilt", "offset", "platform_point"))),
        ("fixed point, both unknown", FixedPoint(tuple(m), tuple(c), std=exact)),
    ]


def recover(robot, instrument):
    """The table's row of one pair: ``(identified, method, before, after, converged)``, or a
    reason where no campaign can be simulated."""
    model = jaxcal.Instrumented(robot, instrument) if instrument.nominal_parameters() is not None else robot
    nominal = model.nominal_parameters()
    true = jaxcal.perturb_parameters(nominal, jax.random.PRNGKey(3))
    data, ok = jaxcal.simulate_measurements(model, true, instrument, jax.random.PRNGKey(4), 80, noise=False)
    unseen, ok_unseen = jaxcal.simulate_measurements(model, true, instrument, jax.random.PRNGKey(5), 40, noise=False)
    if not (bool(ok) and bool(ok_unseen)):
        return "the real machine makes the contact from too few of the drawn poses"
    try:
        problem = jaxcal.CalibrationProblem(model, instrument, data, identified="measured")
    except jaxcal.JaxcalInputError as error:
        return str(error).split(":")[0]
    for method in ("ls", "tsvd"):
        result = jaxcal.calibrate(problem, method=method)
        if bool(result.identification.converged):
            break
    before, _ = jaxcal.predict_measurements(model, nominal, unseen.actuators, instrument)
    after, _ = jaxcal.predict_measurements(model, result.params, unseen.actuators, instrument)
    return (result.problem.n_identified, method.upper(), float(jnp.max(jnp.abs(before - unseen.measured))),
            float(jnp.max(jnp.abs(after - unseen.measured))), bool(result.identification.converged))


def ranks(robot, instrument) -> str:
    """``"nominal (generic)"`` base-set sizes of one pair, or why there is none."""
    model = jaxcal.Instrumented(robot, instrument) if instrument.nominal_parameters() is not None else robot
    try:
        nominal = jaxcal.internal.base_parameter_indices(model, instrument)
    except jaxcal.JaxcalInputError:
        return "none"
    try:
        generic = len(jaxcal.internal.generic_base_indices(model, instrument, nominal))
    except jaxcal.JaxcalInputError:
        generic = "none"
    return f"{len(nominal)}" + ("" if generic == len(nominal) else f" ({generic})")


def print_ranks():
    robots = (jaxcal.ThreePRS(), jaxcal.SolarTracker(), jaxcal.Hexapod())
    print("| instrument | " + " | ".join(f"{r.name} (parameters)" for r in robots) + " |")
    print("|---|---|---|---|")
    for k, (label, _) in enumerate(instruments(robots[0])):
        cells = []
        for robot in robots:
            instrument = instruments(robot)[k][1]
            model = jaxcal.Instrumented(robot, instrument) if instrument.nominal_parameters() is not None else robot
            cells.append(f"{ranks(robot, instrument)} of {len(jaxcal.parameter_names(model.nominal_parameters()))}")
        print(f"| {label} | " + " | ".join(cells) + " |", flush=True)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ranks", action="store_true", help="the table of ranks instead")
    args = parser.parse_args(argv)
    jaxcal.internal.limit_threads()  # jaxlib 0.10's deadlock; a no-op elsewhere
    jaxcal.configure()
    if args.ranks:
        return print_ranks()
    print("| model | instrument | identified | method | max reading error, nominal | calibrated | converged |")
    print("|---|---|---|---|---|---|---|")
    for robot in (jaxcal.ThreePRS(), jaxcal.SolarTracker(), jaxcal.Hexapod()):
        for label, instrument in instruments(robot):
            try:
                row = recover(robot, instrument)
            except jaxcal.JaxcalInputError as error:
                row = str(error).split(": no contact")[0]
            jax.clear_caches()  # a long run's compiled programs would exhaust the memory maps
            if isinstance(row, str):
                print(f"| {robot.name} | {label} | {row} | | | | |", flush=True)
                continue
            n, method, before, after, converged = row
            print(f"| {robot.name} | {label} | {n} | {method} | {before:.1e} | {after:.1e} | {converged} |", flush=True)


if __name__ == "__main__":
    main()
