"""Proof by calibration: a Monte Carlo that calibrates with a plan and measures the result.

For each of T trials: a "real" machine (the nominal one plus Gaussian errors on every complete
parameter, :func:`jaxcal.perturb_parameters`), measured at the plan's poses (the actuator
commands of the nominal inverse kinematics; the real machine's forward kinematics; Gaussian
noise of the measurement's std), calibrated, and evaluated over the targets of the output
range (:func:`jaxcal.output_error_statistics`: the model's commands driving the real machine).
The same T machines and noise draws serve every plan validated with the same key (common
random numbers), so that plans are compared on the same machines.

Calibration, as in the study's batched pipeline (:mod:`jaxcal.study`), each stage one
compiled call vmapped over the trials:

- TSVD on the complete model's 6-DOF base set (jaxcal's default), its rank chosen by GCV on
  the problem linearised at a pilot TSVD identification at the structural rank
  (:func:`jaxcal.internal.rule_curves`), then identified;
- LS on the base set of the measurement used (under 5-DOF one parameter fewer than TSVD's
  set: least squares on the complete set is rank deficient there and fails, as the reference
  study found; on the measured base set it is the estimator the predicted error describes).

A plan of fewer poses than the batch's width is padded with zero-weight rows (the data keep
their shapes, so random plans of several sizes run through the same compiled programs).
"""

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._calibration.batch import identify_batch, problem_batch
from .._measurement.data import CalibrationData
from .._core.errors import JaxcalInputError
from .._evaluation.output_errors import OutputErrorStatistics, output_error_statistics
from .._identification.identifiability import resolve_identified
from .._calibration.identify import status_names
from .._measurement.prediction import predict_measurements
from .._kinematics.kinematics import check_batch_shape, inverse_kinematics
from .._kinematics.manipulator import nominal_parameters_of
from .._measurement.measurement import Measurement
from .._calibration.methods import DEFAULT_MAX_ITERATIONS, default_grid
from .._calibration.parameter_choice import rule_curves
from .._calibration.stages import second_stage_batch
from .._measurement.simulation import ANGLE_ERROR, LENGTH_ERROR, perturb_parameters
from .._calibration.solvers import LeastSquares, TruncatedSVD, stack_solvers
from ._design_problem import DesignProblem
from .._core.programs import program


def measurements_at(manipulator, true_params, measurement: Measurement, key, actuators, noise: bool = True):
    """``(data, converged)``: simulated :class:`jaxcal.CalibrationData` of the real machine
    ``true_params`` at the actuator commands ``actuators`` (N, n_actuators), m, with Gaussian
    noise of the measurement's std (drawn with ``key``), and whether forward kinematics
    converged at every pose. Jit- and vmap-compatible."""
    actuators = check_batch_shape(actuators, manipulator.n_actuators, "actuators", manipulator)
    measured, ok = predict_measurements(manipulator, true_params, actuators, measurement)
    if noise:
        measured = measured + measurement.standard_deviations * jax.random.normal(key, measured.shape, measured.dtype)
    return CalibrationData(actuators, measured), jnp.all(ok)


class ValidationSettings(NamedTuple):
    """The Monte Carlo's settings: std of the simulated geometric errors (``length_error`` m,
    ``angle_error`` rad; jaxcal's defaults), the identifications' ``max_iterations``, and
    ``align``: judge the output errors after each machine's best rigid alignment
    (:func:`jaxcal.output_errors`), as for an instrument that cannot fix the base frame (a
    ballbar, a probe reading one coordinate)."""

    length_error: float = LENGTH_ERROR
    angle_error: float = ANGLE_ERROR
    max_iterations: int = DEFAULT_MAX_ITERATIONS
    align: bool = False


class PlanMonteCarlo(eqx.Module):
    """Per-trial results of :func:`validate_plan` (leading axis T).

    **Fields:**

    - `n_poses`: (T,) poses of nonzero weight in each trial's plan.
    - `before`: the nominal model's :class:`jaxcal.OutputErrorStatistics`.
    - `least_squares`, `tsvd`: the statistics after calibration by each.
    - `least_squares_status`, `tsvd_status`: (T,) status names of the identifications.
    - `truncation_rank`: (T,) the rank GCV chose.
    - `simulation_ok`: (T,) every pose of the plan was reached by the real machine.
    """

    n_poses: np.ndarray
    before: OutputErrorStatistics
    least_squares: OutputErrorStatistics
    tsvd: OutputErrorStatistics
    least_squares_status: np.ndarray
    tsvd_status: np.ndarray
    truncation_rank: np.ndarray
    simulation_ok: np.ndarray


