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

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import SingleDeviceSharding

from .._calibration.batch import concatenate_problems, identify_batch, problem_batch, repeat_problem
from .._evaluation.output_errors import OutputErrorStatistics, output_error_statistics
from .._identification.identifiability import resolve_identified, resolve_second_stage
from .._calibration.identify import status_names
from .._kinematics.manipulator import nominal_parameters_of
from .._calibration.methods import METHODS, default_grid, make_solver
from .._calibration.parameter_choice import rule_curves
from .._calibration.solvers import LeastSquares, TruncatedSVD, stack_solvers
from .._calibration.stages import second_stage_batch
from ._cases import realisation, study_measurement
from .._core.programs import program
from .._core.sizes import check_memory, jacobian_bytes, kinematics_bytes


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
    size = next(a for a in jax.tree_util.tree_leaves(batched) if eqx.is_array(a)).shape[0] // len(devices)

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
    dynamic, static = zip(*(eqx.partition(block, eqx.is_array) for block in blocks))
    joined = jax.tree_util.tree_map(
        lambda *parts: jnp.concatenate([jax.device_put(p, devices[0]) for p in parts]), *dynamic)
    return eqx.combine(joined, static[0])


@program
def _simulate(manipulator, measurement, settings, keys):
    return jax.vmap(lambda key: realisation(manipulator, measurement, settings, key))(keys)


def _problems_stage(manipulator, measurement, identified, second, iterations, data):
    problems = problem_batch(manipulator, measurement, data, identified, second_stage=second)
    return second_stage_batch(problems, max_iterations=iterations).problem


@program
def _gcv_values(grids, problems, pilots):
    def one(problem, pilot):
        return {m: grid[rule_curves(pilot, m, grid, problem.n_rows).gcv] for m, grid in grids.items()}

    return eqx.filter_vmap(one)(problems, pilots)


def _identify_stage(iterations, chunk_size, problems, solvers):
    return identify_batch(problems, solvers, max_iterations=iterations, chunk_size=chunk_size)


def _statistics_stage(manipulator, targets, params, true):
    return output_error_statistics(manipulator, params, true, targets, true_batched=True)


class MonteCarloSamples(eqx.Module):
    """Per-trial results of :func:`monte_carlo` (leading axis T on every array).

    **Fields:** `before` (the nominal model's :class:`jaxcal.OutputErrorStatistics`);
    `errors`, `status`, `iterations`, `parameter` (``{method: ...}``: statistics, status names,
    update counts, and the GCV choice of mu or k; NaN for LS); `simulation_ok` (every pose of
    the simulated machine was reached).
    """

    before: OutputErrorStatistics
    errors: dict
    status: dict
    iterations: dict
    parameter: dict
    simulation_ok: np.ndarray

    @property
    def methods(self) -> tuple:
        return tuple(self.errors)

    def converged(self, method: str) -> np.ndarray:
        return self.status[method] == "converged"

    def has_result(self, method: str) -> np.ndarray:
        """(T,) bool: the identification converged and its model reached every target, so
        that its errors are a result (statistics over the targets reached would not be)."""
        return self.converged(method) & (np.asarray(self.errors[method].n_failed) == 0)


def check_monte_carlo_size(manipulator, dof: int, settings, trials: int, n_targets: int, n_methods: int = 3) -> None:
    """Refuse (:class:`jaxcal.JaxcalInputError`, one line) a Monte Carlo that would not fit:
    every realisation at once, its Jacobians (the identification's and its copy in the
    sweeps) and the kinematics at the ``n_targets`` targets before and after each method."""
    n_identified = len(resolve_identified(manipulator, study_measurement(manipulator, dof, settings), "complete"))
    per_trial = (2 * jacobian_bytes(manipulator, settings.n_poses, dof, n_identified)
                 + (n_methods + 1) * kinematics_bytes(manipulator, n_targets))
    check_memory(trials * per_trial, f"a Monte Carlo of {trials} realisations of {manipulator.name} ({dof}-DOF, "
                 f"{settings.n_poses} poses)", "fewer trials (--trials) or poses (StudySettings.n_poses)")


