"""Calibration as a user runs it: the stages, the method's parameter, the identification, and
what the user should be warned of.

:func:`calibrate` takes a :class:`jaxcal.CalibrationProblem`, runs its first stage where it
has one (:func:`jaxcal.second_stage`), picks ``mu`` or ``k`` by a rule
(:func:`jaxcal.choose_parameter`) unless given, runs the identification, and lists warnings:
directions the measurement cannot see from the start (and what the method does with them), a
truncation between nearly equal singular values, a first stage that did not converge.
"""

import math

import equinox as eqx
import numpy as np

from .._core.errors import JaxcalInputError
from .._identification.identifiability import identifiability
from .identify import RESULTS, IdentificationResult, identify, raise_if_failed, status_names
from .methods import (
    DEFAULT_METHOD, DEFAULT_RULE, METHODS, ROBUST_MAX_ITERATIONS, check_method, check_rule, make_solver,
)
from .parameter_choice import CLEAR_GAP, ParameterChoice, choose_parameter, pilot
from .._identification.problem import CalibrationProblem
from .._identification.robust import OUTLIER_WEIGHT
from .stages import second_stage


class CalibrationResult(eqx.Module):
    """Result of :func:`calibrate`.

    **Fields:**

    - `identification`: the :class:`jaxcal.IdentificationResult` (of the second stage where
      there is one).
    - `problem`: the :class:`jaxcal.CalibrationProblem` it solved (the second stage's problem
      where there is one): the one to pass to :func:`jaxcal.parameter_uncertainty`.
    - `method`: ``"ls"``, ``"re"`` or ``"tsvd"``.
    - `parameter`: the ridge parameter (float) or truncation rank (int) used; None for LS.
    - `rule`: the rule that chose it; None when it was given, and for LS.
    - `choice`: the :class:`jaxcal.ParameterChoice` behind it (None when given, and for LS).
    - `pilot`: the pilot identification (TSVD at the numerical rank at the start) of RE and
      TSVD, whose estimate the bias of the regularised one is measured against; None for LS.
    - `first_stage`: the first stage's :class:`jaxcal.IdentificationResult`, or None (its
      coordinates are the second stage's, those it leaves out held at their reference).
    - `first_stage_parameters`: how many parameters the first stage identified, or None.
    - `warnings`: what the user should know (tuple of one-line str; see the module docstring).
    """

    identification: IdentificationResult
    problem: CalibrationProblem
    method: str = eqx.field(static=True)
    parameter: object = eqx.field(static=True)
    rule: object = eqx.field(static=True)
    choice: ParameterChoice = None
    pilot: IdentificationResult = None
    first_stage: IdentificationResult = None
    warnings: tuple = eqx.field(static=True, default=())
    first_stage_parameters: int = eqx.field(static=True, default=None)

    @property
    def params(self):
        """The identified parameters."""
        return self.identification.params


def check_parameter(method: str, parameter, n_identified: int):
    """``parameter`` as the method's value (float mu, int k), or a clear error: mu must be a
    finite number >= 0; k a whole number in [1, n_identified]; booleans are neither."""
    name = METHODS[method].parameter
    if isinstance(parameter, (bool, np.bool_)) or not isinstance(parameter, (int, float, np.integer, np.floating)):
        raise JaxcalInputError(f"the {METHODS[method].title} parameter {name} must be a number, got {parameter!r}")
    value = float(parameter)
    if method == "re":
        if not (math.isfinite(value) and value >= 0):
            raise JaxcalInputError(f"the ridge parameter mu must be a finite number >= 0, got {parameter!r}")
        return value
    if not value.is_integer():
        raise JaxcalInputError(f"the truncation rank k must be a whole number, got {parameter!r}")
    if not 1 <= value <= n_identified:
        raise JaxcalInputError(f"the truncation rank k must lie in [1, {n_identified}], got {int(value)}")
    return int(value)


def _combination(item) -> str:
    if not item.absorbed_by:
        return f"{item.name} (no effect at all)"
    terms = sorted(item.absorbed_by.items(), key=lambda t: -abs(t[1]))[:3]
    more = " ..." if len(item.absorbed_by) > 3 else ""
    return f"{item.name} (= " + " ".join(f"{c:+.3g} {n}" for n, c in terms) + more + ")"


def _listed(items, at_most: int = 6) -> str:
    shown = "; ".join(items[:at_most])
    return shown + (f"; and {len(items) - at_most} more" if len(items) > at_most else "")


