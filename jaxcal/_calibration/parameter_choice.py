"""Choosing the ridge parameter ``mu`` or the truncation rank ``k`` without trial and error.

The SVD rules look at the problem linearised at a *pilot* identification (TSVD at the
numerical rank at the start, :func:`pilot`), in the coordinates its last iteration left: singular
values ``s``, ``U^T r``, ``V^T x`` and the residual norm (:class:`jaxcal.internal.LinearStep`). With
``x`` the regularised deviation at the pilot, the problem ``min |J (x' - x) - r|^2 + mu |x'|^2``
linearised there is a standard one in ``x'`` with right-hand side ``r + J x``, whose SVD
coordinates are ``beta = U^T r + s V^T x``, and whose part outside the range of ``J`` is that of
``r``. Linearising at the pilot rather than at the start keeps the nonlinearity of the first
step (which can exceed the noise when the geometric errors are large) out of the rules. For
every grid value, with the solver's own filter factors ``f`` (:meth:`jaxcal.internal.AbstractSolver.filter_factors`):

- residual norm^2 ``rho = sum((1 - f)^2 beta^2) + |r_perp|^2``;
- solution norm^2 ``eta = sum((f beta / s)^2)``;
- effective number of parameters ``sum(f)``.

Rules (Hansen, *Rank-Deficient and Discrete Ill-Posed Problems*, 1998, ch. 7):

- ``gcv``: minimise the generalised cross-validation function ``rho / (m - sum(f))^2``;
- ``lcurve``: the corner of the L-curve ``(log sqrt(rho), log sqrt(eta))``, taken as its
  point nearest the lower-left corner of the (unit-scaled) bounding box;
- ``discrepancy``: Morozov's discrepancy principle with the known noise: the most regularised
  grid value whose residual does not exceed the noise, ``rho <= tau^2 m``; ``tau = 1.05``
  leaves room for the spread of the noise's own norm (``m`` rows of unit variance give
  ``|noise|^2 = m +- sqrt(2 m)``);
- ``holdout``: validation on held-out poses (every ``HOLDOUT_EVERY``-th), which needs the full
  nonlinear identification of the training poses for every grid value (one vmapped sweep).

No rule may pick a truncation rank above the numerical rank at the start: those directions
are rounding noise, and keeping them is exactly the least-squares failure.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .batch import sweep
from .._core.errors import JaxcalInputError
from .identify import IdentificationResult, identify
from .._measurement.prediction import predict_measurements
from .methods import RULES, check_method, check_rule, default_grid, make_solver
from .._identification.problem import CalibrationProblem
from .solvers import TruncatedSVD
from .._core.programs import program

#: The ``holdout`` rule validates on every ``HOLDOUT_EVERY``-th pose.
HOLDOUT_EVERY = 4
#: The discrepancy principle's safety factor.
DISCREPANCY_TAU = 1.05


def spectral_curves(singular_values, beta, outside, filter_factors):
    """``(rho, eta, effective)`` (G,) each, from the singular values ``s`` (n,),
    ``beta = U^T r`` (n,), ``outside = |r_perp|^2`` and filter factors (G, n)."""
    f = filter_factors
    rho = jnp.sum(((1.0 - f) * beta) ** 2, axis=-1) + outside
    inverse_s = jnp.where(singular_values > 0, 1.0 / jnp.where(singular_values > 0, singular_values, 1.0), 0.0)
    eta = jnp.sum((f * beta * inverse_s) ** 2, axis=-1)
    return rho, eta, jnp.sum(f, axis=-1)


def choose_gcv(rho, effective, n_rows):
    """Grid index minimising ``rho / (n_rows - effective)^2``."""
    return jnp.argmin(rho / (n_rows - effective) ** 2)


def choose_lcurve(rho, eta):
    """Grid index of the corner of the log-log L-curve: the point nearest the lower-left
    corner of the curve's bounding box, both log axes scaled to [0, 1]. Unlike the maximum
    of a finite-difference curvature, this holds up on the jagged, discrete curve of TSVD as
    well as on ridge's smooth one."""
    x = 0.5 * jnp.log(rho)
    y = 0.5 * jnp.log(jnp.maximum(eta, 1e-300))

    def unit(v):
        return (v - jnp.min(v)) / jnp.maximum(jnp.max(v) - jnp.min(v), 1e-300)

    return jnp.argmin(unit(x) ** 2 + unit(y) ** 2)


