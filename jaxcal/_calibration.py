"""Calibration as a user runs it: choose the method's parameter, then identify.

:func:`calibrate` takes a :class:`jaxcal.CalibrationProblem`, picks ``mu`` or ``k`` by a rule
(:func:`jaxcal.choose_parameter`) unless given, and runs the identification.
"""

import math

import equinox as eqx
import numpy as np

from ._errors import JaxcalInputError
from ._identification import IdentificationResult, identify, raise_if_failed
from ._methods import DEFAULT_METHOD, DEFAULT_RULE, METHODS, check_method, check_rule, make_solver
from ._parameter_choice import ParameterChoice, choose_parameter
from ._problem import CalibrationProblem


class CalibrationResult(eqx.Module):
    """Result of :func:`calibrate`: the identification and how its parameter was chosen.

    **Fields:**

    - `identification`: the :class:`jaxcal.IdentificationResult`.
    - `method`: ``"ls"``, ``"re"`` or ``"tsvd"``.
    - `parameter`: the ridge parameter (float) or truncation rank (int) used; None for LS.
    - `rule`: the rule that chose it; None when it was given, and for LS.
    - `choice`: the :class:`jaxcal.ParameterChoice` behind it (None when given, and for LS).
    """

    identification: IdentificationResult
    method: str = eqx.field(static=True)
    parameter: object = eqx.field(static=True)
    rule: object = eqx.field(static=True)
    choice: ParameterChoice = None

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

    - `problem`: a :class:`jaxcal.CalibrationProblem`.
    - `method`: ``"ls"``, ``"re"`` (ridge) or ``"tsvd"`` (the default).
    - `parameter`: ``"auto"`` (chosen by ``rule`` from ``grid``) or a value: the ridge
      parameter ``mu`` (dimensionless, >= 0) or the truncation rank ``k`` (a whole number).
      Must be ``"auto"`` for LS, which has none.
    - `rule`: ``"gcv"`` (the default), ``"lcurve"``, ``"discrepancy"`` or ``"holdout"``.
    - `grid`: the grid for ``"auto"``; :func:`jaxcal.default_grid` by default.
    - `throw`: raise :class:`jaxcal.IdentificationError` unless the identification converged.
      Off by default: the result then reports the failure in its status and diagnostics.
    - `options`: passed to :func:`jaxcal.identify` (``max_iterations``, ...).
    """
    check_method(method)
    check_rule(rule)
    choice = None
    if method == "ls":
        if not (isinstance(parameter, str) and parameter == "auto"):
            raise JaxcalInputError("least squares has no parameter: leave parameter='auto'")
        value = None
    elif isinstance(parameter, str):
        if parameter != "auto":
            raise JaxcalInputError(f"parameter must be 'auto' or a number, got {parameter!r}")
        choice = choose_parameter(problem, method, rule, grid, **options)
        value = choice.value
    else:
        value = check_parameter(method, parameter, problem.n_identified)
    identification = identify(problem, make_solver(method, value), **options)
    result = CalibrationResult(identification, method, value, None if choice is None else rule, choice)
    if throw:
        raise_if_failed(identification, f"calibration ({method})")
    return result
