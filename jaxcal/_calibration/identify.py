"""Iterative identification of the geometric parameters (Gauss-Newton with a linear solver).

As in the reference study: starting from the nominal parameters, each iteration solves the
problem linearised at the current parameters for an update of the identified coordinates
with LS, RE or TSVD (:mod:`jaxcal._calibration.solvers`, which also explains how RE and TSVD keep
regularising the total deviation from the reference), and applies it. The problem, its
coordinates and its first linearisation are a :class:`jaxcal.CalibrationProblem`.

The loop is written once (start, update, end) and driven in one of two ways, with the same
iterates and result: under a trace (inside ``jax.jit``, ``jax.vmap`` or ``jax.grad``) as one
``lax.while_loop`` (:func:`identification_loop`), so an identification jit-compiles and vmaps
(over solver parameters, data sets or error draws); called with concrete arrays, on the host
(:func:`host_loop_identification`), each update one call of the problem's compiled Jacobian
program, the one its start ran, and of a small update program. The Jacobian is by far the
largest program to compile (the tracker's: 4-5 s on a 2-core machine), and the host loop
compiles it once for the problem's start, every update, both stages and every method, where
one loop program would compile it again; the loop's cost on the host is one small transfer
per update.

It stops with one of the :class:`RESULTS`:

- ``converged``: the next update would move no parameter by more than ``step_tolerance``
  (m or rad); the iterate it was computed at is returned (it was checked: its forward
  kinematics converged at every pose);
- ``max_iterations``: ``max_iterations`` updates were applied without that;
- ``diverged``: an update, or the residual norm of the iterate it gave, was non-finite, or that
  norm grew to more than ``divergence_factor`` times its starting value;
- ``kinematics_failed``: forward kinematics failed at some pose for the updated parameters;
- ``robust_rejected_most``: set by :func:`jaxcal.calibrate`, never by the loop: a robust
  identification that ended with more than half its poses down-weighted as outliers (a scale
  that does not fit the data: ``robust-scale stated`` with a noise std far below the real
  one). Its parameters fit the few poses kept, and it is a failure.

On any result but ``converged`` the parameters returned are the iterate with the smallest
residual norm met on the way (the start at worst): a failed identification never hands back
parameters that explain the data worse than those it started from.
"""

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._core.arrays import array_namespace
from .._core.errors import IdentificationError, JaxcalInputError
from .._identification.identifiability import RANK_RTOL
from .methods import DEFAULT_DIVERGENCE_FACTOR, DEFAULT_MAX_ITERATIONS, DEFAULT_STEP_TOLERANCE, solver_for
from .._kinematics.parameters import AbstractParameters
from .._identification.problem import CalibrationProblem, Linearisation
from .._identification.robust import REWEIGHT_TOLERANCE, data_residual_weights, reweighted
from .solvers import LinearStep, as_stacked
from .._core.programs import program


class RESULTS(eqx.Enumeration):
    """How an identification ended (compare with ``==``; ``RESULTS[status]`` is the message)."""

    converged = ""
    max_iterations = "the updates did not fall below the step tolerance within max_iterations updates"
    diverged = "the residual grew past divergence_factor times its starting value, or became non-finite"
    kinematics_failed = "forward kinematics failed at some pose for the updated parameters"
    robust_rejected_most = (
        "the robust loss down-weighted most of the data (more than half the poses below the outlier weight): "
        "the result fits the few poses it kept, not the data"
    )


#: Names of the :class:`RESULTS`, in their order.
STATUS_NAMES = tuple(RESULTS._name_to_item)


def status_names(status) -> np.ndarray:
    """Names (an array of str, the shape of the batch) of a :class:`RESULTS` item or batch."""
    if isinstance(status._value, jax.core.Tracer):
        raise JaxcalInputError("status_names needs concrete results, not traced ones")
    codes = np.asarray(status._value)  # on the host: no compiled comparison per batch shape
    conditions = [codes == getattr(RESULTS, name)._value for name in STATUS_NAMES]
    return np.select(conditions, np.asarray(STATUS_NAMES, dtype=object), default="unknown")


