"""Choosing the ridge parameter ``mu`` or the truncation rank ``k`` without trial and error.

The rules look at the linearised problem at the starting parameters, ``J dp ~= r`` (weighted,
column-scaled ``J``, (m, n); weighted ``r``, so the noise has unit variance), through one SVD
``J = U diag(s) V^T`` with ``beta = U^T r``. For every grid value, with filter factors ``f``:

- residual norm^2 ``rho = sum((1 - f)^2 beta^2) + |r_perp|^2`` (``r_perp``: the part of ``r``
  outside the range of ``J``);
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
- ``holdout``: validation on held-out poses, see :func:`jaxcal.calibrate` (it needs the full
  nonlinear identification, not only the SVD).

Every function here is jit-compatible and evaluates the whole grid at once.
"""

import jax.numpy as jnp

RULES = ("gcv", "lcurve", "discrepancy", "holdout")


def linearised_curves(jacobian, residual, filter_factor_grid):
    """``(rho, eta, effective)`` (G,) each for filter factors (G, n) of the SVD of ``jacobian``.

    ``filter_factor_grid`` is a function of the singular values (n,) returning (G, n).
    """
    u, s, _ = jnp.linalg.svd(jacobian, full_matrices=False)
    beta = u.T @ residual
    outside = jnp.maximum(residual @ residual - beta @ beta, 0.0)
    return spectral_curves(s, beta, outside, filter_factor_grid)


def spectral_curves(singular_values, beta, outside, filter_factor_grid):
    """:func:`linearised_curves` from the SVD coordinates of the problem: singular values
    ``s`` (n,), ``beta = U^T r`` (n,) and ``outside = |r_perp|^2``."""
    f = filter_factor_grid(singular_values)
    rho = jnp.sum(((1.0 - f) * beta) ** 2, axis=-1) + outside
    inverse_s = jnp.where(singular_values > 0, 1.0 / jnp.where(singular_values > 0, singular_values, 1.0), 0.0)
    eta = jnp.sum((f * beta * inverse_s) ** 2, axis=-1)
    return rho, eta, jnp.sum(f, axis=-1)


def choose_gcv(rho, effective, n_rows):
    """Grid index minimising ``rho / (n_rows - effective)^2``."""
    return jnp.argmin(rho / (n_rows - effective) ** 2)


def choose_lcurve(rho, eta):
    """Grid index of the corner of the log-log L-curve.

    The corner is taken as the point nearest the lower-left corner of the curve's bounding box,
    with both log axes scaled to [0, 1]. Unlike the maximum of a finite-difference curvature,
    this holds up on the jagged, discrete curve of TSVD as well as on ridge's smooth one.
    """
    x = 0.5 * jnp.log(rho)
    y = 0.5 * jnp.log(jnp.maximum(eta, 1e-300))

    def unit(v):
        return (v - jnp.min(v)) / jnp.maximum(jnp.max(v) - jnp.min(v), 1e-300)

    return jnp.argmin(unit(x) ** 2 + unit(y) ** 2)


def choose_discrepancy(rho, regularisation_order, n_rows, tau=1.05):
    """Most regularised grid index whose residual ``rho <= tau^2 n_rows``.

    ``regularisation_order`` (G,) ranks the grid from least to most regularised (``mu``
    itself for ridge, ``-k`` for TSVD). Falls back to the least regularised value when no
    grid value fits the noise (the model error then exceeds the noise).
    """
    fits = rho <= tau**2 * n_rows
    score = jnp.where(fits, regularisation_order, -jnp.inf)
    least = jnp.argmin(regularisation_order)
    return jnp.where(jnp.any(fits), jnp.argmax(score), least)


def ridge_filter_grid(ridge_parameters):
    """Filter-factor function (n,) -> (G, n) for a grid of ridge parameters (G,)."""
    mu = jnp.asarray(ridge_parameters)[:, None]
    return lambda s: s**2 / (s**2 + mu)


def tsvd_filter_grid(truncation_ranks):
    """Filter-factor function (n,) -> (G, n) for a grid of truncation ranks (G,)."""
    k = jnp.asarray(truncation_ranks)[:, None]
    return lambda s: (jnp.arange(s.shape[0]) < k).astype(s.dtype)
