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

It stops when ``max |dp| <= step_tolerance`` (converged), after ``max_iterations`` updates
(not converged), or on failure, which is reported instead of returned as numbers:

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
from ._solvers import AbstractSolver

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

    @property
    def converged(self):
        return self.status == CONVERGED

    @property
    def diverged(self):
        return (self.status == DIVERGED) | (self.status == KINEMATICS_FAILED)


def _weighted_problem(manipulator, measurement, data, flat, unflatten, base):
    """Weighted Jacobian (m, n_base), weighted residual (m,) and FK success at ``flat``."""
    jac = identification_jacobian(manipulator, unflatten(flat), data.actuators, measurement, base)
    weights = measurement.weights[None, :] * data.row_weights[:, None]
    residual = ((data.measured - jac.prediction) * weights).reshape(-1)
    jacobian = (jac.jacobian * weights[:, :, None]).reshape(residual.shape[0], -1)
    return jacobian, residual, jnp.all(jac.converged)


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
    if initial_params is None:
        initial_params = manipulator.nominal_parameters()
    flat0, unflatten = flatten_parameters(initial_params)
    base = tuple(int(i) for i in base_indices)
    index = jnp.asarray(base)
    n_base = len(base)

    jacobian0, residual0, ok0 = _weighted_problem(manipulator, measurement, data, flat0, unflatten, base)
    scale = jnp.linalg.norm(jacobian0, axis=0)
    scale = jnp.where(scale > 0, scale, 1.0)
    norm0 = jnp.linalg.norm(residual0)
    nan = jnp.asarray(jnp.nan, flat0.dtype)

    def linear_step(jacobian, residual, flat):
        deviation = (flat[index] - flat0[index]) * scale
        step = solver.solve(jacobian / scale, residual, deviation)
        return step, step.step / scale

    def cond(state):
        return state["status"] == RUNNING

    def body(state):
        k = state["iterations"]
        jacobian, residual, ok = _weighted_problem(
            manipulator, measurement, data, state["flat"], unflatten, base
        )
        norm = jnp.linalg.norm(residual)
        blew_up = ~jnp.isfinite(norm) | (norm > divergence_factor * norm0)
        step, dp = linear_step(jacobian, residual, state["flat"])
        size = jnp.max(jnp.abs(dp))
        status = jnp.select(
            [~ok, blew_up, ~jnp.isfinite(size), size <= step_tolerance, k + 1 >= max_iterations],
            [KINEMATICS_FAILED, DIVERGED, DIVERGED, CONVERGED, MAX_ITERATIONS],
            RUNNING,
        )
        # A failure at iterate k discards update k - 1: back to the last good iterate.
        failed = (status == KINEMATICS_FAILED) | (status == DIVERGED)
        good = jnp.where(failed, state["last_good"], state["flat"])
        new_flat = jnp.where(failed, good, state["flat"].at[index].add(dp))
        keep = ~failed
        return {
            "flat": new_flat,
            "last_good": good,
            "last_good_norm": jnp.where(failed, state["last_good_norm"], norm),
            "iterations": jnp.where(failed, jnp.maximum(k - 1, 0), k + 1),
            "status": status,
            "residual_history": state["residual_history"].at[k].set(jnp.where(failed, nan, norm)),
            "step_history": state["step_history"].at[k].set(jnp.where(keep, size, nan)),
            "step": jax.tree_util.tree_map(
                lambda new, old: jnp.where(keep, new, old), step, state["step"]
            ),
        }

    step0, _ = linear_step(jacobian0, residual0, flat0)
    init = {
        "flat": flat0,
        "last_good": flat0,
        "last_good_norm": norm0,
        "iterations": jnp.asarray(0),
        "status": jnp.where(ok0 & jnp.isfinite(norm0), RUNNING, KINEMATICS_FAILED),
        "residual_history": jnp.full(max_iterations + 1, nan),
        "step_history": jnp.full(max_iterations, nan),
        "step": step0,
    }
    state = jax.lax.while_loop(cond, body, init)

    # The last update has not been checked yet: check it, and fall back if it broke anything.
    _, final_residual, final_ok = _weighted_problem(
        manipulator, measurement, data, state["flat"], unflatten, base
    )
    final_norm = jnp.linalg.norm(final_residual)
    final_bad = ~final_ok | ~jnp.isfinite(final_norm) | (final_norm > divergence_factor * norm0)
    status = jnp.where(
        final_bad & (state["status"] != KINEMATICS_FAILED) & (state["status"] != DIVERGED),
        jnp.where(final_ok, DIVERGED, KINEMATICS_FAILED),
        state["status"],
    )
    already_failed = (state["status"] == KINEMATICS_FAILED) | (state["status"] == DIVERGED)
    flat = jnp.where(final_bad, state["last_good"], state["flat"])
    history = state["residual_history"].at[state["iterations"]].set(
        jnp.where(final_bad, nan, final_norm)
    )
    iterations = jnp.where(final_bad & ~already_failed, state["iterations"] - 1, state["iterations"])
    final_norm = jnp.where(final_bad, state["last_good_norm"], final_norm)
    step = state["step"]
    return IdentificationResult(
        params=unflatten(flat),
        status=status,
        iterations=iterations,
        residual_history=history,
        step_history=state["step_history"],
        initial_residual_norm=norm0,
        final_residual_norm=final_norm,
        singular_values=step.singular_values,
        filter_factors=step.filter_factors,
        condition_number=step.condition_number,
        effective_rank=step.effective_rank,
        initial_condition_number=step0.condition_number,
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
    tasks = sample_tasks(manipulator, jax.random.PRNGKey(seed), n_poses)
    q = inverse_kinematics(manipulator, params, tasks).actuators
    jac = identification_jacobian(manipulator, params, q, measurement)
    report = identifiability(jac.weighted(measurement), parameter_names(params))
    return report.base_indices


def status_names(status) -> np.ndarray:
    """Names of (an array of) status codes."""
    return np.vectorize(STATUS_NAMES.get)(np.asarray(status))
