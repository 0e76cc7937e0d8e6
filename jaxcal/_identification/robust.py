"""Robust identification against blunders: M-estimation by iteratively reweighted least squares.

A campaign has blunders (a broken beam, a bumped reflector): poses whose residual is many noise
standard deviations, which pull a least-squares fit by their square. An M-estimator gives each
pose ``k`` a weight ``w_k`` from its standardised residual ``u_k`` and solves the weighted
problem again at every iterate (IRLS; Huber, *Robust Statistics*, 1981; Holland and Welsch,
1977). In jaxcal the weights enter the problem's linearisation (:class:`jaxcal.
CalibrationProblem` with ``robust=``): each pose's rows are multiplied by ``sqrt(w_k)``, and the
weights are recomputed from the residual at every point the problem is linearised at, so the
identification's one compiled loop is the IRLS loop, and sweeps, batches, rules and
uncertainty see the reweighted problem without knowing of it. Its fixed point is the
M-estimate.

Per pose, from its residual ``r_k`` (dof,) already divided by the noise std of each component
(dimensionless):

    u_k = |r_k| / (s sqrt(dof)),

the pose's RMS standardised residual, with the scale ``s``:

- ``scale="mad"`` (the default): ``s = median_k(|r_k| / sqrt(dof)) / m_dof``, the median of the
  poses' RMS residuals, made consistent for Gaussian noise by ``m_dof = sqrt(median(chi2_dof) /
  dof)`` (0.888, 0.933, 0.944 for 3, 5, 6 DOF): the MAD of a residual that is a vector per pose.
  It follows the fit down from the start and does not rely on the stated noise;
- ``scale="stated"``: ``s = 1``, the stated noise std is taken as right.

Weights (``c``: the tuning constant):

- Huber: ``w = min(1, c / u)``, ``c = 1.345``;
- Tukey's bisquare: ``w = (1 - (u / c)^2)^2`` for ``u < c``, else 0, ``c = 4.685``.

These are the classical constants of 95 % efficiency at the normal distribution for a scalar
residual. For a pose of 3 to 6 components ``u`` concentrates near 1 (its 99.9 % quantile is 1.93
at 6 DOF, 2.33 at 3 DOF), so on clean data Tukey leaves every pose at a weight near 1 and Huber
down-weights the upper tail a little (``u > 1.345``: 9 % of clean 6-DOF poses, mildly): the
robust fit equals the plain one within noise. A pose is reported as an outlier when its weight
is below :data:`OUTLIER_WEIGHT` (0.5: ``u`` above 2.69 for Huber, 2.54 for Tukey), which a clean
pose rarely reaches (6 DOF: probability 1e-7; 3 DOF: 2e-4 under Tukey).

Poses of zero row weight (left out, as by the hold-out rule) take no part in the scale and keep
weight zero.

**The loop** (:func:`jaxcal.identify`). Weights that change at every Gauss-Newton iterate do
not settle where a blunder pulls an ill-conditioned fit far (a least-squares step of 0.1 in a
weak direction makes every residual large, the scale follows, the blunder's weight returns to
1, and the cycle repeats: we saw it on the 3-PRS). So the weights are held while the
iteration settles, the classical IRLS of an outer re-weighting around an inner solve, in the
same ``while_loop``: they start from the residual at the start, and are recomputed from the
residual at the current iterate whenever the update computed with them would move no parameter
by more than :data:`REWEIGHT_TOLERANCE` (1 um or 1 urad); the update is then solved again with
the new weights (one more SVD, no Jacobian). The identification has converged when an update
computed with weights just recomputed is below the step tolerance: the weights are those of
the returned iterate. Residual norms in the history are those of the weights then in force.
Robust identification needs more iterations than a plain one (each re-weighting costs a few).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._core.errors import JaxcalInputError
from .._measurement.prediction import predict_measurements

#: The robust losses and their default tuning constants (see the module docstring).
ROBUST_LOSSES = {"huber": 1.345, "tukey": 4.685}
#: How the scale of the standardised residuals is found.
ROBUST_SCALES = ("mad", "stated")
#: A pose whose robust weight is below this is reported as an outlier.
OUTLIER_WEIGHT = 0.5
#: The weights are recomputed once an update moves no parameter by more than this (m or rad).
REWEIGHT_TOLERANCE = 1e-6
# sqrt(median(chi2_dof) / dof): the median RMS standardised residual of a pose under Gaussian noise.
# (scipy.stats.chi2.ppf(0.5, dof), written out: no SciPy import for six numbers.)
_MEDIAN_RMS = {1: 0.67449, 2: 0.832555, 3: 0.888064, 4: 0.916064, 5: 0.932894, 6: 0.944115}


class RobustLoss(eqx.Module):
    """A robust loss for identification (see the module docstring).

    **Arguments:**

    - `loss`: ``"huber"`` or ``"tukey"``.
    - `tuning_constant`: ``c`` (dimensionless, in units of the scale); 1.345 for Huber, 4.685
      for Tukey by default.
    - `scale`: ``"mad"`` (the default) or ``"stated"``.

    A static, hashable value (like :class:`jaxcal.Measurement`), so a robust problem passes
    through ``jit`` and ``vmap`` as its arrays alone.
    """

    loss: str = eqx.field(static=True, default="huber")
    tuning_constant: float = eqx.field(static=True, default=None)
    scale: str = eqx.field(static=True, default="mad")

    def __init__(self, loss: str = "huber", tuning_constant: float = None, scale: str = "mad"):
        if loss not in ROBUST_LOSSES:
            raise JaxcalInputError(f"unknown robust loss {loss!r}; known: {', '.join(ROBUST_LOSSES)}")
        if scale not in ROBUST_SCALES:
            raise JaxcalInputError(f"unknown robust scale {scale!r}; known: {', '.join(ROBUST_SCALES)}")
        if tuning_constant is None:
            tuning_constant = ROBUST_LOSSES[loss]
        if isinstance(tuning_constant, bool) or not (isinstance(tuning_constant, (int, float)) and tuning_constant > 0):
            raise JaxcalInputError(f"the tuning constant must be a positive number, got {tuning_constant!r}")
        self.loss, self.tuning_constant, self.scale = loss, float(tuning_constant), scale

    def weight(self, u):
        """Weights (same shape) of standardised residuals ``u >= 0``."""
        c = self.tuning_constant
        if self.loss == "huber":
            return jnp.minimum(1.0, c / jnp.maximum(u, 1e-300))
        return jnp.where(u < c, (1.0 - (u / c) ** 2) ** 2, 0.0)

    def standardised(self, residual, active):
        """``(u (N,), s)``: each pose's standardised residual and the scale, from weighted
        residuals (N, dof) of the poses ``active`` (N,) bool."""
        dof = residual.shape[-1]
        rms = jnp.linalg.norm(residual, axis=-1) / np.sqrt(dof)
        if self.scale == "stated":
            s = jnp.asarray(1.0)
        else:
            s = jnp.nanmedian(jnp.where(active, rms, jnp.nan)) / _MEDIAN_RMS[dof]
            s = jnp.where(jnp.isfinite(s) & (s > 0), s, 1.0)
        return rms / s, s

    def pose_weights(self, residual, active):
        """Robust weights (N,) of the poses from their weighted residuals (N, dof); zero where
        not ``active``. Not differentiated through: IRLS holds them fixed within a step."""
        residual = jax.lax.stop_gradient(residual)
        u, _ = self.standardised(residual, active)
        return jnp.where(active, self.weight(u), 0.0)


def reweighted(jacobian, residual, weights, dof: int):
    """A linearisation's rows, (rows, n) and (rows,), with each pose's ``dof`` data rows (the
    first ``N * dof``) multiplied by ``sqrt(weights)`` (N,); prior rows below them are kept."""
    data_factor = jnp.repeat(jnp.sqrt(weights), dof)
    factor = jnp.concatenate([data_factor, jnp.ones(residual.shape[0] - data_factor.shape[0])])
    return jacobian * factor[:, None], residual * factor


def data_residual_weights(robust: "RobustLoss", residual, row_weights, dof: int):
    """Robust weights (N,) from a linearisation's weighted residual (its first N * dof entries
    are the data's, multiplied by the row weights, which are divided out here)."""
    n = row_weights.shape[0]
    active = row_weights > 0
    data = residual[: n * dof].reshape(n, dof) / jnp.where(active, row_weights, 1.0)[:, None]
    return robust.pose_weights(data, active)


