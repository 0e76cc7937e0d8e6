"""The linear identification step: least squares, ridge (Tikhonov) and truncated SVD.

Each iteration of identification solves the linearised model ``J dp ~= r`` (``J``: weighted,
column-scaled identification Jacobian, (m, n); ``r``: weighted residual, (m,)). With the thin
SVD ``J = U diag(s) V^T``, ridge and truncated SVD are the same formula with different filter
factors ``f_i`` (Hansen, *Rank-Deficient and Discrete Ill-Posed Problems*, 1998, ch. 4):

    dp = V diag(f / s) U^T r

- least squares (LS): ``f_i = 1``, solved as the reference study defines it, by the normal
  equations ``dp = (J^T J)^-1 J^T r``, with no truncation: under rank deficiency it fails, as
  the study found, and the condition number reports why;
- ridge estimation (RE): ``f_i = s_i^2 / (s_i^2 + mu)``, i.e. ``dp = (J^T J + mu I)^-1 J^T r``;
- truncated SVD (TSVD): ``f_i = 1`` for the ``k`` largest singular values, 0 for the rest.

Inside an iterative identification the regularised problem is kept the same at every
iteration: it regularises the total deviation ``x`` of the parameters from their starting
values, not each update, ``min |J dp - r|^2 + mu |x + dp|^2`` for ridge, whose solution is

    dp = V diag(f / s) U^T r - V diag(1 - f) V^T x,

and the same formula with the TSVD filter factors keeps the discarded directions at their
starting values. At the first iteration (``x = 0``) it is the plain formula above; without
the second term the iteration would drift, one update after another, to the unregularised
least-squares solution. Least squares (``f = 1``) has no second term.

A solver is a small ``eqx.Module`` holding its parameter as an array, so ``jax.vmap`` over a
stack of solvers sweeps a whole grid of ``mu`` or ``k`` in one compiled call.
"""

import abc

import equinox as eqx
import jax
import jax.numpy as jnp


class LinearStep(eqx.Module):
    """Result of one linear solve.

    **Fields:**

    - `step`: (n,) the parameter update.
    - `filter_factors`: (n,) ``f_i`` per singular value (descending order).
    - `singular_values`: (n,) of ``J``, descending.
    - `condition_number`: ``s_max / s_min`` of ``J`` (inf when ``s_min = 0``).
    - `effective_rank`: ``sum(f_i)``, the trace of the resolution matrix.
    - `projected_residual`: (n,) ``U^T r``, the residual in the left singular basis.
    - `projected_deviation`: (n,) ``V^T x``, the regularised deviation in the right singular
      basis (zero without one). With the residual norm these give the whole linearised
      problem in its SVD coordinates, which is what the parameter-choice rules read.
    """

    step: jax.Array
    filter_factors: jax.Array
    singular_values: jax.Array
    condition_number: jax.Array
    effective_rank: jax.Array
    projected_residual: jax.Array
    projected_deviation: jax.Array


def _condition(s):
    return jnp.where(s[-1] > 0, s[0] / s[-1], jnp.inf)


def filtered_solution(u, s, vt, residual, filter_factors):
    """``V diag(f / s) U^T r`` for the thin SVD ``(u, s, vt)``; zero singular values drop out."""
    coefficients = jnp.where(s > 0, filter_factors / jnp.where(s > 0, s, 1.0), 0.0)
    return vt.T @ (coefficients * (u.T @ residual))


class AbstractSolver(eqx.Module):
    """A linear identification step defined by its filter factors."""

    @abc.abstractmethod
    def filter_factors(self, singular_values):
        """(n,) filter factors for singular values (n,), descending."""

    def solve(self, jacobian, residual, deviation=None) -> LinearStep:
        """Solve ``jacobian (m, n) @ dp ~= residual (m,)``, regularising ``deviation + dp``.

        ``deviation`` (n,) is the current total deviation from the starting parameters (zero
        by default); see the module docstring. Needs ``m >= n``.
        """
        u, s, vt = jnp.linalg.svd(jacobian, full_matrices=False)
        f = self.filter_factors(s)
        step = filtered_solution(u, s, vt, residual, f)
        projected_deviation = jnp.zeros_like(s) if deviation is None else vt @ deviation
        step = step - vt.T @ ((1.0 - f) * projected_deviation)
        return LinearStep(step, f, s, _condition(s), jnp.sum(f), u.T @ residual, projected_deviation)


