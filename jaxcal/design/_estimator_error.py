"""The error after calibration with the estimator a user will run, predicted before measuring.

:func:`jaxcal.design.predicted_error` is the least-squares noise floor of the design's
identified set. What a calibration leaves also depends on the estimator (LS, TSVD at rank k,
ridge at mu, MAP with a prior) and on the geometric errors themselves: regularisation trades
variance for bias. Linearised at the nominal geometry, with the weighted Jacobian ``J_a``
(m, n_a) of *every* flat parameter at the plan's poses (rows over their noise std), the task
Jacobian ``G_a,t`` (6, n_a) of the tool point and tool axis at each target ``t``, and the
errors ``dp ~ N(0, Sigma)`` of every parameter (the simulated machines' 0.1 mm / 1 mrad std),
the estimator on the identified set ``b`` is linear in the weighted residual,

    dp_b_hat = F (J_a dp + e),        e ~ N(0, I),
    F = D^-1 V diag(f(s) / s) U^T     (J_b D^-1 = U diag(s) V^T, D its column norms, as calibrate scales),

with the filter factors ``f`` of the method (LS 1 over the numerical rank, TSVD 1 for the
first k, ridge ``s^2 / (s^2 + mu)``); MAP is ``F = (J_b^T J_b + P)^-1 J_b^T`` with the prior
precision ``P`` of the identified parameters. The pose error at ``t`` (the model's prediction
against the real machine at the same commands, what :func:`jaxcal.evaluate` measures) is

    err_t = (G_a,t - G_b,t F J_a) dp - G_b,t F e:

bias from the errors the estimator does not recover, variance from the noise it passes. Its
covariance gives the RMS position and tilt error per target exactly (to first order); the
maximum over the targets, the statistic a calibration is judged on, is sampled: ``samples``
draws of ``(dp, e)``, whose median and 90th percentile are the prediction.

The rank or ridge parameter of the rules: ``parameter="gcv"`` takes the one that minimises the
expected generalised cross-validation function, ``E||r||^2 / (m - sum f)^2`` under the same
distribution (calibrate's GCV on each machine's data scatters around it).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._core.errors import JaxcalInputError
from .._identification.identifiability import RANK_RTOL, resolve_identified
from .._calibration.methods import default_grid
from .._kinematics.parameters import flatten_parameters, parameter_units
from .._measurement.simulation import ANGLE_ERROR, LENGTH_ERROR
from ._design_problem import DesignProblem, rows_in_chunks

#: The estimators :func:`estimator_error` predicts.
ESTIMATORS = ("ls", "tsvd", "re", "map")


class EstimatorError(eqx.Module):
    """Result of :func:`estimator_error` (M targets).

    **Fields:** `method` and `parameter` (the rank k, the ridge mu, or None; static);
    `identified` (the flat indices estimated; static); `rms_position` (M,) m and
    `rms_tilt` (M,) rad per target, with their parts `bias_rms_position` and
    `noise_rms_position` (M,) m; `max_position` (S,) m and `max_tilt` (S,) rad the sampled
    maxima over the targets, one per draw; `median_max_position`, `p90_max_position` (m),
    `median_max_tilt`, `p90_max_tilt` (rad) their quantiles.
    """

    method: str = eqx.field(static=True)
    parameter: object = eqx.field(static=True)
    identified: tuple = eqx.field(static=True)
    rms_position: np.ndarray
    rms_tilt: np.ndarray
    bias_rms_position: np.ndarray
    noise_rms_position: np.ndarray
    max_position: np.ndarray
    max_tilt: np.ndarray

    @property
    def median_max_position(self):
        return float(np.median(self.max_position))

    @property
    def p90_max_position(self):
        return float(np.quantile(self.max_position, 0.9))

    @property
    def median_max_tilt(self):
        return float(np.median(self.max_tilt))

    @property
    def p90_max_tilt(self):
        return float(np.quantile(self.max_tilt, 0.9))


def _rows_of_every_parameter(problem, tasks):
    """``(J_a (P * dof, n_a), G_a (P, 6, n_a))`` at the poses ``tasks`` for every flat
    parameter (one compiled program for the plan and the targets)."""
    n_flat = flatten_parameters(problem.params)[0].shape[0]
    jacobian, reached, _, _, frame = rows_in_chunks(problem, np.asarray(tasks, dtype=np.float64), tuple(range(n_flat)))
    if not np.all(reached):
        raise JaxcalInputError("some pose of the plan is not reached by the nominal machine inside its stroke")
    return jacobian, frame


def _filter_factors(method, singular_values, parameter, rank):
    s = singular_values
    if method == "ls":
        return (np.arange(s.size) < rank).astype(float)
    if method == "tsvd":
        return (np.arange(s.size) < parameter).astype(float)
    return s**2 / (s**2 + parameter)


def _expected_gcv_parameter(method, s, u, moment, rows, rank):
    """The rank (TSVD) or ridge parameter (RE) that minimises the expected GCV function;
    ``moment`` = E[dy dy^T] of the weighted residual (m, m)."""
    projected = np.einsum("mi,mn,ni->i", u, moment, u)  # E (u_i^T dy)^2
    total = np.trace(moment)
    grid = np.asarray(default_grid(method, s.size))
    scores = []
    for value in grid:
        f = _filter_factors(method, s, value, rank)
        residual = total - np.sum((1.0 - (1.0 - f) ** 2) * projected)
        scores.append(residual / max(rows - np.sum(f), 1e-12) ** 2)
    best = grid[int(np.argmin(scores))]
    return int(best) if method == "tsvd" else float(best)


def estimator_error(
    problem: DesignProblem,
    tasks,
    method: str = "tsvd",
    parameter="gcv",
    key=None,
    samples: int = 2000,
    length_error: float = LENGTH_ERROR,
    angle_error: float = ANGLE_ERROR,
    identified=None,
) -> EstimatorError:
    """Predict the error after calibrating with the plan ``tasks`` (N, n_task) by ``method``
    (see the module docstring).

    **Arguments:**

    - `method`: ``"ls"``, ``"tsvd"``, ``"re"`` or ``"map"``.
    - `parameter`: TSVD's rank k or RE's mu (in the units of the scaled ``J^T J``), or
      ``"gcv"`` (the default) for the expected-GCV choice; ignored for LS and MAP.
    - `key`: the ``jax.random`` key of the sampled maxima; `samples`: how many (2000).
    - `length_error`, `angle_error`: std of the geometric errors (m, rad), and MAP's prior std.
    - `identified`: the estimated set; by default what jaxcal estimates (and
      :func:`jaxcal.design.validate_plan` calibrates): the complete model's base set for
      TSVD, RE and MAP, the measured base set for LS (a model with a second stage, the
      tracker, identifies more where its data resolve them: not modelled here).
    """
    tasks = np.asarray(tasks, dtype=np.float64)
    if tasks.ndim != 2:
        raise JaxcalInputError(f"a plan has shape (N, n_task), got {tasks.shape} (estimator_errors takes a batch)")
    return estimator_errors(problem, tasks[None], method, parameter, key, samples, length_error, angle_error,
                            identified)[0]


def estimator_errors(
    problem: DesignProblem,
    plans,
    method: str = "tsvd",
    parameter="gcv",
    key=None,
    samples: int = 2000,
    length_error: float = LENGTH_ERROR,
    angle_error: float = ANGLE_ERROR,
    identified=None,
) -> tuple:
    """:func:`estimator_error` of each of the K plans ``plans`` (K, N, n_task), as a tuple:
    their rows in one evaluation, the targets' once, the same sampled machines for every plan."""
    if method not in ESTIMATORS:
        raise JaxcalInputError(f"unknown estimator {method!r}; known: {', '.join(ESTIMATORS)}")
    if key is None:
        raise JaxcalInputError("estimator_error samples the maximum over the targets: pass key=jax.random.PRNGKey(...)")
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 10:
        raise JaxcalInputError(f"samples must be a whole number >= 10, got {samples!r}")
    manipulator, measurement = problem.manipulator, problem.measurement
    plans = np.asarray(plans, dtype=np.float64)
    n_task = len(manipulator.task_components)
    if plans.ndim != 3 or plans.shape[-1] != n_task:
        raise JaxcalInputError(f"plans must have shape (K, N, {n_task}), got {plans.shape}")
    if identified is None:
        identified = resolve_identified(manipulator, measurement, "measured" if method == "ls" else "complete")
    identified = tuple(int(i) for i in identified)
    count, n_poses = plans.shape[:2]
    jacobians, _ = _rows_of_every_parameter(problem, plans.reshape(-1, n_task))
    jacobians = jacobians.reshape(count, n_poses * measurement.dof, -1)
    _, frame = _rows_of_every_parameter(problem, problem.targets)
    units = parameter_units(problem.params)
    variance = np.array([length_error**2 if u == "m" else angle_error**2 for u in units])
    error_key, noise_key = jax.random.split(key)
    errors = np.asarray(jax.random.normal(error_key, (samples, variance.size), dtype=jnp.float64)) * np.sqrt(variance)
    noise = np.asarray(jax.random.normal(noise_key, (samples, jacobians.shape[1]), dtype=jnp.float64))
    return tuple(_prediction(method, parameter, identified, jacobian, frame, variance, errors, noise)
                 for jacobian in jacobians)


