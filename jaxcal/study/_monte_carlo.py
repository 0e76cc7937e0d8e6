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

from .._calibration import _linearised_choice, make_solver, resolve_base
from .._evaluation import output_errors
from .._identification import identify
from .._measurement import Measurement
from .._simulation import perturb_parameters, simulate_measurements
from .._solvers import TruncatedSVD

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
def _identify_all(manipulator, measurement, base, max_iterations, data, solvers):
    return jax.vmap(
        lambda d, s: identify(manipulator, measurement, d, s, base, max_iterations=max_iterations)
    )(data, solvers)


@eqx.filter_jit
def _gcv_values(manipulator, measurement, method, base, grid, data, references):
    def one(d, reference):
        choice = _linearised_choice(manipulator, measurement, d, method, grid, base, reference)
        return grid[choice["gcv"]]

    return jax.vmap(one)(data, references)


@eqx.filter_jit
def _max_errors(manipulator, targets, params, true):
    def one(p, t):
        errors = output_errors(manipulator, p, t, targets)
        return errors.position_error.max(), errors.orientation_error.max()

    return jax.vmap(one)(params, true)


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
    pilot_rank = len(resolve_base(manipulator, measurement, "measured"))
    keys = jax.random.split(key, trials)
    keys = _pad(keys)
    count = keys.shape[0]
    settings_tuple = (settings.n_poses, settings.length_error, settings.angle_error)
    true, data, ok = _on_devices(_simulate, (manipulator, measurement, settings_tuple), (keys,))
    nominal = manipulator.nominal_parameters()
    stacked_nominal = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (count, *a.shape)), nominal)
    before, _ = _on_devices(_max_errors, (manipulator, targets), (stacked_nominal, true))
    out = {"before": before, "simulation_ok": ok}
    tsvd = lambda k: TruncatedSVD(jnp.full(count, k) if jnp.ndim(k) == 0 else k)  # noqa: E731
    iterations = settings.max_iterations
    pilot = _on_devices(_identify_all, (manipulator, measurement, base, iterations), (data, tsvd(pilot_rank)))
    references = jax.tree_util.tree_map(
        lambda a, b: jnp.where(pilot.diverged.reshape((-1,) + (1,) * (a.ndim - 1)), a, b),
        stacked_nominal, pilot.params,
    )
    grids = {"re": jnp.logspace(-14.0, 2.0, settings.ridge_grid_size), "tsvd": jnp.arange(1, len(base) + 1)}
    for method in methods:
        if method == "ls":
            solvers = make_solver("ls")
        else:
            values = _on_devices(
                _gcv_values, (manipulator, measurement, method, base, grids[method]), (data, references)
            )
            solvers = make_solver(method, values)
        result = _on_devices(_identify_all, (manipulator, measurement, base, iterations), (data, solvers))
        position, orientation = _on_devices(_max_errors, (manipulator, targets), (result.params, true))
        out[method] = jnp.where(result.diverged, jnp.inf, position)
        out[f"{method}_orientation"] = jnp.where(result.diverged, jnp.inf, orientation)
        out[f"{method}_converged"] = result.converged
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