@program
def _simulate(manipulator, measurement, errors, keys, actuators, weights):
    def one(key, q, w):
        error_key, noise_key = jax.random.split(key)
        true = perturb_parameters(nominal_parameters_of(manipulator), error_key, *errors)
        data, ok = measurements_at(manipulator, true, measurement, noise_key, q)
        return true, CalibrationData(data.actuators, data.measured, w), ok

    return jax.vmap(one)(keys, actuators, weights)


@program
def _gcv_ranks(problems, pilot, grid):
    return jax.vmap(lambda p, n: grid[rule_curves(p, "tsvd", grid, n).gcv])(pilot, problems.n_rows)


def trial_keys(key, trials: int):
    """The T keys of the trials (one machine and one noise draw each)."""
    return jax.random.split(key, trials)


def validate_plan(
    problem: DesignProblem,
    tasks,
    key,
    trials: int = None,
    weights=None,
    settings: ValidationSettings = ValidationSettings(),
) -> PlanMonteCarlo:
    """Calibrate with a plan over T trials and evaluate at the problem's targets (see the
    module docstring).

    **Arguments:**

    - `problem`: the :class:`jaxcal.design.DesignProblem` (model, measurement, targets).
    - `tasks`: (N, n_task) one plan for every trial, or (T, N, n_task) one per trial (for
      example random plans).
    - `key`: the ``jax.random`` key of the trials (the same key, the same machines and noise).
    - `trials`: T (needed when ``tasks`` is one plan).
    - `weights`: (N,) or (T, N) row weights (1: measured, 0: left out), all ones by default.
    - `settings`: a :class:`ValidationSettings`.
    """
    manipulator, measurement = problem.manipulator, problem.measurement
    n_task = len(manipulator.task_components)
    tasks = jnp.asarray(tasks, dtype=jnp.float64)
    if tasks.ndim == 2:
        if trials is None:
            raise JaxcalInputError("trials is needed for one plan shared by every trial")
        tasks = jnp.broadcast_to(tasks, (trials, *tasks.shape))
    if tasks.ndim != 3 or tasks.shape[-1] != n_task:
        raise JaxcalInputError(f"tasks must have shape (N, {n_task}) or (T, N, {n_task}), got {tuple(tasks.shape)}")
    if trials is not None and tasks.shape[0] != trials:
        raise JaxcalInputError(f"{tasks.shape[0]} plans for {trials} trials")
    count, n_poses = tasks.shape[:2]
    weights = jnp.ones((count, n_poses)) if weights is None else jnp.broadcast_to(jnp.asarray(weights, jnp.float64), (count, n_poses))
    rows = np.asarray(jnp.sum(weights > 0, axis=-1)) * measurement.dof
    if int(rows.min()) < problem.n_identified:
        raise JaxcalInputError(f"a trial's plan has {int(rows.min())} measured rows, fewer than {problem.n_identified} parameters")
    ik = inverse_kinematics(manipulator, nominal_parameters_of(manipulator), tasks.reshape(-1, n_task))
    if not bool(jnp.all(ik.converged & ik.within_stroke)):
        raise JaxcalInputError(f"some pose of the plan is not reached by {manipulator.name} inside its stroke")
    actuators = ik.actuators.reshape(count, n_poses, manipulator.n_actuators)
    keys = trial_keys(key, count)
    errors = (settings.length_error, settings.angle_error)
    true, data, ok = _simulate(manipulator, measurement, errors, keys, actuators, weights)
    complete = resolve_identified(manipulator, measurement, "complete")
    measured = resolve_identified(manipulator, measurement, "measured")
    options = {"max_iterations": settings.max_iterations}
    # Named sets, so that a model whose nominal geometry hides parameters (the tracker) gets
    # its two stages, as jaxcal.calibrate does.
    tsvd_problems = second_stage_batch(problem_batch(manipulator, measurement, data, "complete"), **options).problem
    ls_problems = tsvd_problems if measured == complete else second_stage_batch(
        problem_batch(manipulator, measurement, data, "measured"), **options).problem
    pilot = identify_batch(tsvd_problems, stack_solvers([TruncatedSVD(tsvd_problems.numerical_rank())]), **options)
    ranks = _gcv_ranks(tsvd_problems, pilot, default_grid("tsvd", tsvd_problems.n_identified))
    tsvd = identify_batch(tsvd_problems, stack_solvers([TruncatedSVD(ranks)]), **options)
    least_squares = identify_batch(ls_problems, stack_solvers([LeastSquares()] * count), **options)
    nominal = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (count, *a.shape)), nominal_parameters_of(manipulator))
    params = jax.tree_util.tree_map(lambda *p: jnp.concatenate(p), nominal, least_squares.params, tsvd.params)
    machines = jax.tree_util.tree_map(lambda a: jnp.concatenate([a, a, a]), true)
    statistics = jax.device_get(output_error_statistics(
        manipulator, params, machines, problem.targets, true_batched=True, align=settings.align))

    def block(i):
        return jax.tree_util.tree_map(lambda a: np.asarray(a)[i * count:(i + 1) * count], statistics)

    return PlanMonteCarlo(
        n_poses=rows // measurement.dof,
        before=block(0),
        least_squares=block(1),
        tsvd=block(2),
        least_squares_status=status_names(least_squares.status),
        tsvd_status=status_names(tsvd.status),
        truncation_rank=np.asarray(ranks),
        simulation_ok=np.asarray(ok),
    )


