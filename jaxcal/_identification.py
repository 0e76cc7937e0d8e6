"""Iterative identification of the geometric parameters (Gauss-Newton with a linear solver).

As in the reference study: starting from the nominal parameters, each iteration recomputes the
identification Jacobian and the residual at the current parameters, solves the linearised
model for an update of the identified (base) parameters with LS, RE or TSVD
(:mod:`jaxcal._solvers`, which also explains how RE and TSVD keep regularising the total
deviation from the start), and applies it, ``p <- p + dp``. All in one ``lax.while_loop``, so an
identification jit-compiles and vmaps (over solver parameters, data sets or error draws).

Weighting and scaling: residual rows are divided by their measurement standard deviation (and
multiplied by optional per-pose weights); Jacobian columns are scaled to unit norm by their norms
at the starting parameters (fixed over the iterations), so the ridge parameter is
dimensionless and the same for lengths and angles.

It stops when an update ``max |dp| <= step_tolerance`` has been applied and the iterate it gave
checked (converged), after ``max_iterations`` updates (not converged), or on failure, which is
reported instead of returned as numbers:

- ``DIVERGED``: the residual norm grew to more than ``divergence_factor`` times its starting
  value, or became non-finite, or the update was non-finite;
- ``KINEMATICS_FAILED``: forward kinematics failed at some pose for the updated parameters.

On failure the parameters returned are the last iterate at which everything was finite and
forward kinematics converged.
"""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._errors import JaxcalInputError
from ._identifiability import identifiability
from ._jacobian import identification_jacobian
from ._kinematics import inverse_kinematics, sample_tasks
from ._manipulator import AbstractManipulator, AbstractParameters, flatten_parameters, parameter_names
from ._measurement import Measurement
from ._simulation import CalibrationData
from ._solvers import AbstractSolver, LinearStep

RUNNING, CONVERGED, MAX_ITERATIONS, DIVERGED, KINEMATICS_FAILED = 0, 1, 2, 3, 4
STATUS_NAMES = {
    RUNNING: "running",
    CONVERGED: "converged",
    MAX_ITERATIONS: "max_iterations",
    DIVERGED: "diverged",
    KINEMATICS_FAILED: "kinematics_failed",
}


class IdentificationResult(eqx.Module):
    """Result of :func:`identify` (add a leading axis when vmapped).

    **Fields:**

    - `params`: the identified parameters (complete set; only the base entries move).
    - `status`: one of ``CONVERGED``, ``MAX_ITERATIONS``, ``DIVERGED``, ``KINEMATICS_FAILED``
      (``STATUS_NAMES`` gives their names).
    - `iterations`: number of updates applied.
    - `residual_history`: (max_iterations + 1,) weighted residual norm at each iterate
      (dimensionless; NaN after the stop).
    - `step_history`: (max_iterations,) ``max |dp|`` of each update, m or rad (NaN after).
    - `initial_residual_norm`, `final_residual_norm`: weighted residual norms.
    - `singular_values`, `filter_factors`: (n_base,) at the last linearisation.
    - `condition_number`, `effective_rank`: of the last linearisation.
    - `initial_condition_number`: of the first linearisation, at the starting parameters:
      where a rank deficiency of the problem shows (later iterates can hide it).
    - `projected_residual`, `projected_deviation`: (n_base,) the last linearisation in its
      SVD coordinates (see :class:`jaxcal.LinearStep`), for the parameter-choice rules.
    - `initial_singular_values`, `initial_projected_residual`: (n_base,) the same for the
      first linearisation (whose deviation is zero).
    """

    params: AbstractParameters
    status: jax.Array
    iterations: jax.Array
    residual_history: jax.Array
    step_history: jax.Array
    initial_residual_norm: jax.Array
    final_residual_norm: jax.Array
    singular_values: jax.Array
    filter_factors: jax.Array
    condition_number: jax.Array
    effective_rank: jax.Array
    initial_condition_number: jax.Array
    projected_residual: jax.Array
    projected_deviation: jax.Array
    initial_singular_values: jax.Array
    initial_projected_residual: jax.Array

    @property
    def converged(self):
        return self.status == CONVERGED

    @property
    def diverged(self):
        return (self.status == DIVERGED) | (self.status == KINEMATICS_FAILED)


