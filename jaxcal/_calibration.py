"""Calibration as a user runs it: choose the solver parameter, identify, sweep whole grids.

- :func:`sweep` runs the iterative identification for a whole stack of solvers (a grid of
  ``mu`` or ``k``) in one compiled, vmapped call.
- :func:`choose_parameter` picks ``mu`` or ``k`` from a grid by one of the rules of
  :mod:`jaxcal._parameter_choice`.
- :func:`calibrate` does both and returns the identification with its diagnostics.
- :func:`compare_rules` (simulation only) measures how close each rule comes to the grid
  value with the smallest true output error.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._errors import JaxcalInputError
from ._evaluation import output_errors
from ._identifiability import RANK_RTOL
from ._identification import (
    IdentificationResult,
    _weighted_problem,
    base_parameter_indices,
    identify,
)
from ._jacobian import predict_measurements
from ._manipulator import AbstractManipulator, flatten_parameters
from ._measurement import Measurement
from ._parameter_choice import (
    RULES,
    choose_discrepancy,
    choose_gcv,
    choose_lcurve,
    linearised_curves,
    ridge_filter_grid,
    tsvd_filter_grid,
)
from ._simulation import CalibrationData
from ._solvers import LeastSquares, Ridge, TruncatedSVD

METHODS = ("ls", "re", "tsvd")

#: Default ridge grid: 64 log-spaced values of the dimensionless mu (unit-norm columns).
DEFAULT_RIDGE_GRID = tuple(np.logspace(-14.0, 2.0, 64).tolist())

#: Fraction of the poses held out by the ``holdout`` rule (every 4th pose).
HOLDOUT_EVERY = 4


def default_grid(method: str, n_base: int):
    """The grid swept for ``method``: 64 log-spaced mu, or every k from 1 to n_base."""
    if method == "re":
        return jnp.asarray(DEFAULT_RIDGE_GRID)
    if method == "tsvd":
        return jnp.arange(1, n_base + 1)
    raise JaxcalInputError(f"method {method!r} has no parameter grid (only 're' and 'tsvd')")


def make_solver(method: str, parameter=None):
    """``LeastSquares()``, ``Ridge(parameter)`` or ``TruncatedSVD(parameter)`` by method name;
    an array ``parameter`` gives a stack of solvers for :func:`sweep`."""
    if method == "ls":
        return LeastSquares()
    if method == "re":
        return Ridge(parameter)
    if method == "tsvd":
        return TruncatedSVD(parameter)
    raise JaxcalInputError(f"unknown method {method!r}; known methods: {', '.join(METHODS)}")


def resolve_base(manipulator: AbstractManipulator, measurement: Measurement, base) -> tuple:
    """Flat indices to identify: ``"complete"`` (the 6-DOF base set of the complete model, as
    in the reference study), ``"measured"`` (the base set of the measurement used) or a tuple."""
    if base == "complete":
        return base_parameter_indices(manipulator, 6)
    if base == "measured":
        return base_parameter_indices(manipulator, measurement.dof)
    if isinstance(base, str):
        raise JaxcalInputError(f"base must be 'complete', 'measured' or indices, got {base!r}")
    return tuple(int(i) for i in base)


@eqx.filter_jit
def sweep(manipulator, measurement, data, solvers, base_indices, **options) -> IdentificationResult:
    """The iterative identification for every solver of a stack (leading axis G), vmapped.

    ``solvers`` is for example ``Ridge(jnp.logspace(-14, 2, 64))`` or
    ``TruncatedSVD(jnp.arange(1, 34))``; the result has a leading axis G.
    """
    return jax.vmap(
        lambda solver: identify(manipulator, measurement, data, solver, base_indices, **options)
    )(solvers)


@eqx.filter_jit
def _linearised_choice(manipulator, measurement, data, method, grid, base_indices, reference):
    """The SVD rules on the regularised problem linearised at ``reference`` parameters.

    With ``x`` the scaled deviation from the nominal parameters, the problem
    ``min |J (x' - x) - r|^2 + mu |x'|^2`` linearised at ``x`` is a standard one in ``x'``
    with right-hand side ``r + J x``: the rules see it without the nonlinearity of the first
    linearisation (whose error can exceed the noise when the geometric errors are large).
    """
    nominal, unflatten = flatten_parameters(manipulator.nominal_parameters())
    flat, _ = flatten_parameters(reference)
    index = jnp.asarray(base_indices)
    jacobian0, _, _ = _weighted_problem(manipulator, measurement, data, nominal, unflatten, base_indices)
    scale = jnp.linalg.norm(jacobian0, axis=0)
    scale = jnp.where(scale > 0, scale, 1.0)
    jacobian, residual, _ = _weighted_problem(manipulator, measurement, data, flat, unflatten, base_indices)
    jacobian = jacobian / scale
    rhs = residual + jacobian @ ((flat[index] - nominal[index]) * scale)
    if method == "re":
        filters, order = ridge_filter_grid(grid), grid
    else:
        filters, order = tsvd_filter_grid(grid), -grid
    rho, eta, effective = linearised_curves(jacobian, rhs, filters)
    n_rows = rhs.shape[0]
    # The structural rank, at the nominal geometry: away from it, a direction that is exactly
    # unidentifiable there is only weakly identifiable, and no better determined.
    s = jnp.linalg.svd(jacobian0 / scale, compute_uv=False)
    rank = jnp.sum(s > RANK_RTOL * s[0])
    # No rule may pick a truncation rank above the numerical rank: those directions are
    # rounding noise, and keeping them is exactly the least-squares failure.
    allowed = (grid <= rank) if method == "tsvd" else jnp.ones(grid.shape, bool)
    rho_allowed = jnp.where(allowed, rho, jnp.inf)
    return {
        "gcv": choose_gcv(rho_allowed, effective, n_rows),
        "lcurve": choose_lcurve(
            jnp.where(allowed, rho, jnp.max(rho)), jnp.where(allowed, eta, jnp.min(eta))
        ),
        "discrepancy": choose_discrepancy(rho_allowed, jnp.where(allowed, order, jnp.inf), n_rows),
        "residual_norm": jnp.sqrt(rho),
        "solution_norm": jnp.sqrt(eta),
        "numerical_rank": rank,
    }


def _pilot(manipulator, measurement, data, base_indices, **options):
    """A first identification, TSVD at the numerical rank, to linearise the rules about."""
    flat, unflatten = flatten_parameters(manipulator.nominal_parameters())
    jacobian, _, _ = _weighted_problem(manipulator, measurement, data, flat, unflatten, base_indices)
    scale = jnp.linalg.norm(jacobian, axis=0)
    s = jnp.linalg.svd(jacobian / jnp.where(scale > 0, scale, 1.0), compute_uv=False)
    rank = int(jnp.sum(s > RANK_RTOL * s[0]))
    result = identify(manipulator, measurement, data, TruncatedSVD(rank), base_indices, **options)
    return result.params if not bool(result.diverged) else manipulator.nominal_parameters()


def holdout_split(n_poses: int):
    """``(train, validation)`` pose indices: every ``HOLDOUT_EVERY``-th pose is held out."""
    index = np.arange(n_poses)
    validation = index[HOLDOUT_EVERY - 1 :: HOLDOUT_EVERY]
    return np.setdiff1d(index, validation), validation


@eqx.filter_jit
def _validation_errors(manipulator, measurement, validation_data, identified: IdentificationResult):
    def one(params):
        prediction, ok = predict_measurements(manipulator, params, validation_data.actuators, measurement)
        weights = measurement.weights[None, :] * validation_data.row_weights[:, None]
        error = jnp.linalg.norm((validation_data.measured - prediction) * weights)
        return jnp.where(jnp.all(ok) & jnp.isfinite(error), error, jnp.inf)

    errors = jax.vmap(one)(identified.params)
    return jnp.where(identified.diverged, jnp.inf, errors)


def choose_parameter(
    manipulator: AbstractManipulator,
    measurement: Measurement,
    data: CalibrationData,
    method: str,
    rule: str,
    base_indices: tuple,
    grid=None,
    **options,
) -> dict:
    """Pick ``mu`` (``method="re"``) or ``k`` (``"tsvd"``) from ``grid`` by ``rule``.

    The SVD rules (``gcv``, ``lcurve``, ``discrepancy``) are evaluated on the problem
    linearised at a pilot identification (TSVD at the numerical rank), ``holdout`` on a sweep
    over the training poses. Returns ``{"index", "value", "rule", "grid", ...}`` with the
    rule's curves (``residual_norm``, ``solution_norm``) for plots.
    """
    if rule not in RULES:
        raise JaxcalInputError(f"unknown rule {rule!r}; known rules: {', '.join(RULES)}")
    grid = default_grid(method, len(base_indices)) if grid is None else jnp.asarray(grid)
    reference = _pilot(manipulator, measurement, data, base_indices, **options)
    details = _linearised_choice(manipulator, measurement, data, method, grid, base_indices, reference)
    if rule == "holdout":
        train, validation = holdout_split(data.n_poses)
        if len(train) < len(base_indices) // measurement.dof + 1 or len(validation) == 0:
            raise JaxcalInputError(f"too few poses ({data.n_poses}) for the holdout rule")
        identified = sweep(
            manipulator, measurement, data.subset(train), make_solver(method, grid), base_indices, **options
        )
        errors = _validation_errors(manipulator, measurement, data.subset(validation), identified)
        index = int(jnp.argmin(errors))
        details = {**details, "validation_error": errors}
    else:
        index = int(details[rule])
    value = grid[index]
    return {
        **{k: np.asarray(v) for k, v in details.items() if k not in RULES},
        "numerical_rank": int(details["numerical_rank"]),
        "index": index,
        "value": float(value) if method == "re" else int(value),
        "rule": rule,
        "grid": np.asarray(grid),
    }


class CalibrationResult(eqx.Module):
    """Result of :func:`calibrate`: the identification and how its parameter was chosen.

    **Fields:**

    - `identification`: the :class:`IdentificationResult`.
    - `method`: ``"ls"``, ``"re"`` or ``"tsvd"``.
    - `parameter`: the ridge parameter or truncation rank used (None for LS).
    - `rule`: the rule that chose it (None when given or for LS).
    - `base_indices`: the identified flat parameter indices.
    """

    identification: IdentificationResult
    method: str = eqx.field(static=True)
    parameter: object = eqx.field(static=True)
    rule: object = eqx.field(static=True)
    base_indices: tuple = eqx.field(static=True)


def calibrate(
    manipulator: AbstractManipulator,
    measurement: Measurement,
    data: CalibrationData,
    method: str = "tsvd",
    parameter="auto",
    rule: str = "gcv",
    base="complete",
    grid=None,
    **options,
) -> CalibrationResult:
    """Identify the parameters of ``manipulator`` from ``data``.

    **Arguments:**

    - `method`: ``"ls"``, ``"re"`` (ridge) or ``"tsvd"``.
    - `parameter`: ``"auto"`` (chosen by ``rule`` from ``grid``) or a value: the ridge
      parameter ``mu`` (dimensionless) or the truncation rank ``k``. Ignored by LS.
    - `rule`: ``"gcv"``, ``"lcurve"``, ``"discrepancy"`` or ``"holdout"``.
    - `base`: ``"complete"``, ``"measured"`` or a tuple of flat indices (see
      :func:`resolve_base`).
    - `grid`: the grid for ``"auto"``; :func:`default_grid` by default.
    - `options`: passed to :func:`jaxcal.identify` (``max_iterations``, ...).
    """
    if method not in METHODS:
        raise JaxcalInputError(f"unknown method {method!r}; known methods: {', '.join(METHODS)}")
    if rule not in RULES:
        raise JaxcalInputError(f"unknown rule {rule!r}; known rules: {', '.join(RULES)}")
    base_indices = resolve_base(manipulator, measurement, base)
    chosen_rule = None
    if method == "ls":
        value = None
    elif parameter == "auto":
        choice = choose_parameter(manipulator, measurement, data, method, rule, base_indices, grid, **options)
        value, chosen_rule = choice["value"], rule
    else:
        value = float(parameter) if method == "re" else int(parameter)
        if method == "re" and not value >= 0:
            raise JaxcalInputError(f"the ridge parameter must be >= 0, got {parameter}")
        if method == "tsvd" and not 1 <= value <= len(base_indices):
            raise JaxcalInputError(
                f"the truncation rank must lie in [1, {len(base_indices)}], got {parameter}"
            )
    solver = make_solver(method, value)
    identification = identify(manipulator, measurement, data, solver, base_indices, **options)
    return CalibrationResult(identification, method, value, chosen_rule, base_indices)


def compare_rules(
    manipulator, measurement, data, true_params, method, base_indices, targets, grid=None, **options
) -> dict:
    """For a simulated machine: every rule's choice against the grid optimum of the true
    maximum position error over ``targets`` (N, n_task).

    Returns ``{"grid", "max_position_error" (G,), "optimum": {index, value, error},
    rule: {index, value, error, ratio}, "sweep": the batched IdentificationResult,
    "choices": {rule: the full choose_parameter output}}``, ``ratio`` being the rule's error
    over the optimum.
    """
    grid = default_grid(method, len(base_indices)) if grid is None else jnp.asarray(grid)
    identified = sweep(manipulator, measurement, data, make_solver(method, grid), base_indices, **options)
    errors = eqx.filter_vmap(
        lambda params: output_errors(manipulator, params, true_params, targets).position_error.max()
    )(identified.params)
    errors = np.where(np.asarray(identified.diverged), np.inf, np.asarray(errors))
    best = int(np.argmin(errors))
    report = {
        "grid": np.asarray(grid),
        "max_position_error": errors,
        "optimum": {"index": best, "value": np.asarray(grid)[best].item(), "error": float(errors[best])},
        "sweep": identified,
        "choices": {},
    }
    for rule in RULES:
        choice = choose_parameter(manipulator, measurement, data, method, rule, base_indices, grid, **options)
        report["choices"][rule] = choice
        error = float(errors[choice["index"]])
        report[rule] = {
            "index": choice["index"],
            "value": choice["value"],
            "error": error,
            "ratio": error / float(errors[best]),
        }
    return report