def choose_discrepancy(rho, regularisation_order, n_rows, tau=DISCREPANCY_TAU):
    """Most regularised grid index whose residual ``rho <= tau^2 n_rows``.

    ``regularisation_order`` (G,) ranks the grid from least to most regularised (``mu``
    itself for ridge, ``-k`` for TSVD). Falls back to the least regularised value when no
    grid value fits the noise (the model error then exceeds the noise).
    """
    fits = rho <= tau**2 * n_rows
    score = jnp.where(fits, regularisation_order, -jnp.inf)
    least = jnp.argmin(regularisation_order)
    return jnp.where(jnp.any(fits), jnp.argmax(score), least)


class RuleCurves(eqx.Module):
    """The SVD rules over one grid (a leading axis when batched over pilots).

    **Fields:**

    - `residual_norm`, `solution_norm`, `effective_rank`: (G,) the curves ``sqrt(rho)``,
      ``sqrt(eta)``, ``sum(f)`` (dimensionless).
    - `allowed`: (G,) the grid values a rule may pick.
    - `numerical_rank`: the structural rank the TSVD choices are capped at.
    - `gcv`, `lcurve`, `discrepancy`: the grid index each rule picks.
    """

    residual_norm: jax.Array
    solution_norm: jax.Array
    effective_rank: jax.Array
    allowed: jax.Array
    numerical_rank: jax.Array
    gcv: jax.Array
    lcurve: jax.Array
    discrepancy: jax.Array

    def index(self, rule: str):
        """The grid index the SVD rule ``rule`` picks."""
        if rule not in ("gcv", "lcurve", "discrepancy"):
            raise JaxcalInputError(f"{rule!r} is not an SVD rule (gcv, lcurve, discrepancy)")
        return getattr(self, rule)


@program
def rule_curves(pilot: IdentificationResult, method: str, grid, n_rows) -> RuleCurves:
    """Every SVD rule over ``grid`` for ``method`` (``"re"`` or ``"tsvd"``), on the problem
    linearised at the ``pilot`` identification (see the module docstring). ``n_rows``: the
    measured rows of nonzero weight. Vmaps over pilots."""
    final = pilot.final
    s = final.singular_values
    beta = final.projected_residual + s * final.projected_deviation
    outside = jnp.maximum(pilot.final_residual_norm**2 - final.projected_residual @ final.projected_residual, 0.0)
    filter_factors = jax.vmap(lambda solver: solver.filter_factors(s))(make_solver(method, grid))
    rho, eta, effective = spectral_curves(s, beta, outside, filter_factors)
    # The structural rank, at the start: away from it, a direction that is exactly
    # unidentifiable there is only weakly identifiable, and no better determined.
    s0 = pilot.initial.singular_values
    rank = jnp.sum(s0 > 1e-8 * s0[0])
    allowed = (grid <= rank) if method == "tsvd" else jnp.ones(grid.shape, bool)
    order = grid if method == "re" else -grid
    rho_allowed = jnp.where(allowed, rho, jnp.inf)
    return RuleCurves(
        residual_norm=jnp.sqrt(rho),
        solution_norm=jnp.sqrt(eta),
        effective_rank=effective,
        allowed=allowed,
        numerical_rank=rank,
        gcv=choose_gcv(rho_allowed, effective, n_rows),
        lcurve=choose_lcurve(jnp.where(allowed, rho, jnp.max(rho)), jnp.where(allowed, eta, jnp.min(eta))),
        discrepancy=choose_discrepancy(rho_allowed, jnp.where(allowed, order, jnp.inf), n_rows),
    )


#: A truncation whose gap ratio ``s_k / s_(k+1)`` is below this cuts between nearly equal
#: singular values: the cut, and the result, can move with a small change of the data.
CLEAR_GAP = 2.0


def gap_ratio(singular_values, k: int) -> float:
    """``s_k / s_(k+1)`` of descending singular values (n,) for a truncation at ``k``
    (1-based; inf for ``k = n``): how clear the gap is that TSVD cuts at."""
    s = np.asarray(singular_values)
    if k >= s.size:
        return float("inf")
    return float(s[k - 1] / s[k]) if s[k] > 0 else float("inf")