def unseen_directions(problem: CalibrationProblem) -> list:
    """The identified parameters the problem's data cannot tell apart from others at its
    start, each with the combination that has its effect: ``["name (= c name ...)", ...]``;
    empty when the first linearisation has full rank. Parameters the problem holds (its
    ``column_mask`` 0: the second stage's unresolved ones) are not counted."""
    active = np.asarray(problem.column_mask) > 0
    jacobian = np.asarray(problem.initial.jacobian)[:, active]
    rank = int(problem.numerical_rank())
    finite = np.all(np.isfinite(jacobian)) and np.all(np.isfinite(np.asarray(problem.initial.residual)))
    if not finite or rank == 0:  # no rank to speak of (overflow): the identification's status says it
        return []
    if rank >= int(active.sum()):
        return []
    report = identifiability(jacobian, [n for n, a in zip(problem.identified_names, active) if a])
    return [_combination(item) for item in report.unidentifiable]


def calibration_warnings(problem, method, choice, first_stage, first_stage_parameters=None) -> tuple:
    """The warnings of a calibration (see the module docstring)."""
    warnings = []
    unseen = unseen_directions(problem)
    if unseen:
        measurement = problem.measurement
        rank = int(problem.numerical_rank())
        fate = {
            "ls": "least squares leaves them free: their values, and what they move, are arbitrary",
            "re": "ridge holds them near their reference values: their errors stay (see the bias)",
            "tsvd": "TSVD holds them at their reference values: their errors stay (see the bias)",
        }[method]
        active = int(np.sum(np.asarray(problem.column_mask) > 0))
        warnings.append(
            f"the {active} identified parameters have rank {rank} at the start under "
            f"{measurement.dof}-DOF measurement ({', '.join(measurement.component_names)}): "
            f"{active - rank} direction(s) cannot be seen, {_listed(unseen)}; {fate}"
        )
    if choice is not None and choice.gap_ratio is not None and choice.gap_ratio < CLEAR_GAP:
        s = np.asarray(choice.pilot.final.singular_values)
        k = choice.value
        warnings.append(
            f"k = {k} ({choice.rule}) cuts between singular values {s[k - 1]:.3g} and {s[k]:.3g} "
            f"(ratio {choice.gap_ratio:.3g} < {CLEAR_GAP:g}): no clear gap, so the cut, and the result, "
            "can move with a small change of the data"
        )
    if first_stage is not None and not bool(first_stage.converged):
        warnings.append(
            f"the first stage (TSVD on the {first_stage_parameters} parameters the nominal geometry shows) "
            f"ended with {status_names(first_stage.status)}: the second stage starts from its best iterate"
        )
    return tuple(warnings)


#: How many times a robust calibration chooses its parameter again on the problem its weights
#: settled on (see :func:`calibrate`).
ROBUST_RECHOICES = 3


def settled_problem(problem: CalibrationProblem, pose_weights) -> CalibrationProblem:
    """``problem`` on its clean data: the poses the robust weights ``pose_weights`` (N,) report
    as outliers (weight below :data:`jaxcal._identification.robust.OUTLIER_WEIGHT`) weighted 0, the others as
    they were, and no robust loss. What a parameter-choice rule should see: the data without
    their blunders, not the continuous weights (which also shrink ordinary poses a little and
    bias the rules towards too much regularisation)."""
    data = problem.data
    keep = np.asarray(pose_weights) >= OUTLIER_WEIGHT
    return CalibrationProblem(
        problem.manipulator, problem.measurement, data.masked(keep),
        problem.identified, start=problem.parameters(problem.start), reference=problem.reference, second_stage=(),
        prior=problem.prior_std, column_mask=problem.column_mask,
    )


def rejecting_most(problem: CalibrationProblem, identification: IdentificationResult) -> IdentificationResult:
    """``identification`` with status ``robust_rejected_most`` where its problem is robust and
    more than half its poses (of positive row weight) ended below the outlier weight; as it is
    otherwise (see :class:`jaxcal.RESULTS`)."""
    if problem.robust is None:
        return identification
    active = np.asarray(problem.data.row_weights) > 0
    rejected = active & (np.asarray(identification.pose_weights) < OUTLIER_WEIGHT)
    if rejected.sum() * 2 <= active.sum():
        return identification
    return eqx.tree_at(lambda r: r.status, identification, RESULTS.robust_rejected_most)


