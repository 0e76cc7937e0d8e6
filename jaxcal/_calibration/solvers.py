"""The linear identification step: least squares, ridge (Tikhonov) and truncated SVD.

Each iteration of identification solves the linearised model ``J dx ~= r`` (``J``: weighted,
column-scaled identification Jacobian, (m, n); ``r``: weighted residual, (m,)). With the thin
SVD ``J = U diag(s) V^T``, the three methods are one formula with three sets of filter factors
``f_i`` (Hansen, *Rank-Deficient and Discrete Ill-Posed Problems*, 1998, ch. 4):

    dx = V diag(f / s) U^T r

- least squares (LS): ``f_i = 1``; solved, as the reference study defines it, by the normal
  equations ``dx = (J^T J)^-1 J^T r``, with no truncation: under rank deficiency it fails, as
  the study found, and the condition number reports why;
- ridge estimation (RE): ``f_i = s_i^2 / (s_i^2 + mu)``, i.e. ``dx = (J^T J + mu I)^-1 J^T r``;
- truncated SVD (TSVD): ``f_i = 1`` for the ``k`` largest singular values, 0 for the rest.

Inside an iterative identification the regularised problem is kept the same at every
iteration: it regularises the total deviation ``x`` of the identified coordinates from their
reference values, not each update, ``min |J dx - r|^2 + mu |x + dx|^2`` for ridge, whose
solution is

    dx = V diag(f / s) U^T r - V diag(1 - f) V^T x,

and the same formula with the TSVD filter factors keeps the discarded directions at their
reference values. At ``x = 0`` it is the plain formula above; without the second term the
iteration would drift, one update after another, to the unregularised least-squares solution.
Least squares (``f = 1``) has no second term.

A solver is a small ``eqx.Module`` holding its parameter as an array, so ``jax.vmap`` over a
stack of solvers sweeps a whole grid of ``mu`` or ``k`` in one compiled call.
"""

import abc
import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._core.arrays import device_array
from .._core.errors import JaxcalInputError


class LinearStep(eqx.Module):
    """Result of one linear solve.

    **Fields:**

    - `step`: (n,) the update of the identified coordinates.
    - `filter_factors`: (n,) ``f_i`` per singular value (descending order).
    - `singular_values`: (n,) of ``J``, descending.
    - `condition_number`: ``s_max / s_min`` of ``J`` (inf when ``s_min = 0``).
    - `effective_rank`: ``sum(f_i)``, the trace of the resolution matrix.
    - `projected_residual`: (n,) ``U^T r``, the residual in the left singular basis.
    - `projected_deviation`: (n,) ``V^T x``, the regularised deviation in the right singular
      basis. With the residual norm these give the whole linearised problem in its SVD
      coordinates, which is what the parameter-choice rules read.
    - `right_singular_vectors`: (n, n) ``V^T`` (rows: right singular vectors), for the
      uncertainty and the bias of the estimate.
    """

    step: jax.Array
    filter_factors: jax.Array
    singular_values: jax.Array
    condition_number: jax.Array
    effective_rank: jax.Array
    projected_residual: jax.Array
    projected_deviation: jax.Array
    right_singular_vectors: jax.Array


def _singular_projection(jacobian, residual):
    """``(s, U^T r, V^T)`` of the thin SVD ``J = U diag(s) V^T`` of ``jacobian`` (m, n).

    Where ``m > n``, from a QR factorisation of ``[J | r]`` (Householder, Q never formed: its
    last column gives ``Q^T r``) and the SVD of the small triangle ``R = U_R diag(s) V^T``, so
    that ``U = Q U_R`` and ``U^T r = U_R^T Q^T r``. LAPACK's SVD of a tall matrix takes the same
    QR first, and then forms ``U``, which the step never needs: 64 of the W3 shape (1000 x 33)
    in 22 ms against 60 ms (``python -m benchmarks``).
    """
    m, n = jacobian.shape[-2:]
    if m <= n:
        u, s, vt = jnp.linalg.svd(jacobian, full_matrices=False)
        return s, u.T @ residual, vt
    householder, _ = jnp.linalg.qr(jnp.concatenate([jacobian, residual[:, None]], axis=1), mode="raw")
    triangle = jnp.triu(householder.T[:n, :])  # (n, n + 1): R, then Q^T r
    u, s, vt = jnp.linalg.svd(triangle[:, :n])
    return s, u.T @ triangle[:, n], vt