class ErrorDistribution(NamedTuple):
    """Distribution over the trials that converged of one method's maximum errors over the
    output range: median and 90th percentile of the max position error (m) and of the max
    tilt error (rad); how many trials converged, and how many did not (no result)."""

    median_position_m: float
    p90_position_m: float
    median_tilt_rad: float
    p90_tilt_rad: float
    converged_trials: int
    failed_trials: int

    def as_dict(self) -> dict:
        return self._asdict()


def error_distribution(samples: PlanMonteCarlo, method: str) -> ErrorDistribution:
    """The :class:`ErrorDistribution` of ``method`` (``"ls"``, ``"tsvd"`` or ``"before"``)."""
    if method == "before":
        statistics, ok = samples.before, np.ones(samples.simulation_ok.shape, bool)
    elif method == "ls":
        statistics, ok = samples.least_squares, samples.least_squares_status == "converged"
    elif method == "tsvd":
        statistics, ok = samples.tsvd, samples.tsvd_status == "converged"
    else:
        raise JaxcalInputError(f"method must be 'before', 'ls' or 'tsvd', got {method!r}")
    keep = ok & samples.simulation_ok & np.asarray(statistics.all_targets_ok)
    position = np.asarray(statistics.max_position_error)[keep]
    tilt = np.asarray(statistics.max_tilt_error)[keep]

    def q(values, p):
        return float(np.percentile(values, p)) if values.size else float("nan")

    return ErrorDistribution(q(position, 50), q(position, 90), q(tilt, 50), q(tilt, 90), int(keep.sum()),
                             int(keep.size - keep.sum()))


def poses_to_match(sizes, medians, target: float):
    """How many random poses it takes for the median error to fall to ``target``: the sizes
    (ascending) and the median errors they gave, interpolated log-log between the two sizes
    that bracket ``target``; ``inf`` when even the largest size does not reach it, the
    smallest size when it already does. Errors in any one unit."""
    sizes, medians = np.asarray(sizes, float), np.asarray(medians, float)
    below = np.flatnonzero(medians <= target)
    if not below.size:
        return float("inf")
    first = int(below[0])
    if first == 0:
        return float(sizes[0])
    n0, n1, e0, e1 = sizes[first - 1], sizes[first], medians[first - 1], medians[first]
    if e0 == e1:
        return float(n1)
    fraction = (np.log(e0) - np.log(target)) / (np.log(e0) - np.log(e1))
    return float(np.exp(np.log(n0) + fraction * (np.log(n1) - np.log(n0))))
