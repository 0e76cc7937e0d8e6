"""Calibration as a user runs it: choose the solver parameter, identify, sweep whole grids.

- :func:`sweep` runs the iterative identification for a whole stack of solvers (a grid of
  ``mu`` or ``k``) in one compiled, vmapped call.
- :func:`choose_parameter` picks ``mu`` or ``k`` from a grid by one of the rules of
  :mod:`jaxcal._parameter_choice`.
- :func:`calibrate` does both and returns the identification with its diagnostics.
- :func:`compare_methods` (simulation only) measures how close each rule comes to the grid
  value with the smallest true output error.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._errors import JaxcalInputError
from ._evaluation import output_error_statistics
from ._identifiability import RANK_RTOL
from ._identification import (
    IdentificationResult,
    base_parameter_indices,
    identify,
)
from ._jacobian import predict_measurements
from ._manipulator import AbstractManipulator
from ._measurement import Measurement
from ._parameter_choice import (
    RULES,
    choose_discrepancy,
    choose_gcv,
    choose_lcurve,
    spectral_curves,
    ridge_filter_grid,
    tsvd_filter_grid,
)
from ._simulation import CalibrationData
from ._solvers import LeastSquares, Ridge, TruncatedSVD, stack_solvers

METHODS = ("ls", "re", "tsvd")

#: Default ridge grid: 64 log-spaced values of the dimensionless mu (unit-norm columns).
DEFAULT_RIDGE_GRID = tuple(np.logspace(-14.0, 2.0, 64).tolist())

#: Fraction of the poses held out by the ``holdout`` rule (every 4th pose).
HOLDOUT_EVERY = 4


def default_grid(method: str, n_base: int, ridge_size: int = 64):
    """The grid swept for ``method``: ``ridge_size`` log-spaced mu in [1e-14, 1e2]
    (dimensionless, :data:`DEFAULT_RIDGE_GRID` for 64), or every k from 1 to n_base."""
    if method == "re":
        return jnp.asarray(np.logspace(-14.0, 2.0, ridge_size))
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
def identify_batch(manipulator, measurement, data, solvers, base_indices, **options) -> IdentificationResult:
    """The iterative identification of B problems at once: data sets ``data`` and solvers
    ``solvers`` both with a leading axis B, vmapped in one compiled call.

    With a :class:`StackedSolver` (see :func:`stack_solvers`) any mix of LS, RE and TSVD runs
    in the same program, which is then compiled once for every batch of the same size.
    """
    return jax.vmap(
        lambda d, solver: identify(manipulator, measurement, d, solver, base_indices, **options)
    )(data, solvers)


def _batch_size(solvers) -> int:
    return jax.tree_util.tree_leaves(solvers)[0].shape[0]


def repeat_data(data: CalibrationData, count: int) -> CalibrationData:
    """``data`` stacked ``count`` times along a new leading axis."""
    return jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (count, *a.shape)), data)


def sweep(manipulator, measurement, data, solvers, base_indices, **options) -> IdentificationResult:
    """The iterative identification for every solver of a stack (leading axis G), vmapped.

    ``solvers`` is for example ``Ridge(jnp.logspace(-14, 2, 64))`` or
    ``TruncatedSVD(jnp.arange(1, 34))``; the result has a leading axis G.
    """
    stacked = stack_solvers([solvers])
    return identify_batch(
        manipulator, measurement, repeat_data(data, _batch_size(stacked)), stacked, base_indices, **options
    )


def _rule_curves(method, grid, singular_values, beta, outside, rank, n_rows):
    """Every rule's choice (grid indices) and the curves, for one method."""
    if method == "re":
        filters, order = ridge_filter_grid(grid), grid
    else:
        filters, order = tsvd_filter_grid(grid), -grid
    rho, eta, effective = spectral_curves(singular_values, beta, outside, filters)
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