def _filtered_step(jacobian, residual, deviation, filter_factors_of) -> LinearStep:
    if deviation is None:
        deviation = jnp.zeros(jacobian.shape[-1], jacobian.dtype)
    s, beta, vt = _singular_projection(jacobian, residual)
    f = filter_factors_of(s)
    gain = jnp.where(s > 0, f / jnp.where(s > 0, s, 1.0), 0.0)
    projected_deviation = vt @ deviation
    step = vt.T @ (gain * beta - (1.0 - f) * projected_deviation)
    condition = jnp.where(s[-1] > 0, s[0] / s[-1], jnp.inf)
    return LinearStep(step, f, s, condition, jnp.sum(f), beta, projected_deviation, vt)


def _normal_equations(jacobian, residual):
    gram = jacobian.T @ jacobian
    # An exactly zero column (a parameter masked out of the problem) gets a zero step, not a
    # singular system.
    held = jnp.diag(gram) == 0
    return jnp.linalg.solve(gram + jnp.diag(held.astype(gram.dtype)), jacobian.T @ residual)


class AbstractSolver(eqx.Module):
    """A linear identification step, defined by its filter factors (see the module docstring)."""

    @abc.abstractmethod
    def filter_factors(self, singular_values):
        """(n,) filter factors for singular values (n,), descending."""

    @abc.abstractmethod
    def solve(self, jacobian, residual, deviation=None) -> LinearStep:
        """Solve ``jacobian (m, n) @ dx ~= residual (m,)`` regularising ``deviation + dx``
        (``deviation`` (n,): the current total deviation from the reference; zero by
        default). ``m >= n``."""


class LeastSquares(AbstractSolver):
    """Ordinary least squares by the normal equations, ``(J^T J)^-1 J^T r``. No parameter."""

    def filter_factors(self, singular_values):
        return jnp.ones_like(singular_values)

    def solve(self, jacobian, residual, deviation=None) -> LinearStep:
        diagnostics = _filtered_step(jacobian, residual, deviation, self.filter_factors)
        return eqx.tree_at(lambda s: s.step, diagnostics, _normal_equations(jacobian, residual))


class Ridge(AbstractSolver):
    """Ridge estimation (Tikhonov), ``(J^T J + mu I)^-1 J^T r``.

    **Arguments:**

    - `ridge_parameter`: ``mu >= 0``, in the units of ``J^T J`` (dimensionless for jaxcal's
      weighted, column-normalised Jacobian, whose columns have unit norm). A scalar, or a
      (G,) array for a grid swept with ``jax.vmap``.
    """

    ridge_parameter: jax.Array

    def __init__(self, ridge_parameter):
        self.ridge_parameter = device_array(ridge_parameter, jnp.float64)

    def filter_factors(self, singular_values):
        s2 = singular_values**2
        return s2 / (s2 + self.ridge_parameter)

    def solve(self, jacobian, residual, deviation=None) -> LinearStep:
        return _filtered_step(jacobian, residual, deviation, self.filter_factors)


class TruncatedSVD(AbstractSolver):
    """Truncated SVD: keep the ``truncation_rank`` largest singular values.

    **Arguments:**

    - `truncation_rank`: integer ``k`` in ``[0, n]``; a scalar or a (G,) array for a grid.
    """

    truncation_rank: jax.Array

    def __init__(self, truncation_rank):
        self.truncation_rank = device_array(truncation_rank, jnp.int32)

    def filter_factors(self, singular_values):
        index = jnp.arange(singular_values.shape[-1])
        return (index < self.truncation_rank).astype(singular_values.dtype)

    def solve(self, jacobian, residual, deviation=None) -> LinearStep:
        return _filtered_step(jacobian, residual, deviation, self.filter_factors)


#: Method codes of a :class:`StackedSolver`.
LEAST_SQUARES, RIDGE, TRUNCATED_SVD = 0, 1, 2


