"""Monte Carlo over error and noise realisations, vmapped over the trials (and sharded).

Each trial draws a new real machine and new measurements, identifies it by LS, and by RE and
TSVD with the parameter chosen by GCV (on the problem linearised at a pilot TSVD
identification at the structural rank, as :func:`jaxcal.choose_parameter` does), and evaluates
the output errors. Each stage is one compiled call vmapped over all trials, so the compiled
programs are those of a single identification. Where several devices are present the trial
axis is sharded over them (padded to a multiple of the device count): each device gets one
contiguous block of trials, placed with ``jax.sharding.SingleDeviceSharding``, and runs the
vmapped stage on it; JAX dispatches the blocks asynchronously, so the devices work at the same
time, and trials being independent, they never communicate. (An SPMD program over a
``jax.sharding.Mesh``, by ``jit`` or ``shard_map``, was tried first: on the CPU backend with
several host devices, the SVDs inside the identification's ``while_loop`` then deadlocked.)
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import SingleDeviceSharding

from .._calibration import (
    default_grid,
    identify_batch,
    make_solver,
    measured_rows,
    pilot_rank,
    resolve_base,
    rule_choices,
)
from .._evaluation import output_error_statistics
from .._measurement import Measurement
from .._simulation import perturb_parameters, simulate_measurements
from .._solvers import LeastSquares, TruncatedSVD, stack_solvers

METHODS = ("ls", "re", "tsvd")


def _pad(keys):
    """Keys padded to a multiple of the device count (the padding trials are dropped later)."""
    devices = jax.device_count()
    padded = -(-keys.shape[0] // devices) * devices
    return jnp.concatenate([keys, jnp.repeat(keys[-1:], padded - keys.shape[0], axis=0)])


def _on_devices(stage, shared: tuple, batched: tuple):
    """``stage(*shared, *batched)``: a compiled function batched over the leading axis of the
    arrays in ``batched``, run with that axis split into one block per device (see the module
    docstring). Arrays in ``shared`` go whole to every device."""
    devices = jax.devices()
    if len(devices) == 1:
        return stage(*shared, *batched)
    size = jax.tree_util.tree_leaves(batched)[0].shape[0] // len(devices)

    def to(device, tree, part=None):
        def place(a):
            if not eqx.is_array(a):
                return a
            return jax.device_put(a if part is None else a[part], SingleDeviceSharding(device))

        return jax.tree_util.tree_map(place, tree)

    blocks = [
        stage(*to(device, shared), *to(device, batched, slice(i * size, (i + 1) * size)))
        for i, device in enumerate(devices)
    ]
    return jax.tree_util.tree_map(
        lambda *parts: jnp.concatenate([jax.device_put(p, devices[0]) for p in parts]), *blocks)


@eqx.filter_jit
def _simulate(manipulator, measurement, settings_tuple, keys):
    n_poses, length_error, angle_error = settings_tuple

    def one(key):
        error_key, data_key = jax.random.split(key)
        true = perturb_parameters(manipulator.nominal_parameters(), error_key, length_error, angle_error)
        data, ok = simulate_measurements(manipulator, true, measurement, data_key, n_poses)
        return true, data, ok

    return jax.vmap(one)(keys)


@eqx.filter_jit
def _gcv_values(measurement, grids, data, pilots):
    def one(d, pilot):
        curves = rule_choices(pilot, grids, measured_rows(measurement, d))
        return {method: grid[curves[method]["gcv"]] for method, grid in grids.items()}

    return jax.vmap(one)(data, pilots)


def _identify_stage(manipulator, measurement, base, iterations, data, solvers):
    return identify_batch(manipulator, measurement, data, solvers, base, max_iterations=iterations)


def _statistics_stage(manipulator, targets, params, true):
    return output_error_statistics(manipulator, params, true, targets)


def _tile(tree, count: int):
    return jax.tree_util.tree_map(lambda a: jnp.concatenate([a] * count), tree)


def monte_carlo(manipulator, dof: int, settings, trials: int, key, targets, methods=METHODS) -> dict:
    """Output errors over ``trials`` realisations: ``{name: (trials,) array}`` (m, rad), for
    each of ``methods`` (``"ls"``, ``"re"``, ``"tsvd"``) and before calibration."""
    measurement = Measurement(
        dof=dof,
        position_std=settings.position_std,
        orientation_std=settings.orientation_std,
        tool_point=manipulator.measurement_point,
    )
    base = resolve_base(manipulator, measurement, "complete")
    keys = _pad(jax.random.split(key, trials))
    count = keys.shape[0]
    settings_tuple = (settings.n_poses, settings.length_error, settings.angle_error)
    true, data, ok = _on_devices(_simulate, (manipulator, measurement, settings_tuple), (keys,))
    identify_args = (manipulator, measurement, base, settings.max_iterations)
    pilot_solvers = stack_solvers([TruncatedSVD(jnp.full(count, pilot_rank(manipulator, measurement, base)))])
    pilot = _on_devices(_identify_stage, identify_args, (data, pilot_solvers))
    grids = {m: default_grid(m, len(base), settings.ridge_grid_size) for m in methods if m != "ls"}
    values = _on_devices(_gcv_values, (measurement, grids), (data, pilot)) if grids else {}
    # Every method's identification of every trial in one batch (method-major).
    solvers = stack_solvers(
        [stack_solvers([LeastSquares()] * count) if m == "ls" else make_solver(m, values[m]) for m in methods]
    )
    result = _on_devices(_identify_stage, identify_args, (_tile(data, len(methods)), solvers))
    nominal = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (count, *a.shape)), manipulator.nominal_parameters())
    params = jax.tree_util.tree_map(lambda n, p: jnp.concatenate([n, p]), nominal, result.params)
    statistics = _on_devices(_statistics_stage, (manipulator, targets), (params, _tile(true, len(methods) + 1)))
    position, orientation = statistics["max_position_error_m"], statistics["max_orientation_error_rad"]
    out = {"before": position[:count], "simulation_ok": ok}
    for i, method in enumerate(methods):
        block = slice((i + 1) * count, (i + 2) * count)
        diverged = result.diverged[i * count : (i + 1) * count]
        out[method] = jnp.where(diverged, jnp.inf, position[block])
        out[f"{method}_orientation"] = jnp.where(diverged, jnp.inf, orientation[block])
        out[f"{method}_converged"] = result.converged[i * count : (i + 1) * count]
    return {name: np.asarray(value)[:trials] for name, value in out.items()}


def summarise(samples: dict) -> dict:
    """Median and 90th percentile of the maximum position error, per method (m)."""
    summary = {}
    for name in ("before", *(m for m in METHODS if m in samples)):
        values = samples[name]
        finite = values[np.isfinite(values)]
        summary[name] = {
            "median_m": float(np.median(values)),
            "p90_m": float(np.percentile(values, 90)),
            "failed_trials": int(values.size - finite.size),
        }
    return summary