@eqx.filter_jit
def rule_choices(pilot: IdentificationResult, grids: dict, n_rows) -> dict:
    """The SVD rules for every method of ``grids`` (``{"re": mus, "tsvd": ks}``) on the
    regularised problem linearised at the ``pilot`` identification's parameters:
    ``{method: {rule: grid index, "residual_norm", "solution_norm", "numerical_rank"}}``.

    With ``x`` the scaled deviation from the starting parameters, the problem
    ``min |J (x' - x) - r|^2 + mu |x'|^2`` linearised at ``x`` is a standard one in ``x'``
    with right-hand side ``r + J x``: the rules see it without the nonlinearity of the first
    linearisation (whose error can exceed the noise when the geometric errors are large).
    In the SVD coordinates of ``J`` that the pilot's last iteration left
    (``U^T r``, ``V^T x``, ``s``), ``U^T (r + J x) = U^T r + s V^T x`` and the part of the
    right-hand side outside the range of ``J`` is that of ``r``: no Jacobian is evaluated
    again. Where the pilot failed, its first linearisation (``x = 0``) is used. ``n_rows``
    counts the measured rows of nonzero weight. Vmaps over pilots.
    """
    failed = pilot.diverged
    s = jnp.where(failed, pilot.initial_singular_values, pilot.singular_values)
    projected = jnp.where(failed, pilot.initial_projected_residual, pilot.projected_residual)
    deviation = jnp.where(failed, 0.0, pilot.projected_deviation)
    residual_norm = jnp.where(failed, pilot.initial_residual_norm, pilot.final_residual_norm)
    beta = projected + s * deviation
    outside = jnp.maximum(residual_norm**2 - projected @ projected, 0.0)
    # The structural rank, at the starting (nominal) geometry: away from it, a direction that
    # is exactly unidentifiable there is only weakly identifiable, and no better determined.
    s0 = pilot.initial_singular_values
    rank = jnp.sum(s0 > RANK_RTOL * s0[0])
    return {
        method: _rule_curves(method, jnp.asarray(grid), s, beta, outside, rank, n_rows)
        for method, grid in grids.items()
    }


def measured_rows(measurement: Measurement, data: CalibrationData):
    """Number of measured rows of nonzero weight: ``dof`` per pose of positive weight."""
    return measurement.dof * jnp.sum(data.row_weights > 0)


def pilot_rank(manipulator: AbstractManipulator, measurement: Measurement, base_indices: tuple) -> int:
    """The truncation rank of the pilot identification: the structural rank of the base
    parameters under this measurement (at the nominal geometry, from random poses)."""
    measured = set(base_parameter_indices(manipulator, measurement.dof))
    return len(measured & set(base_indices))


def holdout_mask(n_poses: int):
    """``(train, validation)`` boolean masks (N,): every ``HOLDOUT_EVERY``-th pose is held out."""
    validation = (np.arange(n_poses) % HOLDOUT_EVERY) == HOLDOUT_EVERY - 1
    return ~validation, validation


def _masked(data: CalibrationData, mask) -> CalibrationData:
    """``data`` with the rows outside ``mask`` weighted zero: the same shapes, so the same
    compiled programs, as the whole data set."""
    return CalibrationData(data.actuators, data.measured, data.row_weights * jnp.asarray(mask, jnp.float64))


def _check_holdout(data, measurement, base_indices):
    train, validation = holdout_mask(data.n_poses)
    if train.sum() * measurement.dof < len(base_indices) or not validation.any():
        raise JaxcalInputError(
            f"too few poses ({data.n_poses}) for the holdout rule: {int(train.sum())} training "
            f"poses of {measurement.dof} components cannot determine {len(base_indices)} parameters"
        )
    return train, validation


@eqx.filter_jit
def validation_errors(manipulator, measurement, data, validation, identified: IdentificationResult):
    """(G,) weighted residual norm on the poses ``validation`` (boolean mask (N,)) of each
    identification of a batch; inf where it diverged or forward kinematics failed."""
    weights = measurement.weights[None, :] * (data.row_weights * validation)[:, None]

    def one(params):
        prediction, ok = predict_measurements(manipulator, params, data.actuators, measurement)
        error = jnp.linalg.norm((data.measured - prediction) * weights)
        return jnp.where(jnp.all(ok | ~validation) & jnp.isfinite(error), error, jnp.inf)

    errors = jax.vmap(one)(identified.params)
    return jnp.where(identified.diverged, jnp.inf, errors)