class StackedSolver(AbstractSolver):
    """A stack of least-squares, ridge and truncated-SVD solvers in one pytree.

    One vmapped identification over a ``StackedSolver`` runs any mix of methods and parameters
    in a single compiled program (see :func:`stack_solvers`), where separate stacks of
    :class:`Ridge` and :class:`TruncatedSVD` would compile one program each. Each entry
    behaves exactly like the solver it was made from.

    **Fields:**

    - `method`: (G,) ``LEAST_SQUARES``, ``RIDGE`` or ``TRUNCATED_SVD``.
    - `ridge_parameter`: (G,) ``mu`` of the ridge entries (ignored by the others).
    - `truncation_rank`: (G,) ``k`` of the truncated-SVD entries (ignored by the others).
    - `has_least_squares`: whether any entry is least squares (static). Under ``vmap`` every
      entry evaluates both branches, so a stack without least squares skips its
      normal-equations solve altogether; a mixed stack pays it for every entry (about 2 % of
      an identification pass: a 33 x 33 solve beside the Jacobian and the SVD).
    """

    method: jax.Array
    ridge_parameter: jax.Array
    truncation_rank: jax.Array
    has_least_squares: bool = eqx.field(static=True, default=True)

    def filter_factors(self, singular_values):
        ridge = Ridge(self.ridge_parameter).filter_factors(singular_values)
        truncated = TruncatedSVD(self.truncation_rank).filter_factors(singular_values)
        ones = jnp.ones_like(singular_values)
        return jnp.where(self.method == RIDGE, ridge, jnp.where(self.method == TRUNCATED_SVD, truncated, ones))

    def solve(self, jacobian, residual, deviation=None) -> LinearStep:
        step = _filtered_step(jacobian, residual, deviation, self.filter_factors)
        if not self.has_least_squares:
            return step
        normal = _normal_equations(jacobian, residual)
        return eqx.tree_at(lambda s: s.step, step, jnp.where(self.method == LEAST_SQUARES, normal, step.step))


def as_stacked(solver: AbstractSolver) -> StackedSolver:
    """``solver`` as a :class:`StackedSolver` of the same parameter shape (a scalar for one
    solver) that can also take the least-squares branch: every method and parameter then runs
    in one compiled identification program (the method is data, not a type). Entry by entry
    the same numbers as the solver it was made from."""
    if isinstance(solver, StackedSolver):
        return dataclasses.replace(solver, has_least_squares=True)
    if isinstance(solver, LeastSquares):
        shape, code = (), LEAST_SQUARES
    elif isinstance(solver, Ridge):
        shape, code = jnp.shape(solver.ridge_parameter), RIDGE
    elif isinstance(solver, TruncatedSVD):
        shape, code = jnp.shape(solver.truncation_rank), TRUNCATED_SVD
    else:
        raise JaxcalInputError(
            f"cannot run a {type(solver).__name__}; only LeastSquares, Ridge, TruncatedSVD and StackedSolver"
        )
    ridge = solver.ridge_parameter if code == RIDGE else np.zeros(shape)
    rank = solver.truncation_rank if code == TRUNCATED_SVD else np.zeros(shape, np.int32)
    return StackedSolver(
        device_array(np.full(shape, code), jnp.int32), device_array(ridge, jnp.float64), device_array(rank, jnp.int32), True
    )


def _entries(solver) -> tuple:
    """``(size, method codes, ridge parameters, truncation ranks)`` of one solver or stack."""
    if isinstance(solver, StackedSolver):
        return solver.method.size, solver.method, solver.ridge_parameter, solver.truncation_rank
    if isinstance(solver, LeastSquares):
        return 1, jnp.full(1, LEAST_SQUARES, jnp.int32), jnp.zeros(1), jnp.zeros(1, jnp.int32)
    if isinstance(solver, Ridge):
        size = solver.ridge_parameter.size
        return size, jnp.full(size, RIDGE, jnp.int32), solver.ridge_parameter.reshape(-1), jnp.zeros(size, jnp.int32)
    if isinstance(solver, TruncatedSVD):
        size = solver.truncation_rank.size
        return size, jnp.full(size, TRUNCATED_SVD, jnp.int32), jnp.zeros(size), solver.truncation_rank.reshape(-1)
    raise JaxcalInputError(
        f"cannot stack a {type(solver).__name__}; only LeastSquares, Ridge, TruncatedSVD and StackedSolver"
    )


def stack_solvers(solvers) -> StackedSolver:
    """One :class:`StackedSolver` (G,) from a sequence of solvers, each a single solver or a
    stack (``Ridge(grid)``), in order: ``stack_solvers([LeastSquares(), Ridge(mus),
    TruncatedSVD(ks)])`` has ``1 + len(mus) + len(ks)`` entries."""
    parts = [_entries(solver) for solver in solvers]
    if not parts:
        raise JaxcalInputError("stack_solvers needs at least one solver")
    method = jnp.concatenate([p[1] for p in parts])
    has_least_squares = any(
        isinstance(s, LeastSquares) or (isinstance(s, StackedSolver) and s.has_least_squares) for s in solvers
    )
    return StackedSolver(
        method,
        jnp.concatenate([p[2] for p in parts]).astype(jnp.float64),
        jnp.concatenate([p[3] for p in parts]).astype(jnp.int32),
        has_least_squares,
    )


def stack_size(solver) -> int:
    """Number of entries of a solver stack (1 for a single solver of scalar parameter)."""
    return _entries(solver)[0]
