"""The vocabulary of identification: methods, parameter-choice rules, their grids and defaults.

Everything that names a method or a rule (the command line's choices, the study, the docs)
reads it from here.
"""

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from .._core.arrays import device_array
from .._core.errors import JaxcalInputError
from .solvers import AbstractSolver, LeastSquares, Ridge, TruncatedSVD, stack_solvers


class Method(NamedTuple):
    """An identification method: its name, its solver, and the name of its parameter."""

    name: str
    title: str
    solver: type
    parameter: str  # "" for a method without parameter


#: The identification methods, by name.
METHODS = {
    "ls": Method("ls", "least squares", LeastSquares, ""),
    "re": Method("re", "ridge estimation (Tikhonov)", Ridge, "mu"),
    "tsvd": Method("tsvd", "truncated SVD", TruncatedSVD, "k"),
}
#: Methods with a parameter to choose.
REGULARISED_METHODS = ("re", "tsvd")

#: Rules choosing ``mu`` or ``k`` (see :mod:`jaxcal._calibration.parameter_choice`).
RULES = ("gcv", "lcurve", "discrepancy", "holdout")

DEFAULT_METHOD = "tsvd"
DEFAULT_RULE = "gcv"
#: Identification stopping rules (see :func:`jaxcal.identify`).
DEFAULT_MAX_ITERATIONS = 20
#: ``max_iterations`` of :func:`jaxcal.calibrate` for a robust problem: each re-weighting of the
#: poses costs a few updates (20 to 25 on the 3-PRS with two blunders in 60 poses).
ROBUST_MAX_ITERATIONS = 60
DEFAULT_STEP_TOLERANCE = 1e-10
DEFAULT_DIVERGENCE_FACTOR = 1e3
#: The default ridge grid: ``RIDGE_GRID_SIZE`` log-spaced mu in ``RIDGE_GRID_LIMITS``
#: (dimensionless: the columns of the scaled Jacobian have unit norm).
RIDGE_GRID_LIMITS = (1e-14, 1e2)
RIDGE_GRID_SIZE = 64


def check_method(method: str, regularised: bool = False) -> str:
    """``method`` if it is known (and has a parameter, when ``regularised``), else a clear error."""
    if method not in METHODS:
        raise JaxcalInputError(f"unknown method {method!r}; known methods: {', '.join(METHODS)}")
    if regularised and method not in REGULARISED_METHODS:
        raise JaxcalInputError(
            f"method {method!r} has no parameter to choose (only {' and '.join(map(repr, REGULARISED_METHODS))})"
        )
    return method


def check_rule(rule: str) -> str:
    if rule not in RULES:
        raise JaxcalInputError(f"unknown rule {rule!r}; known rules: {', '.join(RULES)}")
    return rule


def default_grid(method: str, n_identified: int, ridge_size: int = RIDGE_GRID_SIZE):
    """The grid swept for ``method``: ``ridge_size`` log-spaced mu over
    :data:`RIDGE_GRID_LIMITS`, or every k from 1 to ``n_identified``."""
    check_method(method, regularised=True)
    if method == "re":
        low, high = RIDGE_GRID_LIMITS
        return device_array(np.logspace(np.log10(low), np.log10(high), ridge_size))
    return device_array(np.arange(1, n_identified + 1, dtype=np.int32))


def make_solver(method: str, parameter=None):
    """The solver of ``method`` with ``parameter`` (a scalar, or an array for a stack)."""
    spec = METHODS[check_method(method)]
    if not spec.parameter:
        return spec.solver()
    if parameter is None:
        raise JaxcalInputError(f"method {method!r} needs its parameter {spec.parameter}")
    return spec.solver(parameter)


def solver_for(method, parameter=None, *, stack: int = None) -> AbstractSolver:
    """What ``identify``, ``sweep`` and ``identify_batch`` identify with: ``method`` by name with
    its ``parameter``, or a solver object (or stack) of the caller's own, which carries its own.

    ``stack``: None for one solver; 0 for a stack over ``parameter`` (a grid); B for a stack of B
    entries (LS, which has no parameter, repeated B times).
    """
    if not isinstance(method, str):
        if not isinstance(method, AbstractSolver):
            raise JaxcalInputError(f"method must be one of {sorted(METHODS)} or a solver, got {type(method).__name__}")
        if parameter is not None:
            raise JaxcalInputError("a solver object carries its own parameter: pass parameter only with a method name")
        return method
    spec = METHODS[check_method(method)]
    if not spec.parameter:
        if parameter is not None:
            raise JaxcalInputError(f"method {method!r} has no parameter; got parameter={parameter!r}")
        if stack == 0:
            raise JaxcalInputError(f"method {method!r} has no parameter to sweep")
        return spec.solver() if stack is None else stack_solvers([spec.solver()] * stack)
    if parameter is None:
        many = stack is not None
        raise JaxcalInputError(f"method {method!r} needs its parameter{'s' if many else ''} {spec.parameter}"
                               + (" (one per entry)" if many else ""))
    return spec.solver(parameter if stack is None else jnp.atleast_1d(jnp.asarray(parameter)))