class IdentificationResult(eqx.Module):
    """Result of :func:`identify` (a leading axis on every array field when batched).

    **Fields:**

    - `params`: the identified parameters (complete pytree; only the identified entries move).
    - `coordinates`: (n,) the same as coordinates of the problem (see
      :class:`jaxcal.CalibrationProblem`).
    - `status`: a :class:`RESULTS` item.
    - `iterations`: number of updates applied.
    - `residual_history`: (max_iterations + 1,) weighted residual norm at each accepted iterate
      (dimensionless; NaN after the stop).
    - `step_history`: (max_iterations,) ``max |dp|`` of each update applied, in the units of
      the parameters (m or rad; NaN after the stop).
    - `initial_residual_norm`, `final_residual_norm`: weighted residual norms at the start and
      at the returned parameters.
    - `initial`: the :class:`jaxcal.internal.LinearStep` at the start (its singular values and
      condition number show a rank deficiency of the problem as posed; later iterates can
      hide it).
    - `final`: the :class:`jaxcal.internal.LinearStep` at the returned parameters (its singular
      values, filter factors, projections and right singular vectors are what the
      parameter-choice rules and the uncertainty read).
    - `pose_weights`: (N,) the robust weight of each pose at the returned parameters (see
      :mod:`jaxcal._identification.robust`); 1 for every pose of positive row weight without a robust loss.
    """

    params: AbstractParameters
    coordinates: jax.Array
    status: RESULTS
    iterations: jax.Array
    residual_history: jax.Array
    step_history: jax.Array
    initial_residual_norm: jax.Array
    final_residual_norm: jax.Array
    initial: LinearStep
    final: LinearStep
    pose_weights: jax.Array

    @property
    def converged(self):
        return _status_in(self.status, RESULTS.converged)

    @property
    def diverged(self):
        """Diverged or kinematics failed: the iteration broke down (``max_iterations`` did not)."""
        return _status_in(self.status, RESULTS.diverged, RESULTS.kinematics_failed)

    @property
    def failed(self):
        """Anything but converged."""
        return ~self.converged

    @property
    def rank(self):
        """Numerical rank of the last linearisation (singular values above ``RANK_RTOL`` times
        the largest)."""
        xp = array_namespace(self.final.singular_values)
        s = xp.asarray(self.final.singular_values)
        return xp.sum(s > RANK_RTOL * s[..., :1], axis=-1)


def _status_in(status, *items):
    """Whether ``status`` (a :class:`RESULTS` item or batch) is one of ``items``: a NumPy bool
    array for concrete results (read on the host, no compiled comparison), traced otherwise."""
    xp = array_namespace(status._value)
    return xp.isin(xp.asarray(status._value), np.asarray([int(item._value) for item in items]))


class _State(eqx.Module):
    x: jax.Array
    linearisation: Linearisation
    step: LinearStep
    norm: jax.Array
    k: jax.Array
    broke_down: jax.Array  # 0 running, else the RESULTS of a break-down (diverged / kinematics)
    best_x: jax.Array
    best_norm: jax.Array
    best_step: LinearStep
    residual_history: jax.Array
    step_history: jax.Array
    weights: jax.Array
    best_weights: jax.Array
    initial_step: LinearStep
    initial_norm: jax.Array


_RUNNING, _DIVERGED, _KINEMATICS_FAILED = 0, 1, 2


class IdentificationOptions(NamedTuple):
    """The stopping rules of an identification (see :func:`identify`), checked on creation by
    :meth:`checked`: ``max_iterations`` updates (an integer >= 1), ``step_tolerance`` (m or
    rad, >= 0), ``divergence_factor`` (> 1)."""

    max_iterations: int = DEFAULT_MAX_ITERATIONS
    step_tolerance: float = DEFAULT_STEP_TOLERANCE
    divergence_factor: float = DEFAULT_DIVERGENCE_FACTOR

    @classmethod
    def checked(cls, max_iterations=DEFAULT_MAX_ITERATIONS, step_tolerance=DEFAULT_STEP_TOLERANCE,
                divergence_factor=DEFAULT_DIVERGENCE_FACTOR) -> "IdentificationOptions":
        if isinstance(max_iterations, bool) or not isinstance(max_iterations, (int, np.integer)) or max_iterations < 1:
            raise JaxcalInputError(f"max_iterations must be an integer >= 1, got {max_iterations!r}")
        if not step_tolerance >= 0:
            raise JaxcalInputError(f"step_tolerance must be >= 0 (m or rad), got {step_tolerance!r}")
        if not divergence_factor > 1:
            raise JaxcalInputError(f"divergence_factor must be > 1, got {divergence_factor!r}")
        # The tolerances as arrays: data of the compiled loop, not a new program for each value.
        return cls(int(max_iterations), np.float64(step_tolerance), np.float64(divergence_factor))


