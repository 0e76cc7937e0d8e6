"""LS, RE and TSVD on one simulated machine, against the true output errors.

:func:`compare_methods` runs least squares, the pilot, ridge over its grid of ``mu`` and TSVD
over every ``k`` (each grid also on the holdout training poses) as one batched identification,
evaluates every result against the true machine in one batched evaluation, and reads every
rule's choice: how close each comes to the grid value with the smallest true error, which
only a simulation knows.
"""

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._calibration.batch import concatenate_problems, identify_batch, repeat_problem
from .._evaluation.output_errors import OutputErrorStatistics, output_error_statistics
from .._calibration.identify import IdentificationResult
from .._kinematics.manipulator import nominal_parameters_of
from .._calibration.methods import RULES, default_grid, make_solver
from .._calibration.parameter_choice import RuleCurves, check_holdout, rule_curves, validation_errors
from .._identification.problem import CalibrationProblem
from .._calibration.solvers import LeastSquares, TruncatedSVD, stack_solvers
from .._calibration.stages import second_stage


class RuleOutcome(NamedTuple):
    """What one rule chose from a grid, and the true maximum position error of that choice."""

    rule: str
    index: int
    value: object
    error: float  # m
    ratio: float  # error / the grid optimum's error


class GridComparison(eqx.Module):
    """One regularised method over its grid.

    **Fields:** `method`; `grid` (G,); `sweep` (the batched
    :class:`jaxcal.IdentificationResult`); `errors` (:class:`jaxcal.OutputErrorStatistics`,
    (G,) each); `max_position_error` (G,) m, inf where the identification did not converge or
    its model did not reach every target;
    `optimum` (the grid index of the smallest); `curves` (the SVD rules'
    :class:`jaxcal.internal.RuleCurves`); `validation_error` (G,) of the holdout rule; `rules`
    (``{rule: RuleOutcome}``).
    """

    method: str = eqx.field(static=True)
    grid: np.ndarray
    sweep: IdentificationResult
    errors: OutputErrorStatistics
    max_position_error: np.ndarray
    optimum: int = eqx.field(static=True)
    curves: RuleCurves
    validation_error: np.ndarray
    rules: dict = eqx.field(static=True)

    @property
    def optimum_value(self):
        return self.grid[self.optimum].item()

    @property
    def optimum_error(self) -> float:
        return float(self.max_position_error[self.optimum])

    def at(self, index: int):
        """``(identification, errors)`` of grid entry ``index``."""
        pick = lambda tree: jax.tree_util.tree_map(lambda a: a[index], tree)  # noqa: E731
        return pick(self.sweep), pick(self.errors)


class MethodComparison(eqx.Module):
    """Result of :func:`compare_methods`.

    **Fields:** `before` (the nominal model's :class:`jaxcal.OutputErrorStatistics`);
    `least_squares` and `least_squares_errors`; `pilot` (the TSVD identification the SVD rules
    read); `grids` (``{method: GridComparison}`` for ``"re"`` and ``"tsvd"``); `problem` (the
    problem every method solved: the second stage's where there is one); `first_stage` (its
    first stage, or None).
    """

    before: OutputErrorStatistics
    least_squares: IdentificationResult
    least_squares_errors: OutputErrorStatistics
    pilot: IdentificationResult
    grids: dict
    problem: CalibrationProblem
    first_stage: object = None


def _pick(tree, index):
    """The entry ``index`` (an int or a slice) of every array of a batched tree."""
    return jax.tree_util.tree_map(lambda a: a[index], tree)


def compare_methods(
    problem: CalibrationProblem, true_params, targets, grids=None, ridge_grid_size: int = 64, chunk_size=None,
    **options,
) -> MethodComparison:
    """LS, and RE and TSVD over their grids with every rule's choice, against the true output
    errors of ``true_params`` over ``targets`` (N, n_task); see the module docstring.

    ``grids``: ``{"re": mus, "tsvd": ks}``; by default :func:`jaxcal.default_grid` for the
    problem the methods solve (the second stage's, where ``problem`` has one), with
    ``ridge_grid_size`` values of mu; ``chunk_size`` as in :func:`jaxcal.identify_batch`.
    Compiles two programs besides the stages: one batched identification and one batched
    evaluation.
    """
    staged = second_stage(problem, **options)
    problem = staged.problem
    if grids is None:
        grids = {m: default_grid(m, problem.n_identified, ridge_grid_size) for m in ("re", "tsvd")}
    grids = {m: jnp.asarray(g) for m, g in grids.items()}
    train, validation = check_holdout(problem)
    held_out = problem.with_data(problem.data.masked(train))
    sizes = [int(g.size) for g in grids.values()]
    n_whole = 2 + sum(sizes)
    solvers = [LeastSquares(), TruncatedSVD(problem.numerical_rank())]
    solvers += [make_solver(m, g) for m, g in grids.items()] * 2
    problems = concatenate_problems([repeat_problem(problem, n_whole), repeat_problem(held_out, sum(sizes))])
    # On the host from here: the grid is read entry by entry, and each slice of a device array
    # would compile a program of its own.
    batch = jax.device_get(identify_batch(problems, stack_solvers(solvers), chunk_size=chunk_size, **options))

    manipulator = problem.manipulator
    nominal = nominal_parameters_of(manipulator)
    evaluated = jax.tree_util.tree_map(lambda n, p: np.concatenate([n[None], p[:n_whole]]), nominal, batch.params)
    statistics = jax.device_get(output_error_statistics(manipulator, evaluated, true_params, targets))
    pilot = _pick(batch, 1)
    held_errors = np.asarray(validation_errors(problem, jnp.asarray(validation), _pick(batch, slice(n_whole, None))))

    reports, offset = {}, 2
    for (method, grid), size in zip(grids.items(), sizes):
        swept = _pick(batch, slice(offset, offset + size))
        errors = _pick(statistics, slice(1 + offset, 1 + offset + size))
        # Only a converged identification whose model reaches every target has an error to
        # show: the parameters of a failed one (its best iterate) are not a result, nor is a
        # maximum over the targets that were reached.
        has_result = np.asarray(swept.converged) & (np.asarray(errors.n_failed) == 0)
        position = np.where(has_result, np.asarray(errors.max_position_error), np.inf)
        optimum = int(np.argmin(position))
        curves = jax.device_get(rule_curves(pilot, method, grid, problem.n_rows))
        validation_error = held_errors[offset - 2 : offset - 2 + size]
        host_grid = np.asarray(grid)
        outcomes = {}
        for rule in RULES:
            index = int(np.argmin(validation_error)) if rule == "holdout" else int(curves.index(rule))
            value = float(host_grid[index]) if method == "re" else int(host_grid[index])
            error = float(position[index])
            outcomes[rule] = RuleOutcome(rule, index, value, error, error / float(position[optimum]))
        reports[method] = GridComparison(
            method, host_grid, swept, errors, position, optimum, curves, validation_error, outcomes
        )
        offset += size
    return MethodComparison(
        before=_pick(statistics, 0),
        least_squares=_pick(batch, 0),
        least_squares_errors=_pick(statistics, 1),
        pilot=pilot,
        grids=reports,
        problem=problem,
        first_stage=staged.first_stage,
    )