def _weighted_problem(manipulator, measurement, data, flat, unflatten, base, configurations=None):
    """Weighted Jacobian (m, n_base), weighted residual (m,), FK success and the FK
    configurations (N, n_configuration) at ``flat``, warm-started from ``configurations``."""
    jac = identification_jacobian(
        manipulator, unflatten(flat), data.actuators, measurement, base, configurations
    )
    weights = measurement.weights[None, :] * data.row_weights[:, None]
    residual = ((data.measured - jac.prediction) * weights).reshape(-1)
    jacobian = (jac.jacobian * weights[:, :, None]).reshape(residual.shape[0], -1)
    return jacobian, residual, jnp.all(jac.converged), jac.configuration


@eqx.filter_jit
def identify(
    manipulator: AbstractManipulator,
    measurement: Measurement,
    data: CalibrationData,
    solver: AbstractSolver,
    base_indices: tuple,
    initial_params: AbstractParameters = None,
    max_iterations: int = 20,
    step_tolerance: float = 1e-10,
    divergence_factor: float = 1e3,
) -> IdentificationResult:
    """Identify the parameters ``base_indices`` from ``data``; see the module docstring.

    **Arguments:**

    - `manipulator`, `measurement`: the model and what was measured (``data.measured`` has
      ``measurement.dof`` columns).
    - `data`: a :class:`CalibrationData`.
    - `solver`: ``LeastSquares()``, ``Ridge(mu)`` or ``TruncatedSVD(k)``.
    - `base_indices`: tuple of flat parameter indices to identify (see
      :func:`base_parameter_indices`).
    - `initial_params`: the starting point, nominal by default.
    - `max_iterations`, `step_tolerance` (m or rad), `divergence_factor`: stopping rules.
    """
    if data.measured.ndim != 2 or data.measured.shape[-1] != measurement.dof:
        raise JaxcalInputError(
            f"data.measured must have shape (N, {measurement.dof}) for {measurement.dof}-DOF "
            f"measurement, got {tuple(data.measured.shape)}"
        )
    if max_iterations < 1:
        raise JaxcalInputError(f"max_iterations must be >= 1, got {max_iterations}")
    if initial_params is None:
        initial_params = manipulator.nominal_parameters()
    flat0, unflatten = flatten_parameters(initial_params)
    base = tuple(int(i) for i in base_indices)
    index = jnp.asarray(base)
    n_base = len(base)
    nan = jnp.asarray(jnp.nan, flat0.dtype)

    # One evaluation of the linearised problem per pass, at the iterate ``state["flat"]``
    # (update count ``k``): it checks that iterate, decides whether to stop, and gives the next
    # update. The Jacobian then appears once in the compiled program, which halves its
    # compilation time against evaluating the start and the last iterate outside the loop.
    def cond(state):
        return state["status"] == RUNNING

    def body(state):
        k = state["k"]
        first = k == 0
        # Forward kinematics warm-starts from the last good iterate's solutions (the home
        # configuration at the start): two or three Newton steps instead of five to nine.
        jacobian, residual, ok, configurations = _weighted_problem(
            manipulator, measurement, data, state["flat"], unflatten, base, state["configurations"]
        )
        norm = jnp.linalg.norm(residual)
        column_norms = jnp.linalg.norm(jacobian, axis=0)
        scale = jnp.where(first, jnp.where(column_norms > 0, column_norms, 1.0), state["scale"])
        norm0 = jnp.where(first, norm, state["norm0"])
        kinematics_failed = ~ok
        blew_up = ~jnp.isfinite(norm) | (norm > divergence_factor * norm0)
        bad = kinematics_failed | blew_up

        deviation = (state["flat"][index] - flat0[index]) * scale
        step = solver.solve(jacobian / scale, residual, deviation)
        dp = step.step / scale
        size = jnp.max(jnp.abs(dp))
        status = jnp.select(
            [
                kinematics_failed,
                blew_up,
                (k > 0) & (state["last_size"] <= step_tolerance),
                k >= max_iterations,
                ~jnp.isfinite(size),
            ],
            [KINEMATICS_FAILED, DIVERGED, CONVERGED, MAX_ITERATIONS, DIVERGED],
            RUNNING,
        )
        apply = status == RUNNING
        # A bad iterate discards the update that led to it: back to the last good iterate.
        flat = jnp.where(bad, state["last_good"], state["flat"])
        keep = lambda new, old: jax.tree_util.tree_map(  # noqa: E731
            lambda a, b: jnp.where(bad, b, a), new, old
        )
        step_history = jnp.where(
            bad & (k > 0), state["step_history"].at[k - 1].set(nan), state["step_history"]
        )
        return {
            "flat": jnp.where(apply, flat.at[index].add(dp), flat),
            "last_good": flat,
            "configurations": jnp.where(bad, state["configurations"], configurations),
            "last_good_norm": jnp.where(bad & ~first, state["last_good_norm"], norm),
            "k": jnp.where(apply, k + 1, jnp.where(bad, jnp.maximum(k - 1, 0), k)),
            "status": status,
            "scale": scale,
            "norm0": norm0,
            "last_size": size,
            "residual_history": state["residual_history"].at[k].set(jnp.where(bad, nan, norm)),
            "step_history": jnp.where(apply, step_history.at[k].set(size), step_history),
            "step": keep(step, state["step"]),
            "initial_step": jax.tree_util.tree_map(
                lambda a, b: jnp.where(first, a, b), step, state["initial_step"]
            ),
        }

    empty = jnp.full(n_base, nan)
    init = {
        "flat": flat0,
        "last_good": flat0,
        "configurations": jnp.broadcast_to(
            manipulator.home_configuration(), (data.n_poses, manipulator.n_configuration)
        ),
        "last_good_norm": nan,
        "k": jnp.asarray(0),
        "status": jnp.asarray(RUNNING),
        "scale": jnp.ones(n_base, flat0.dtype),
        "norm0": nan,
        "last_size": nan,
        "residual_history": jnp.full(max_iterations + 1, nan),
        "step_history": jnp.full(max_iterations, nan),
        "step": LinearStep(empty, empty, empty, nan, nan, empty, empty),
        "initial_step": LinearStep(empty, empty, empty, nan, nan, empty, empty),
    }
    state = jax.lax.while_loop(cond, body, init)
    step, initial = state["step"], state["initial_step"]
    return IdentificationResult(
        params=unflatten(state["last_good"]),
        status=state["status"],
        iterations=state["k"],
        residual_history=state["residual_history"],
        step_history=state["step_history"],
        initial_residual_norm=state["norm0"],
        final_residual_norm=state["last_good_norm"],
        singular_values=step.singular_values,
        filter_factors=step.filter_factors,
        condition_number=step.condition_number,
        effective_rank=step.effective_rank,
        initial_condition_number=initial.condition_number,
        projected_residual=step.projected_residual,
        projected_deviation=step.projected_deviation,
        initial_singular_values=initial.singular_values,
        initial_projected_residual=initial.projected_residual,
    )