def _step_size(problem, step):
    return jnp.max(jnp.abs(step.step / problem.column_scale))


def _pose_weights(problem, linearisation):
    row_weights = problem.data.row_weights
    if problem.robust is None:
        return (row_weights > 0).astype(linearisation.residual.dtype)
    return data_residual_weights(problem.robust, linearisation.residual, row_weights, problem.measurement.dof)


def _solve(problem, solver, linearisation, weights, x):
    """``(step, weighted residual norm)`` of the linearisation under the robust weights."""
    if problem.robust is None:
        jacobian, residual = linearisation.jacobian, linearisation.residual
    else:
        jacobian, residual = reweighted(linearisation.jacobian, linearisation.residual, weights, problem.measurement.dof)
    return solver.solve(jacobian, residual, x), jnp.linalg.norm(residual)


def _keep_going(problem, state, options):
    max_iterations, step_tolerance, _ = options
    size = _step_size(problem, state.step)
    return (state.broke_down == _RUNNING) & (state.k < max_iterations) & (size > step_tolerance) & jnp.isfinite(size)


def _next_point(problem, state, options):
    """Where the next linearisation is: the updated iterate, or the accepted one of a lane that
    has stopped (under vmap the loop runs every lane until the last one stops; a stopped lane
    linearises at its accepted iterate, where forward kinematics converges at once from its
    configurations, not again at a point where it failed)."""
    return jnp.where(_keep_going(problem, state, options), state.x + state.step.step, state.x)


def _begin(problem, solver, options):
    """``(state, keep going, next point)`` at the problem's start."""
    max_iterations = options[0]
    initial = problem.initial
    weights0 = _pose_weights(problem, initial)
    step0, norm0 = _solve(problem, solver, initial, weights0, problem.start)
    start_broke = jnp.where(
        ~initial.converged, _KINEMATICS_FAILED, jnp.where(jnp.isfinite(norm0), _RUNNING, _DIVERGED)
    ).astype(jnp.int32)
    state = _State(
        x=problem.start,
        linearisation=initial,
        step=step0,
        norm=norm0,
        k=jnp.asarray(0, dtype=jnp.int32),
        broke_down=start_broke,
        best_x=problem.start,
        best_norm=norm0,
        best_step=step0,
        residual_history=jnp.full(max_iterations + 1, jnp.nan, dtype=norm0.dtype).at[0].set(norm0),
        step_history=jnp.full(max_iterations, jnp.nan, dtype=norm0.dtype),
        weights=weights0,
        best_weights=weights0,
        initial_step=step0,
        initial_norm=norm0,
    )
    return state, _keep_going(problem, state, options), _next_point(problem, state, options)


def _advance(problem, solver, options, state, x, linearisation):
    """``(state, keep going, next point)`` after the update to ``x``, linearised there."""
    _, _, divergence_factor = options
    step, norm = _solve(problem, solver, linearisation, state.weights, x)
    weights = state.weights
    if problem.robust is not None:
        # Settled under the weights in force: re-weight from this iterate, solve again.
        settle = _step_size(problem, step) <= REWEIGHT_TOLERANCE
        weights = jnp.where(settle, _pose_weights(problem, linearisation), state.weights)
        again, again_norm = _solve(problem, solver, linearisation, weights, x)
        step = jax.tree_util.tree_map(lambda a, b: jnp.where(settle, a, b), again, step)
        norm = jnp.where(settle, again_norm, norm)
    kinematics_failed = ~linearisation.converged
    blew_up = ~jnp.isfinite(norm) | (norm > divergence_factor * state.initial_norm)
    broke_down = jnp.where(kinematics_failed, _KINEMATICS_FAILED, jnp.where(blew_up, _DIVERGED, _RUNNING)).astype(jnp.int32)
    accept = broke_down == _RUNNING
    better = accept & (norm < state.best_norm)

    def choose(condition, new, old):
        return jax.tree_util.tree_map(lambda a, b: jnp.where(condition, a, b), new, old)

    k = state.k + accept.astype(jnp.int32)
    state = _State(
        x=jnp.where(accept, x, state.x),
        linearisation=choose(accept, linearisation, state.linearisation),
        step=choose(accept, step, state.step),
        norm=jnp.where(accept, norm, state.norm),
        k=k,
        broke_down=broke_down,
        best_x=jnp.where(better, x, state.best_x),
        best_norm=jnp.where(better, norm, state.best_norm),
        best_step=choose(better, step, state.best_step),
        residual_history=jnp.where(accept, state.residual_history.at[k].set(norm), state.residual_history),
        step_history=jnp.where(
            accept, state.step_history.at[state.k].set(_step_size(problem, state.step)), state.step_history
        ),
        weights=jnp.where(accept, weights, state.weights),
        best_weights=jnp.where(better, weights, state.best_weights),
        initial_step=state.initial_step,
        initial_norm=state.initial_norm,
    )
    return state, _keep_going(problem, state, options), _next_point(problem, state, options)