def check_robust(robust) -> "RobustLoss":
    """``robust`` as a :class:`RobustLoss` (None stays None; a loss name takes its defaults)."""
    if robust is None or isinstance(robust, RobustLoss):
        return robust
    if isinstance(robust, str):
        return RobustLoss(robust)
    raise JaxcalInputError(f"robust must be None, 'huber', 'tukey' or a jaxcal.RobustLoss, got {robust!r}")


class PoseResiduals(eqx.Module):
    """Result of :func:`pose_residuals`: each pose's residual and robust weight at the result
    of an identification.

    **Fields:**

    - `residuals`: (N, dof) measured minus predicted, m and rad.
    - `standardised_residuals`: (N,) ``u_k`` (see the module docstring; the problem's robust
      scale, or the MAD scale without a robust loss).
    - `scale`: ``s``, the scale of the standardised residuals (1 for ``scale="stated"``).
    - `weights`: (N,) the identification's robust weight of each pose (1 for every pose of
      positive row weight without a robust loss; 0 for poses of zero row weight).
    - `outliers`: the indices of the poses of weight below :data:`OUTLIER_WEIGHT` (a tuple).
    """

    residuals: np.ndarray
    standardised_residuals: np.ndarray
    scale: float
    weights: np.ndarray
    outliers: tuple


def pose_residuals(problem, identification) -> PoseResiduals:
    """The residuals and robust weights of the poses of ``problem`` (a
    :class:`jaxcal.CalibrationProblem`) at the result ``identification`` of its
    identification (one, not a batch), and its outliers."""
    data, measurement = problem.data, problem.measurement
    prediction, _ = predict_measurements(problem.manipulator, identification.params, data.actuators, measurement)
    residuals = np.asarray(data.measured - prediction)
    active = jnp.asarray(data.row_weights) > 0
    u, s = (problem.robust or RobustLoss()).standardised(jnp.asarray(residuals) * measurement.weights[None, :], active)
    weights = np.asarray(identification.pose_weights)
    outliers = tuple(int(i) for i in np.flatnonzero(np.asarray(active) & (weights < OUTLIER_WEIGHT)))
    return PoseResiduals(residuals, np.asarray(u), float(s), weights, outliers)