def monte_carlo(manipulator, dof: int, settings, keys, targets, methods=tuple(METHODS)) -> MonteCarloSamples:
    """Output errors over the realisations ``keys`` (T, 2) of errors and noise (see
    :func:`realisation`), for each of ``methods`` and before calibration (see the module
    docstring)."""
    measurement = study_measurement(manipulator, dof, settings)
    trials = int(keys.shape[0])
    identified = resolve_identified(manipulator, measurement, "complete")
    check_monte_carlo_size(manipulator, dof, settings, trials, int(np.shape(targets)[0]), len(methods))
    second = resolve_second_stage(manipulator, measurement, "complete")
    keys = _pad(keys)
    count = keys.shape[0]
    true, data, ok = _on_devices(_simulate, (manipulator, measurement, settings), (keys,))
    problems = _on_devices(
        _problems_stage, (manipulator, measurement, identified, second, settings.max_iterations), (data,)
    )
    n_identified = len(second or identified)
    pilot_solvers = stack_solvers([TruncatedSVD(problems.numerical_rank())])
    pilot = _on_devices(_identify_stage, (settings.max_iterations, settings.chunk_size), (problems, pilot_solvers))
    grids = {m: default_grid(m, n_identified, settings.ridge_grid_size) for m in methods if m != "ls"}
    values = _on_devices(_gcv_values, (grids,), (problems, pilot)) if grids else {}
    # Every method's identification of every trial in one batch (method-major).
    solvers = stack_solvers(
        [stack_solvers([LeastSquares()] * count) if m == "ls" else make_solver(m, values[m]) for m in methods]
    )
    result = _on_devices(_identify_stage, (settings.max_iterations, settings.chunk_size), (concatenate_problems([problems] * len(methods)), solvers))
    params = concatenate_problems([repeat_problem(nominal_parameters_of(manipulator), count), result.params])
    statistics = jax.device_get(
        _on_devices(_statistics_stage, (manipulator, targets), (params, concatenate_problems([true] * (len(methods) + 1))))
    )

    def block(tree, i):
        return jax.tree_util.tree_map(lambda a: np.asarray(a)[i * count : i * count + trials], tree)

    names = status_names(result.status)
    iterations = np.asarray(result.iterations)
    return MonteCarloSamples(
        before=block(statistics, 0),
        errors={m: block(statistics, i + 1) for i, m in enumerate(methods)},
        status={m: names[i * count : i * count + trials] for i, m in enumerate(methods)},
        iterations={m: iterations[i * count : i * count + trials] for i, m in enumerate(methods)},
        parameter={
            m: (np.full(trials, np.nan) if m == "ls" else np.asarray(values[m])[:trials]) for m in methods
        },
        simulation_ok=np.asarray(ok)[:trials],
    )


class MethodSummary(NamedTuple):
    """Distributions over the trials that converged with every target reached: the maximum
    position error (m) and the
    maximum tilt error (rad), median and 90th percentile; None where no trial converged (a
    count, not a statistic). ``name``: the method, or ``"before"`` for the nominal model;
    ``failed_trials``: the trials whose errors are no result."""

    name: str
    median_m: object
    p90_m: object
    median_tilt_rad: object
    p90_tilt_rad: object
    converged_trials: int
    failed_trials: int


def _median_p90(values):
    if not values.size:
        return None, None
    return float(np.median(values)), float(np.percentile(values, 90))


def summarise(samples: MonteCarloSamples) -> tuple:
    """A :class:`MethodSummary` before calibration and for each method: medians and 90th
    percentiles over the trials that converged, never over failed ones."""
    summary = []
    everything = np.ones(samples.simulation_ok.shape, bool)
    for name, errors, ok in [("before", samples.before, everything)] + [
        (m, samples.errors[m], samples.has_result(m)) for m in samples.methods
    ]:
        position = np.asarray(errors.max_position_error)
        tilt = np.asarray(errors.max_tilt_error)
        good = ok & samples.simulation_ok & np.isfinite(position) & np.isfinite(tilt)
        summary.append(MethodSummary(
            name, *_median_p90(position[good]), *_median_p90(tilt[good]), int(good.sum()), int((~good).sum()),
        ))
    return tuple(summary)