class LeastSquares(AbstractSolver):
    """Ordinary least squares by the normal equations, ``(J^T J)^-1 J^T r``. No parameter."""

    def filter_factors(self, singular_values):
        return jnp.ones_like(singular_values)

    def solve(self, jacobian, residual, deviation=None) -> LinearStep:
        svd = AbstractSolver.solve(self, jacobian, residual, deviation)  # for the diagnostics
        # Nothing is regularised (f = 1): the deviation does not enter the step.
        step = jnp.linalg.solve(jacobian.T @ jacobian, jacobian.T @ residual)
        return eqx.tree_at(lambda linear: linear.step, svd, step)


class Ridge(AbstractSolver):
    """Ridge estimation (Tikhonov), ``(J^T J + mu I)^-1 J^T r``.

    **Arguments:**

    - `ridge_parameter`: ``mu >= 0``, in the units of ``J^T J`` (dimensionless for jaxcal's
      weighted, column-normalised Jacobian, whose columns have unit norm). A scalar, or a
      (G,) array for a grid swept with ``jax.vmap``.
    """

    ridge_parameter: jax.Array

    def __init__(self, ridge_parameter):
        self.ridge_parameter = jnp.asarray(ridge_parameter, dtype=jnp.float64)

    def filter_factors(self, singular_values):
        s2 = singular_values**2
        return s2 / (s2 + self.ridge_parameter)


class TruncatedSVD(AbstractSolver):
    """Truncated SVD: keep the ``truncation_rank`` largest singular values.

    **Arguments:**

    - `truncation_rank`: integer ``k`` in ``[0, n]``; a scalar or a (G,) array for a grid.
    """

    truncation_rank: jax.Array

    def __init__(self, truncation_rank):
        self.truncation_rank = jnp.asarray(truncation_rank, dtype=jnp.int32)

    def filter_factors(self, singular_values):
        index = jnp.arange(singular_values.shape[0])
        return (index < self.truncation_rank).astype(singular_values.dtype)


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
    """

    method: jax.Array
    ridge_parameter: jax.Array
    truncation_rank: jax.Array

    def filter_factors(self, singular_values):
        ridge = Ridge(self.ridge_parameter).filter_factors(singular_values)
        truncated = TruncatedSVD(self.truncation_rank).filter_factors(singular_values)
        ones = jnp.ones_like(singular_values)
        return jnp.where(self.method == RIDGE, ridge, jnp.where(self.method == TRUNCATED_SVD, truncated, ones))

    def solve(self, jacobian, residual, deviation=None) -> LinearStep:
        regularised = AbstractSolver.solve(self, jacobian, residual, deviation)
        # Least squares by its own normal equations, as LeastSquares solves it.
        normal = jnp.linalg.solve(jacobian.T @ jacobian, jacobian.T @ residual)
        step = jnp.where(self.method == LEAST_SQUARES, normal, regularised.step)
        return eqx.tree_at(lambda linear: linear.step, regularised, step)


def stack_solvers(solvers) -> StackedSolver:
    """One :class:`StackedSolver` (G,) from a sequence of solvers, each a single solver or a
    stack (``Ridge(grid)``), in order: ``stack_solvers([LeastSquares(), Ridge(mus),
    TruncatedSVD(ks)])`` has ``1 + len(mus) + len(ks)`` entries."""
    methods, ridge, rank = [], [], []
    for solver in solvers:
        if isinstance(solver, StackedSolver):
            methods.append(solver.method), ridge.append(solver.ridge_parameter), rank.append(solver.truncation_rank)
            continue
        if isinstance(solver, LeastSquares):
            size, code = 1, LEAST_SQUARES
        elif isinstance(solver, Ridge):
            size, code = solver.ridge_parameter.size, RIDGE
        elif isinstance(solver, TruncatedSVD):
            size, code = solver.truncation_rank.size, TRUNCATED_SVD
        else:
            raise TypeError(f"cannot stack a {type(solver).__name__}; only LeastSquares, Ridge and TruncatedSVD")
        methods.append(jnp.full(size, code, jnp.int32))
        ridge.append(solver.ridge_parameter.reshape(-1) if code == RIDGE else jnp.zeros(size))
        rank.append(solver.truncation_rank.reshape(-1) if code == TRUNCATED_SVD else jnp.zeros(size, jnp.int32))
    return StackedSolver(jnp.concatenate(methods), jnp.concatenate(ridge).astype(jnp.float64),
                         jnp.concatenate(rank).astype(jnp.int32))