def _finish(problem, state, options) -> "IdentificationResult":
    step_tolerance = options[1]
    size = _step_size(problem, state.step)
    converged = (state.broke_down == _RUNNING) & (size <= step_tolerance)
    status = RESULTS.where(
        converged,
        RESULTS.converged,
        RESULTS.where(
            state.broke_down == _KINEMATICS_FAILED,
            RESULTS.kinematics_failed,
            RESULTS.where(
                (state.broke_down == _DIVERGED) | ~jnp.isfinite(size), RESULTS.diverged, RESULTS.max_iterations
            ),
        ),
    )
    x = jnp.where(converged, state.x, state.best_x)
    final = jax.tree_util.tree_map(lambda a, b: jnp.where(converged, a, b), state.step, state.best_step)
    return IdentificationResult(
        params=problem.parameters(x),
        coordinates=x,
        status=status,
        iterations=state.k,
        residual_history=state.residual_history,
        step_history=state.step_history,
        initial_residual_norm=state.initial_norm,
        final_residual_norm=jnp.where(converged, state.norm, state.best_norm),
        initial=state.initial_step,
        final=final,
        pose_weights=jnp.where(converged, state.weights, state.best_weights),
    )


@program
def identification_loop(problem, solver, options: IdentificationOptions) -> "IdentificationResult":
    """The identification of ``problem`` with ``solver`` in one compiled program, the loop a
    ``lax.while_loop`` (what :func:`identify` runs under a trace, without the argument
    checks): jit- and vmap-compatible."""
    state, _, _ = _begin(problem, solver, options)

    def body(state):
        x = _next_point(problem, state, options)
        state, _, _ = _advance(problem, solver, options, state, x, problem.linearise(x, state.linearisation.configurations))
        return state

    state = jax.lax.while_loop(lambda state: _keep_going(problem, state, options), body, state)
    return _finish(problem, state, options)


# The same identification with the loop on the host: each update one call of the problem's
# compiled Jacobian program (the one that built its start: by far its largest program, 3-5 s
# to compile on the tracker) and one of a small update program, instead of one loop program
# that compiles the Jacobian again. ``axes`` = (the problem's, the solver's) vmap axes (0 or
# None each), or None unbatched; the state, points and rows of a batch have a leading lane axis.


def _mapped(fn, axes, *rest):
    return fn if axes is None else eqx.filter_vmap(fn, in_axes=(*axes, *rest))


def _with_parameters(problem, outcome):
    state, going, x = outcome
    return state, going, x, problem.parameters(x)


@program
def _begin_program(problem, solver, options, axes):
    return _mapped(lambda p, s: _with_parameters(p, _begin(p, s, options)), axes)(problem, solver)


def _advance_lane(problem, solver, options, state, x, rows):
    """:func:`_advance` where the lane keeps going; the state as it was where it has stopped
    (what ``lax.while_loop`` does to the stopped lanes of a batch)."""
    going = _keep_going(problem, state, options)
    new, _, _ = _advance(problem, solver, options, state, x, problem.linearisation_from_rows(x, rows))
    state = jax.tree_util.tree_map(lambda a, b: jnp.where(going, a, b), new, state)
    return _with_parameters(problem, (state, _keep_going(problem, state, options), _next_point(problem, state, options)))


