"""Uncertainty of identified parameters: standard errors and correlations.

At the identified parameters, with the weighted, column-scaled Jacobian ``J = U diag(s) V^T``
of the problem (``m`` rows of nonzero weight), the weighted residual ``r`` and the solver's
filter factors ``f``, the estimate ``V diag(f / s) U^T r`` has covariance

    C = sigma^2 V diag(f^2 / s^2) V^T,      sigma^2 = |r|^2 / (m - sum(f)),

in the problem's coordinates (``sigma^2`` is the residual variance; 1 if the noise std were
exact). Undoing the column scaling gives the covariance of the parameters in SI units, their
standard errors (square roots of its diagonal) and their correlations.

Directions the filter discards (TSVD) or damps (ridge) get no or little variance: their
uncertainty is a bias, which standard errors do not show. Given the pilot identification (TSVD
at the numerical rank, the least regularised estimate the data supports), the bias is
estimated as what the filter removes from the pilot's estimate ``x_p``, with the sign of
the estimate minus the truth:

    b = -V diag(1 - f) V^T x_p      (in the problem's coordinates; b / D in SI units),

so a user sees, parameter by parameter, where the standard error understates the error. The
estimate carries the pilot's own noise along those directions (``sigma / s_i`` each): where it
is large against the standard error, the parameter is poorly determined either way.

Everything is read from the identification's last linearisation
(:attr:`jaxcal.IdentificationResult.final`): no Jacobian is evaluated again.
"""

from typing import NamedTuple

import equinox as eqx
import numpy as np

from .identify import IdentificationResult
from .._identification.problem import CalibrationProblem


class Correlation(NamedTuple):
    """Two identified parameters whose estimates are strongly correlated."""

    a: str
    b: str
    correlation: float


class ParameterUncertainty(eqx.Module):
    """Result of :func:`parameter_uncertainty`.

    **Fields:**

    - `names`: the identified parameters.
    - `standard_errors`: (n,) standard error of each, SI units (m or rad).
    - `covariance`: (n, n) their covariance, SI units.
    - `residual_variance`: ``sigma^2`` (dimensionless; about 1 when the stated noise std is right).
    - `degrees_of_freedom`: ``m - sum(f)``.
    - `correlation_threshold`: the ``|r|`` from which a pair is listed.
    - `correlations`: the pairs with ``|r| >= threshold``, strongest first: what the data could
      not tell apart.
    - `bias`: (n,) the estimated bias of each parameter, SI units (see the module docstring);
      None when no pilot was given; zero for least squares (nothing filtered).
    """

    names: tuple = eqx.field(static=True)
    standard_errors: np.ndarray
    covariance: np.ndarray
    residual_variance: float = eqx.field(static=True)
    degrees_of_freedom: float = eqx.field(static=True)
    correlation_threshold: float = eqx.field(static=True)
    correlations: tuple = eqx.field(static=True)
    bias: np.ndarray = None

    def standard_error(self, name: str) -> float:
        return float(self.standard_errors[self.names.index(name)])


def parameter_uncertainty(
    problem: CalibrationProblem,
    identification: IdentificationResult,
    pilot: IdentificationResult = None,
    correlation_threshold: float = 0.9,
) -> ParameterUncertainty:
    """Standard errors (SI units), the residual variance, strong correlations and, given the
    ``pilot`` identification of the same problem, the bias estimate of one identification of
    ``problem`` (see the module docstring)."""
    final = identification.final
    s = np.asarray(final.singular_values)
    vt = np.asarray(final.right_singular_vectors)
    f = np.asarray(final.filter_factors)
    dof = float(problem.n_rows) - float(np.sum(f))
    variance = float(identification.final_residual_norm) ** 2 / max(dof, 1.0)
    gain = np.where(s > 0, f / np.where(s > 0, s, 1.0), 0.0)
    scale = np.asarray(problem.column_scale)
    # A diverged identification has infinite singular values and residuals: the covariance is
    # then not finite, which the result says (null in JSON), without NumPy's warnings.
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        covariance = variance * (vt.T * gain**2) @ vt / np.outer(scale, scale)
        se = np.sqrt(np.maximum(np.diag(covariance), 0.0))
        corr = covariance / np.outer(se, se)
    names = tuple(problem.identified_names)
    pairs = [
        Correlation(names[a], names[b], float(corr[a, b]))
        for a in range(len(names))
        for b in range(a + 1, len(names))
        if np.isfinite(corr[a, b]) and abs(corr[a, b]) >= correlation_threshold
    ]
    pairs.sort(key=lambda p: -abs(p.correlation))
    bias = None
    if pilot is not None:
        bias = -(vt.T @ ((1.0 - f) * (vt @ np.asarray(pilot.coordinates)))) / scale
    return ParameterUncertainty(names, se, covariance, variance, dof, correlation_threshold, tuple(pairs), bias)
