"""``python -m benchmarks.sizes``: the memory per pose that :mod:`jaxcal._core.sizes` plans with,
measured by XLA's memory analysis (arguments + outputs + temporaries of the compiled program).

For each built-in model, the kinematics of ``jaxcal evaluate`` (:func:`jaxcal.output_errors`),
of ``jaxcal simulate`` (:func:`jaxcal.simulate_measurements`, 6-DOF) and the identification
Jacobian (6-DOF, every parameter) are compiled at 1000 and 4000 poses; the slope between the
two is the bytes per pose. Prints a Markdown table beside the estimates jaxcal uses (which must
be larger). Exit status 0, 1 where an estimate is below a measurement.
"""

import sys

import jax
import jax.numpy as jnp
import numpy as np

import jaxcal
from jaxcal._core.sizes import jacobian_bytes, kinematics_bytes

SIZES = (1000, 4000)


def _bytes(fn, *args) -> int:
    analysis = jax.jit(fn).lower(*args).compile().memory_analysis()
    return analysis.argument_size_in_bytes + analysis.output_size_in_bytes + analysis.temp_size_in_bytes


def per_pose(name: str) -> dict:
    """Measured bytes per pose of the three computations of model ``name``."""
    robot = jaxcal.get_model(name)
    params = robot.nominal_parameters()
    measurement = jaxcal.Measurement(dof=6, tool_point=robot.measurement_point)
    middle = jnp.asarray([np.mean(s) for s in robot.stroke])
    totals = []
    for n in SIZES:
        targets = jnp.tile(jaxcal.task_grid(robot, 2)[:1], (n, 1))
        commands = jnp.tile(middle, (n, 1))
        totals.append((
            _bytes(lambda t: jaxcal.output_errors(robot, params, params, t), targets),
            _bytes(lambda k: jaxcal.simulate_measurements(robot, params, measurement, k, n), jax.random.PRNGKey(0)),
            _bytes(lambda q: jaxcal.identification_jacobian(robot, params, q, measurement).jacobian, commands),
        ))
    slopes = (np.asarray(totals[1]) - np.asarray(totals[0])) / (SIZES[1] - SIZES[0])
    n_params = int(jaxcal.internal.flatten_parameters(params)[0].shape[0])
    return {"evaluate": slopes[0], "simulate": slopes[1], "jacobian": slopes[2],
            "estimate_kinematics": kinematics_bytes(robot, 1), "estimate_jacobian": jacobian_bytes(robot, 1, 6, n_params)}


def main() -> int:
    jaxcal.configure()
    print("| model | evaluate | simulate | estimate | Jacobian | estimate |\n|---|---|---|---|---|---|")
    ok = True
    for name in ("3prs", "ru-pus-prs", "hexapod"):
        row = per_pose(name)
        print(f"| {name} | {row['evaluate']:.0f} | {row['simulate']:.0f} | {row['estimate_kinematics']:.0f} | "
              f"{row['jacobian']:.0f} | {row['estimate_jacobian']:.0f} |")
        ok &= max(row["evaluate"], row["simulate"]) < row["estimate_kinematics"] and row["jacobian"] < row["estimate_jacobian"]
    print("bytes per pose, XLA's memory analysis; estimate: jaxcal._core.sizes")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
