"""Uncertainty of identified parameters: standard errors and correlations.

At the identified parameters, with the weighted, column-scaled Jacobian ``J = U diag(s) V^T``
(``m`` rows), the weighted residual ``r`` and the solver's filter factors ``f``, the estimate
``V diag(f / s) U^T r`` has covariance

    C = sigma^2 V diag(f^2 / s^2) V^T,      sigma^2 = |r|^2 / (m - sum(f)),

in scaled units (``sigma^2`` is the residual variance; 1 if the noise std were exact). Undoing
the column scaling gives the covariance of the parameters in SI units, their standard errors
(square roots of its diagonal) and their correlations. Directions the filter discards (TSVD)
or damps (ridge) get no or little variance: their uncertainty is then a bias, which standard
errors do not show; the filter factors in the result say where that happens.
"""

import jax.numpy as jnp
import numpy as np

from ._identification import _weighted_problem
from ._manipulator import flatten_parameters, parameter_names


def parameter_uncertainty(manipulator, measurement, data, identification, base_indices,
                          correlation_threshold: float = 0.9) -> dict:
    """Standard errors (SI units), the residual variance and strong correlations.

    Returns ``{"standard_errors": {name: se}, "residual_variance", "degrees_of_freedom",
    "correlations": [{"a", "b", "correlation"}, ...]}`` (pairs with ``|corr| >= threshold``).
    """
    nominal, unflatten = flatten_parameters(manipulator.nominal_parameters())
    flat, _ = flatten_parameters(identification.params)
    base = tuple(int(i) for i in base_indices)
    jacobian0, _, _, _ = _weighted_problem(manipulator, measurement, data, nominal, unflatten, base)
    scale = jnp.linalg.norm(jacobian0, axis=0)
    scale = jnp.where(scale > 0, scale, 1.0)
    jacobian, residual, _, _ = _weighted_problem(manipulator, measurement, data, flat, unflatten, base)
    u, s, vt = np.linalg.svd(np.asarray(jacobian / scale), full_matrices=False)
    f = np.asarray(identification.filter_factors)
    dof = residual.shape[0] - float(np.sum(f))
    variance = float(np.sum(np.asarray(residual) ** 2) / max(dof, 1.0))
    gain = np.where(s > 0, f / np.where(s > 0, s, 1.0), 0.0)
    scaled_cov = variance * (vt.T * gain**2) @ vt
    cov = scaled_cov / np.outer(np.asarray(scale), np.asarray(scale))
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    names = [parameter_names(identification.params)[i] for i in base]
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    pairs = []
    for a in range(len(base)):
        for b in range(a + 1, len(base)):
            if np.isfinite(corr[a, b]) and abs(corr[a, b]) >= correlation_threshold:
                pairs.append({"a": names[a], "b": names[b], "correlation": float(corr[a, b])})
    pairs.sort(key=lambda p: -abs(p["correlation"]))
    return {
        "standard_errors": dict(zip(names, se.tolist())),
        "residual_variance": variance,
        "degrees_of_freedom": dof,
        "correlation_threshold": correlation_threshold,
        "correlations": pairs,
    }