class ParameterChoice(eqx.Module):
    """Result of :func:`choose_parameter`.

    **Fields:**

    - `method`, `rule`: what chose.
    - `grid`: (G,) the values chosen from.
    - `index`: the grid index chosen; `value`: ``grid[index]`` (a float mu or an int k).
    - `curves`: the :class:`RuleCurves` of the SVD rules (for plots), at the pilot.
    - `pilot`: the pilot :class:`jaxcal.IdentificationResult` the SVD rules read.
    - `gap_ratio`: for TSVD, ``s_k / s_(k+1)`` of the pilot's singular values at the chosen
      k (below :data:`CLEAR_GAP` the cut is not at a gap); None for ridge.
    - `validation_error`: (G,) weighted residual norm on the held-out poses (``holdout``
      only; inf where the identification broke down), else None.
    """

    method: str = eqx.field(static=True)
    rule: str = eqx.field(static=True)
    grid: np.ndarray
    index: int = eqx.field(static=True)
    value: object = eqx.field(static=True)
    curves: RuleCurves
    pilot: IdentificationResult
    gap_ratio: object = eqx.field(static=True, default=None)
    validation_error: object = None


def pilot(problem: CalibrationProblem, **options) -> IdentificationResult:
    """The pilot identification the SVD rules read: TSVD at the problem's numerical rank at
    its start (:meth:`jaxcal.CalibrationProblem.numerical_rank`)."""
    return identify(problem, TruncatedSVD(problem.numerical_rank()), **options)


def holdout_mask(n_poses: int):
    """``(train, validation)`` boolean masks (N,): every ``HOLDOUT_EVERY``-th pose is held out."""
    validation = (np.arange(n_poses) % HOLDOUT_EVERY) == HOLDOUT_EVERY - 1
    return ~validation, validation


def check_holdout(problem: CalibrationProblem):
    """The holdout masks, or a clear error when too few training rows remain."""
    train, validation = holdout_mask(problem.data.n_poses)
    rows = int(np.sum(np.asarray(problem.data.row_weights)[train] > 0)) * problem.measurement.dof
    if rows < problem.n_identified or not validation.any():
        raise JaxcalInputError(
            f"too few poses ({problem.data.n_poses}) for the holdout rule: {int(train.sum())} training "
            f"poses of {problem.measurement.dof} components cannot determine {problem.n_identified} parameters"
        )
    return train, validation


@program
def validation_errors(problem: CalibrationProblem, validation, identified: IdentificationResult):
    """(G,) weighted residual norm on the poses ``validation`` (boolean mask (N,)) of each
    identification of a batch; inf where it did not converge (its best iterate is no
    candidate) or forward kinematics failed."""
    data, measurement = problem.data, problem.measurement
    weights = measurement.weights[None, :] * (data.row_weights * validation)[:, None]

    def one(params):
        prediction, ok = predict_measurements(problem.manipulator, params, data.actuators, measurement)
        error = jnp.linalg.norm((data.measured - prediction) * weights)
        return jnp.where(jnp.all(ok | ~validation) & jnp.isfinite(error), error, jnp.inf)

    errors = jax.vmap(one)(identified.params)
    return jnp.where(identified.converged, errors, jnp.inf)


def choose_parameter(
    problem: CalibrationProblem, method: str, rule: str, grid=None, **options
) -> ParameterChoice:
    """Pick ``mu`` (``method="re"``) or ``k`` (``"tsvd"``) from ``grid`` by ``rule``.

    The SVD rules read the pilot identification (:func:`pilot`); ``holdout`` sweeps the grid
    over the training poses and validates on the others. ``grid`` is :func:`default_grid`
    by default; ``options`` go to the identifications.
    """
    check_method(method, regularised=True)
    check_rule(rule)
    grid = default_grid(method, problem.n_identified) if grid is None else jnp.asarray(grid)
    pilot_result = pilot(problem, **options)
    curves = rule_curves(pilot_result, method, grid, problem.n_rows)
    validation_error = None
    if rule == "holdout":
        train, validation = check_holdout(problem)
        swept = sweep(problem.with_data(problem.data.masked(train)), make_solver(method, grid), **options)
        validation_error = np.asarray(validation_errors(problem, jnp.asarray(validation), swept))
        index = int(np.argmin(validation_error))
    else:
        index = int(curves.index(rule))
    host_grid = np.asarray(grid)
    value = float(host_grid[index]) if method == "re" else int(host_grid[index])
    gap = gap_ratio(pilot_result.final.singular_values, value) if method == "tsvd" else None
    return ParameterChoice(method, rule, host_grid, index, value, curves, pilot_result, gap, validation_error)


__all__ = ["RULES"]