def _prediction(method, parameter, identified, jacobian, frame, variance, errors, noise) -> EstimatorError:
    """One plan's :class:`EstimatorError` from its rows ``jacobian`` (m, n_a), the targets'
    tool frame rows ``frame`` (M, 6, n_a), the errors' ``variance`` (n_a,) and the draws."""
    rows = jacobian.shape[0]
    chosen = jacobian[:, identified]
    norms = np.linalg.norm(chosen, axis=0)
    scale = np.where(norms > RANK_RTOL * norms.max(), norms, norms.max())
    u, s, vt = np.linalg.svd(chosen / scale, full_matrices=False)
    rank = int(np.sum(s > RANK_RTOL * s[0]))
    moment = (jacobian * variance) @ jacobian.T + np.eye(rows)
    if method == "map":
        precision = np.diag(1.0 / variance[list(identified)])
        gain = np.linalg.solve(chosen.T @ chosen + precision, chosen.T)
        value = None
    else:
        value = None if method == "ls" else (
            _expected_gcv_parameter(method, s, u, moment, rows, rank) if parameter == "gcv" else parameter)
        if method == "tsvd" and not (isinstance(value, (int, np.integer)) and 1 <= value <= s.size):
            raise JaxcalInputError(f"a TSVD rank must be a whole number in [1, {s.size}], got {value!r}")
        if method == "re" and not (isinstance(value, (int, float)) and value > 0):
            raise JaxcalInputError(f"a ridge parameter must be a positive number, got {value!r}")
        f = _filter_factors(method, s, value, rank)
        gain = (vt.T * np.where(s > 0, f / np.where(s > 0, s, 1.0), 0.0)) @ u.T / scale[:, None]
    recovered = frame[:, :, identified] @ gain  # (M, 6, m): the estimate's effect at the targets
    bias_map = frame - recovered @ jacobian  # (M, 6, n_a)
    bias_power = np.sum(bias_map**2 * variance, axis=-1)  # (M, 6)
    noise_power = np.sum(recovered**2, axis=-1)
    position = np.sqrt(np.sum(bias_power[:, :3] + noise_power[:, :3], axis=-1))
    tilt = np.sqrt(np.sum(bias_power[:, 3:] + noise_power[:, 3:], axis=-1))
    targets, samples = frame.shape[0], errors.shape[0]
    drawn = (bias_map.reshape(targets * 6, -1) @ errors.T - recovered.reshape(targets * 6, -1) @ noise.T)
    drawn = drawn.reshape(targets, 6, samples)  # the pose error at every target, per draw
    return EstimatorError(
        method, value, identified, position, tilt, np.sqrt(np.sum(bias_power[:, :3], axis=-1)),
        np.sqrt(np.sum(noise_power[:, :3], axis=-1)),
        np.max(np.linalg.norm(drawn[:, :3], axis=1), axis=0), np.max(np.linalg.norm(drawn[:, 3:], axis=1), axis=0),
    )