def _choice(method, rule, grid, curves, validation_error=None) -> dict:
    index = int(jnp.argmin(validation_error)) if rule == "holdout" else int(curves[rule])
    grid = np.asarray(grid)
    details = {k: np.asarray(v) for k, v in curves.items() if k not in RULES}
    if validation_error is not None:
        details["validation_error"] = np.asarray(validation_error)
    return {
        **details,
        "numerical_rank": int(curves["numerical_rank"]),
        "index": index,
        "value": float(grid[index]) if method == "re" else int(grid[index]),
        "rule": rule,
        "grid": grid,
    }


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
    linearised at a pilot identification (TSVD at the structural rank, :func:`pilot_rank`),
    ``holdout`` on a sweep over the training poses (every ``HOLDOUT_EVERY``-th pose held
    out). Returns ``{"index", "value", "rule", "grid", ...}`` with the rule's curves
    (``residual_norm``, ``solution_norm``) for plots.
    """
    if rule not in RULES:
        raise JaxcalInputError(f"unknown rule {rule!r}; known rules: {', '.join(RULES)}")
    if method not in ("re", "tsvd"):
        raise JaxcalInputError(f"method {method!r} has no parameter to choose (only 're' and 'tsvd')")
    grid = default_grid(method, len(base_indices)) if grid is None else jnp.asarray(grid)
    pilot = identify(
        manipulator, measurement, data, TruncatedSVD(pilot_rank(manipulator, measurement, base_indices)),
        base_indices, **options,
    )
    curves = rule_choices(pilot, {method: grid}, measured_rows(measurement, data))[method]
    if rule != "holdout":
        return _choice(method, rule, grid, curves)
    train, validation = _check_holdout(data, measurement, base_indices)
    identified = sweep(manipulator, measurement, _masked(data, train), make_solver(method, grid), base_indices, **options)
    errors = validation_errors(manipulator, measurement, data, jnp.asarray(validation), identified)
    return _choice(method, rule, grid, curves, errors)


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


def _slice(tree, start: int, stop: int):
    return jax.tree_util.tree_map(lambda a: a[start:stop], tree)


def compare_methods(
    manipulator, measurement, data, true_params, base_indices, targets, grids=None, **options
) -> dict:
    """For a simulated machine: LS, and RE and TSVD over their grids with every rule's
    choice, against the true output errors over ``targets`` (N, n_task).

    Everything is one batched identification (LS, the pilot, each grid on all poses and on the
    holdout training poses) and one batched evaluation, so it compiles two programs.

    Returns ``{"before": errors, "ls": {"identification", "errors"}, method: report}`` for
    each method of ``grids`` (default: both, on their default grids); ``errors`` are the
    :func:`output_error_statistics` of one parameter set, and a method's report is
    ``{"grid", "sweep" (the batched IdentificationResult), "errors" (per grid value),
    "max_position_error" (G,), "optimum": {index, value, error}, rule: {index, value, error,
    ratio}, "choices": {rule: the choose_parameter output}}``, ``ratio`` being the rule's
    error over the optimum.
    """
    if grids is None:
        grids = {method: default_grid(method, len(base_indices)) for method in ("re", "tsvd")}
    grids = {method: jnp.asarray(grid) for method, grid in grids.items()}
    train, validation = _check_holdout(data, measurement, base_indices)
    rank = pilot_rank(manipulator, measurement, base_indices)
    solvers = [LeastSquares(), TruncatedSVD(rank)]
    solvers += [make_solver(m, g) for m, g in grids.items()] * 2
    stacked = stack_solvers(solvers)
    sizes = [int(g.size) for g in grids.values()]
    n_whole = 2 + sum(sizes)
    whole, masked = repeat_data(data, n_whole), repeat_data(_masked(data, train), sum(sizes))
    batch_data = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b]), whole, masked)
    batch = identify_batch(manipulator, measurement, batch_data, stacked, base_indices, **options)

    nominal = manipulator.nominal_parameters()
    evaluated = jax.tree_util.tree_map(
        lambda n, p: jnp.concatenate([n[None], p[:n_whole]]), nominal, batch.params
    )
    statistics = output_error_statistics(manipulator, evaluated, true_params, targets)
    statistics = {k: np.asarray(v) for k, v in statistics.items()}
    row = lambda i: {k: v[i].item() for k, v in statistics.items()}  # noqa: E731
    ls = jax.tree_util.tree_map(lambda a: a[0], batch)
    report = {"before": row(0), "ls": {"identification": ls, "errors": row(1)}}

    curves = rule_choices(jax.tree_util.tree_map(lambda a: a[1], batch), grids, measured_rows(measurement, data))
    held_out = validation_errors(
        manipulator, measurement, data, jnp.asarray(validation), _slice(batch, n_whole, n_whole + sum(sizes))
    )
    offset = 2
    for (method, grid), size in zip(grids.items(), sizes):
        swept = _slice(batch, offset, offset + size)
        held_errors = held_out[offset - 2 : offset - 2 + size]
        errors = {k: v[1 + offset : 1 + offset + size] for k, v in statistics.items()}
        position = np.where(np.asarray(swept.diverged), np.inf, errors["max_position_error_m"])
        best = int(np.argmin(position))
        method_report = {
            "grid": np.asarray(grid),
            "sweep": swept,
            "errors": errors,
            "max_position_error": position,
            "optimum": {"index": best, "value": np.asarray(grid)[best].item(), "error": float(position[best])},
            "choices": {},
        }
        for rule in RULES:
            choice = _choice(method, rule, grid, curves[method], held_errors if rule == "holdout" else None)
            method_report["choices"][rule] = choice
            error = float(position[choice["index"]])
            method_report[rule] = {
                "index": choice["index"],
                "value": choice["value"],
                "error": error,
                "ratio": error / float(position[best]),
            }
        report[method] = method_report
        offset += size
    return report