@functools.lru_cache(maxsize=32)
def base_parameter_indices(
    manipulator: AbstractManipulator, dof: int = 6, n_poses: int = 50, seed: int = 0
) -> tuple:
    """Flat indices of the base (identifiable) parameter set of the complete model.

    Computed at the nominal geometry from ``n_poses`` random poses under ``dof``-DOF
    measurement at the model's ``measurement_point`` (see :func:`jaxcal.identifiability`).
    The reference study identifies the 6-DOF base set whatever is measured; pass the ``dof``
    actually measured for that measurement's own base set.
    """
    params = manipulator.nominal_parameters()
    measurement = Measurement(dof=dof, tool_point=manipulator.measurement_point)
    # The rows of the 6-DOF Jacobian: one compiled Jacobian serves every measurement.
    six = _six_dof_jacobian(manipulator, n_poses, seed)
    rows = six.jacobian[:, jnp.asarray(measurement.components), :] * measurement.weights[None, :, None]
    report = identifiability(rows.reshape(-1, rows.shape[-1]), parameter_names(params))
    return report.base_indices


@functools.lru_cache(maxsize=32)
def _six_dof_jacobian(manipulator: AbstractManipulator, n_poses: int, seed: int):
    params = manipulator.nominal_parameters()
    tasks = sample_tasks(manipulator, jax.random.PRNGKey(seed), n_poses)
    q = inverse_kinematics(manipulator, params, tasks).actuators
    return identification_jacobian(manipulator, params, q, Measurement(dof=6, tool_point=manipulator.measurement_point))


def status_names(status) -> np.ndarray:
    """Names of (an array of) status codes."""
    return np.vectorize(STATUS_NAMES.get)(np.asarray(status))
