"""Manufacturing tolerances as priors: maximum a posteriori (MAP) identification.

A parameter's tolerance (a standard deviation ``sigma_j`` in its unit, m or rad, known from the
drawings or the inspection of the parts) is a Gaussian prior ``p_j ~ N(p_ref,j, sigma_j^2)``
about the reference (nominal) value. The MAP estimate minimises

    |W (y - f(p))|^2 + sum_j ((p_j - p_ref,j) / sigma_j)^2,

the weighted residual plus one *prior row* per identified parameter. In the problem's
coordinates ``x = D (p_I - p_ref,I)`` a prior row reads ``x_j / (D_j sigma_j)``: the
linearisation (:meth:`jaxcal.CalibrationProblem.linearise`) appends the rows
``diag(1 / (D sigma))`` to the Jacobian and ``-x / (D sigma)`` to the residual, so Gauss-Newton
with least squares on the augmented problem *is* MAP, and the uncertainty of the result is the
posterior's (the prior rows are rows of the problem). A parameter without a tolerance has
``1 / sigma = 0``: its row is zero and changes nothing.

**MAP or ridge (RE)?** Ridge with parameter ``mu`` is MAP with the prior ``sigma_j = 1 /
(sqrt(mu) D_j)``: the same pull in every direction of the column-scaled coordinates, of a
strength a rule (GCV, L-curve, ...) picks from the data, with no physical meaning per
parameter (the tests check the identity). Pick MAP (``--prior`` with ``--method ls``) when the
tolerances are known: each parameter is pulled by its own tolerance, nothing is chosen from
the data, unidentifiable combinations stay at what the tolerances make most likely, and the
standard errors are the posterior's. Pick RE (or TSVD) when they are not, or when the stated
tolerances are doubtful: the rule then finds the regularisation the data supports. Combining
a prior with RE or TSVD regularises twice.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np

from .._core.arrays import device_array
from .._core.errors import JaxcalInputError
from .._kinematics.parameters import AbstractParameters, parameter_names, parameter_units


def _std(value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise JaxcalInputError(f"{what}: the standard deviation must be a number, got {value!r}")
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise JaxcalInputError(f"{what}: the standard deviation must be a positive finite number, got {value!r}")
    return value


def prior_standard_deviations(params: AbstractParameters, parameters=None, kinds=None, default=None) -> np.ndarray:
    """The prior standard deviation of every flat parameter (n_params,), SI units, ``inf``
    where there is none.

    **Arguments** (each a mapping to a std in SI units, m or rad; a later one wins):

    - `default`: by unit, ``{"m": 1e-4, "rad": 1e-3}``;
    - `kinds`: by parameter kind, the field of the parameters pytree (``"link_length"``: every
      chain's link length);
    - `parameters`: by name (``"platform_joint[0].x"``, :func:`jaxcal.parameter_names`).

    Raises :class:`jaxcal.JaxcalInputError` naming a unit, kind or parameter the model does not
    have.
    """
    names, units = parameter_names(params), parameter_units(params)
    kinds_of = [n.split("[")[0].split(".")[0] for n in names]
    std = np.full(len(names), np.inf)
    for unit, value in (default or {}).items():
        if unit not in ("m", "rad"):
            raise JaxcalInputError(f"prior default: unknown unit {unit!r}; use 'm' or 'rad'")
        std[[u == unit for u in units]] = _std(value, f"prior default for {unit!r}")
    known_kinds = list(dict.fromkeys(kinds_of))
    for kind, value in (kinds or {}).items():
        if kind not in known_kinds:
            raise JaxcalInputError(
                f"prior for kind {kind!r}: the model has no such parameter kind; its kinds are {', '.join(known_kinds)}"
            )
        std[[k == kind for k in kinds_of]] = _std(value, f"prior for kind {kind!r}")
    for name, value in (parameters or {}).items():
        if name not in names:
            raise JaxcalInputError(
                f"prior for parameter {name!r}: the model has no such parameter (see its parameter names, "
                f"e.g. {names[0]!r}, {names[-1]!r})"
            )
        std[names.index(name)] = _std(value, f"prior for parameter {name!r}")
    return std


def prior_precision(params: AbstractParameters, prior) -> jnp.ndarray:
    """``1 / sigma`` (n_params,) of a prior: None (no prior: None), a mapping name -> std (SI),
    or an (n_params,) array of stds (``inf``: none)."""
    if prior is None:
        return None
    if isinstance(prior, dict):
        prior = prior_standard_deviations(params, parameters=prior)
    n = len(parameter_names(params))
    if isinstance(prior, jax.core.Tracer):
        if prior.shape != (n,):
            raise JaxcalInputError(f"a prior array must have one std per parameter, shape ({n},), got {tuple(prior.shape)}")
        return 1.0 / jnp.asarray(prior, dtype=jnp.float64)
    std = np.asarray(prior, dtype=np.float64)  # on the host: no program of its own
    if std.shape != (n,):
        raise JaxcalInputError(f"a prior array must have one std per parameter, shape ({n},), got {tuple(std.shape)}")
    if not np.all(std > 0):
        raise JaxcalInputError("prior standard deviations must be positive (inf for none)")
    return device_array(1.0 / std)