@program
def _advance_program(problem, solver, options, state, x, rows, axes):
    return _mapped(lambda p, s, st, y, r: _advance_lane(p, s, options, st, y, r), axes, 0, 0, 0)(
        problem, solver, state, x, rows
    )


@program
def _finish_program(problem, state, options, axes):
    return _mapped(lambda p, st: _finish(p, st, options), None if axes is None else axes[:1], 0)(problem, state)


@program
def _rows_of_lanes(problem, params, configurations, problem_axis):
    return eqx.filter_vmap(lambda p, q, c: p.rows_at(q, c), in_axes=(problem_axis, 0, 0))(problem, params, configurations)


def is_traced(*trees) -> bool:
    """Whether any leaf of ``trees`` is a tracer (the call is inside jit, vmap or grad)."""
    return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(trees))


def host_loop_identification(problem, solver, options: IdentificationOptions, axes=None) -> "IdentificationResult":
    """:func:`identification_loop` (vmapped over ``axes``, see above) with its loop on the host:
    the same iterates, updates and result, for concrete arguments."""
    state, going, x, params = _begin_program(problem, solver, options, axes)
    while np.any(np.asarray(going)):
        configurations = state.linearisation.configurations
        if axes is None:
            rows = problem.rows_at(params, configurations)
        else:
            rows = _rows_of_lanes(problem, params, configurations, axes[0])
        state, going, x, params = _advance_program(problem, solver, options, state, x, rows, axes)
    return _finish_program(problem, state, options, axes)


def raise_if_failed(result: IdentificationResult, what: str = "identification") -> IdentificationResult:
    """``result``, where it converged; else raise :class:`jaxcal.IdentificationError` carrying
    it. Traced (under ``jit`` or ``vmap``), the check goes into the program with
    ``eqx.error_if``: the call raises when the program runs, with the message and without the
    result."""
    if isinstance(result.iterations, jax.core.Tracer):
        return eqx.error_if(result, jnp.any(~result.converged),
                            f"{what} did not converge (throw=True; run it with throw=False for its status)")
    if np.ndim(result.iterations) != 0:
        raise JaxcalInputError("throw=True applies to one identification, not to a batch: pass throw=False")
    if not bool(result.converged):
        name = str(status_names(result.status))
        raise IdentificationError(
            f"{what} ended with {name}: {RESULTS[result.status]} (after {int(result.iterations)} "
            f"updates; condition number at the start {float(result.initial.condition_number):.3g})",
            result,
        )
    return result


def identify(
    problem: CalibrationProblem,
    method,
    parameter=None,
    *,
    max_iterations: int = DEFAULT_MAX_ITERATIONS,
    step_tolerance: float = DEFAULT_STEP_TOLERANCE,
    divergence_factor: float = DEFAULT_DIVERGENCE_FACTOR,
    throw: bool = False,
) -> IdentificationResult:
    """Identify the parameters of ``problem`` with ``method``; see the module docstring.

    **Arguments:**

    - `problem`: a :class:`jaxcal.CalibrationProblem`.
    - `method`: ``"ls"``, ``"re"`` (ridge) or ``"tsvd"`` (the names of :data:`jaxcal.METHODS`,
      as :func:`jaxcal.calibrate` takes them), or a solver object of
      :mod:`jaxcal.internal` (``LeastSquares()``, ``Ridge(mu)``, ``TruncatedSVD(k)``, one
      entry of a stack) for those who compose their own.
    - `parameter`: the method's parameter, with a method name: the ridge parameter ``mu``
      (dimensionless, >= 0) or the truncation rank ``k``; none for ``"ls"``. May be traced.
    - `max_iterations`, `step_tolerance` (m or rad), `divergence_factor`: stopping rules.
    - `throw`: raise :class:`jaxcal.IdentificationError` unless it converged. Off by default:
      non-convergence is a result, reported by ``status`` with every diagnostic. Under ``jit``
      or ``vmap`` the check is part of the program (``eqx.error_if``): the call raises when it
      runs, without the result.

    Jit- and vmap-compatible.
    """
    options = IdentificationOptions.checked(max_iterations, step_tolerance, divergence_factor)
    solver = as_stacked(solver_for(method, parameter))
    if is_traced(problem, solver):
        result = identification_loop(problem, solver, options)
    else:
        result = host_loop_identification(problem, solver, options)
    if throw:
        result = raise_if_failed(result)
    return result