def _robust_choice(problem, method, rule, grid, first: ParameterChoice, **options):
    """``(choice, identification, problem)`` of a robust ``problem``: the parameter chosen on
    the clean data the robust pilot's weights leave (:func:`settled_problem`), the clean data
    identified with it, then the robust identification from that fit (a problem that starts
    there, returned), and again from its weights until the choice stands (at most
    :data:`ROBUST_RECHOICES` times).

    The choice on the contaminated problem (``first``) is not used: the blunders' residuals
    pull the rules anywhere (GCV from k = 6 to full rank on the 3-PRS with 10 mm blunders). The
    robust identification starts from the clean fit because from the nominal start, at full
    rank, its first updates fit the blunders before the weights find them, and can run the
    kinematics off the workspace (10 mm blunders, TSVD at k = 30-33: 3 of 20 failed)."""
    weights, best = first.pilot.pose_weights, None
    for _ in range(ROBUST_RECHOICES):
        settled = settled_problem(problem, weights)
        choice = choose_parameter(settled, method, rule, grid, **options)
        if best is not None and choice.value == best[0].value:
            break
        solver = make_solver(method, choice.value)
        fit = identify(settled, solver, **options)
        restarted = problem if not bool(fit.converged) else CalibrationProblem(
            problem.manipulator, problem.measurement, problem.data, problem.identified, start=fit.params,
            reference=problem.reference, second_stage=(), robust=problem.robust, prior=problem.prior_std,
            column_mask=problem.column_mask,
        )
        identification = identify(restarted, solver, **options)
        if best is not None and bool(best[1].converged) and not bool(identification.converged):
            break
        best = (choice, identification, restarted)
        weights = identification.pose_weights
    return best


def calibrate(
    problem: CalibrationProblem,
    method: str = DEFAULT_METHOD,
    parameter="auto",
    rule: str = DEFAULT_RULE,
    grid=None,
    *,
    throw: bool = False,
    **options,
) -> CalibrationResult:
    """Identify the parameters of ``problem``.

    **Arguments:**

    - `problem`: a :class:`jaxcal.CalibrationProblem`; where it has a second stage, the first
      runs first and the rest works on the second stage's problem (:func:`jaxcal.second_stage`).
    - `method`: ``"ls"``, ``"re"`` (ridge) or ``"tsvd"`` (the default).
    - `parameter`: ``"auto"`` (chosen by ``rule`` from ``grid``) or a value: the ridge
      parameter ``mu`` (dimensionless, >= 0) or the truncation rank ``k`` (a whole number, in
      [1, the number of parameters identified]). Must be ``"auto"`` for LS, which has none.
    - `rule`: ``"gcv"`` (the default), ``"lcurve"``, ``"discrepancy"`` or ``"holdout"``.
    - `grid`: the grid for ``"auto"``; :func:`jaxcal.default_grid` by default.
    - `throw`: raise :class:`jaxcal.IdentificationError` unless the identification converged.
      Off by default: the result then reports the failure in its status and diagnostics.
    - `options`: passed to :func:`jaxcal.identify` (``max_iterations``, ...; for a robust
      problem ``max_iterations`` is :data:`ROBUST_MAX_ITERATIONS`, 60, unless given).

    A robust problem whose parameter a rule chooses has it chosen on its clean data: the
    poses its robust pilot identification reports as outliers left out
    (:func:`settled_problem`), then again from the weights of the robust identification with
    that choice, until the choice stands; the robust identification starts from the clean
    data's fit, and the result's ``problem`` is that restarted problem (see
    :func:`_robust_choice`): a rule that sees the blunders' residuals chooses for them, not
    for the data.
    """
    check_method(method)
    check_rule(rule)
    if method == "ls" and not (isinstance(parameter, str) and parameter == "auto"):
        raise JaxcalInputError("least squares has no parameter: leave parameter='auto'")
    if isinstance(parameter, str) and parameter != "auto":
        raise JaxcalInputError(f"parameter must be 'auto' or a number, got {parameter!r}")
    if problem.robust is not None:
        # Each re-weighting costs a few updates (see jaxcal._identification.robust).
        options.setdefault("max_iterations", ROBUST_MAX_ITERATIONS)
    staged = second_stage(problem, **options)
    first_count = problem.n_identified if staged.first_stage is not None else None
    problem = staged.problem
    choice, pilot_result = None, None
    if method == "ls":
        value = None
    elif isinstance(parameter, str):
        choice = choose_parameter(problem, method, rule, grid, **options)
        value, pilot_result = choice.value, choice.pilot
    else:
        value = check_parameter(method, parameter, problem.n_identified)
        pilot_result = pilot(problem, **options)
    if problem.robust is not None and choice is not None:
        choice, identification, problem = _robust_choice(problem, method, rule, grid, choice, **options)
        value, pilot_result = choice.value, choice.pilot
    else:
        identification = identify(problem, make_solver(method, value), **options)
    identification = rejecting_most(problem, identification)
    result = CalibrationResult(
        identification, problem, method, value, None if choice is None else rule, choice, pilot_result,
        staged.first_stage, calibration_warnings(problem, method, choice, staged.first_stage, first_count), first_count,
    )
    if throw:
        raise_if_failed(identification, f"calibration ({method})")
    return result

