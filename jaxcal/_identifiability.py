"""Which geometric parameters the measurements can identify, found numerically.

The reference study removes redundant error parameters by hand, until the identification
matrix is nonsingular. jaxcal does it from the stacked, weighted identification Jacobian ``J``
(rows: measured components / std; columns: flat parameters):

1. Columns are scaled to unit norm (``Jn = J D^-1``), so that the answer does not depend on the
   units of the parameters (m against rad). A column whose norm is below ``rtol`` times the
   largest column norm is a parameter with no effect on the measurements: it is set to zero
   first (normalising it would blow rounding noise up to a unit column).
2. The numerical rank is the number of singular values of ``Jn`` above
   ``rtol * sigma_max``. Exact redundancies sit at the level of rounding (about 1e-14 relative
   here) and the weakest identifiable direction orders of magnitude above the default
   ``rtol = 1e-8``; both are reported (``singular_values``) so the gap can be checked.
3. A base (identifiable) parameter set is chosen by QR with column pivoting of ``Jn``
   (Businger-Golub: at each step the column with the largest norm orthogonal to those already
   chosen): the first ``rank`` pivots. Ties (equal norms to 1e-9 relative, as for two columns
   with the same effect) go to the parameter that comes first in the flat order, so models list
   the parameters they would rather keep (actuator offsets, link lengths) first. Every other parameter ``j`` is written as the combination of base
   columns that reproduces its effect, ``J_j = sum_k c_jk J_k``: a change of ``p_j`` is
   indistinguishable from changes ``c_jk p_j`` of the base parameters, so what is identified
   is the combination ``p_k + sum_j c_jk p_j``.
"""

import equinox as eqx
import jax
import numpy as np

from ._errors import JaxcalInputError

#: Default relative tolerance on singular values for the numerical rank.
RANK_RTOL = 1e-8

#: Coefficients of an absorbing combination below this (relative to the largest) are dropped.
_COEFFICIENT_CUTOFF = 1e-8


class IdentifiabilityReport(eqx.Module):
    """Result of :func:`identifiability`.

    **Fields:**

    - `n_params`: number of parameters in the complete set.
    - `rank`: numerical rank of the identification Jacobian.
    - `base_indices`: (rank,) flat indices of the identifiable (base) parameters, ascending.
    - `eliminated_indices`: (n_params - rank,) flat indices of the eliminated ones.
    - `absorbed_by`: for each eliminated parameter, ``((base_index, coefficient), ...)``: its
      effect equals the base parameters' with these coefficients (units: base unit per
      eliminated unit); empty for a parameter with no effect on the measurements at all.
    - `singular_values`: (n_params,) of the column-normalised Jacobian, descending.
    - `condition_number`: ``sigma_1 / sigma_rank`` of the column-normalised Jacobian.
    - `rtol`: the tolerance used for the rank.
    - `names`: names of all parameters (flat order).
    """

    n_params: int = eqx.field(static=True)
    rank: int = eqx.field(static=True)
    base_indices: tuple = eqx.field(static=True)
    eliminated_indices: tuple = eqx.field(static=True)
    absorbed_by: tuple = eqx.field(static=True)
    singular_values: np.ndarray
    condition_number: float = eqx.field(static=True)
    rtol: float = eqx.field(static=True)
    names: tuple = eqx.field(static=True)

    @property
    def identifiable(self) -> list:
        """Names of the base parameters."""
        return [self.names[i] for i in self.base_indices]

    @property
    def unidentifiable(self) -> list:
        """One dict per eliminated parameter: its name and the combination that absorbs it."""
        return [
            {
                "name": self.names[j],
                "absorbed_by": {self.names[k]: c for k, c in combination},
                "reason": (
                    "same effect as a combination of identifiable parameters"
                    if combination
                    else "no effect on the measured components"
                ),
            }
            for j, combination in zip(self.eliminated_indices, self.absorbed_by)
        ]

    def as_dict(self) -> dict:
        """JSON-ready summary."""
        return {
            "n_params": self.n_params,
            "rank": self.rank,
            "identifiable": self.identifiable,
            "unidentifiable": self.unidentifiable,
            "singular_values": [float(s) for s in self.singular_values],
            "condition_number": self.condition_number,
            "rank_rtol": self.rtol,
        }


def _pivot_order(columns, count):
    """First ``count`` pivots of QR with column pivoting, ties to the lowest index."""
    residual = np.array(columns, dtype=np.float64)
    chosen = []
    for _ in range(count):
        norms = np.linalg.norm(residual, axis=0)
        norms[chosen] = -1.0
        best = int(np.flatnonzero(norms >= norms.max() * (1.0 - 1e-9))[0])
        direction = residual[:, best] / norms[best]
        for _ in range(2):  # Gram-Schmidt twice keeps the columns orthogonal to rounding
            residual -= np.outer(direction, direction @ residual)
        chosen.append(best)
    return chosen


def identifiability(jacobian, names=None, rtol: float = RANK_RTOL) -> IdentifiabilityReport:
    """Numerical rank, base parameter set and absorbed combinations of a Jacobian.

    **Arguments:**

    - `jacobian`: (n_rows, n_params) stacked, weighted identification Jacobian (for example
      :meth:`jaxcal.IdentificationJacobian.weighted`).
    - `names`: n_params parameter names; ``p0, p1, ...`` by default.
    - `rtol`: singular values below ``rtol * sigma_max`` count as zero.

    Runs on the host (NumPy/SciPy): it is an analysis of concrete numbers, done once per design.
    """
    jac = np.asarray(jax.device_get(jacobian), dtype=np.float64)
    if jac.ndim != 2:
        raise JaxcalInputError(f"jacobian must be 2-D (n_rows, n_params), got shape {jac.shape}")
    n_rows, n_params = jac.shape
    if names is None:
        names = [f"p{i}" for i in range(n_params)]
    if len(names) != n_params:
        raise JaxcalInputError(f"got {len(names)} names for {n_params} Jacobian columns")
    if not np.all(np.isfinite(jac)):
        bad_row, bad_col = np.argwhere(~np.isfinite(jac))[0]
        raise JaxcalInputError(
            f"jacobian has non-finite entries (first at row {bad_row}, column {bad_col}: "
            f"{names[bad_col]}); did forward kinematics fail at some pose?"
        )
    if not 0.0 < rtol < 1.0:
        raise JaxcalInputError(f"rtol must lie in (0, 1), got {rtol}")

    scale = np.linalg.norm(jac, axis=0)
    no_effect = scale <= rtol * max(float(np.max(scale, initial=0.0)), 1e-300)
    scale = np.where(no_effect, 1.0, scale)
    normalised = np.where(no_effect, 0.0, jac / scale)
    singular_values = np.linalg.svd(normalised, compute_uv=False)
    full = np.zeros(n_params)
    full[: singular_values.size] = singular_values
    sigma_max = full[0] if full[0] > 0 else 1.0
    rank = int(np.sum(full > rtol * sigma_max))

    pivots = _pivot_order(normalised, rank)
    base = tuple(sorted(pivots))
    eliminated = tuple(j for j in range(n_params) if j not in set(pivots))

    absorbed = []
    if eliminated and rank > 0:
        coefficients, *_ = np.linalg.lstsq(
            normalised[:, list(base)], normalised[:, list(eliminated)], rcond=None
        )
        for column, j in enumerate(eliminated):
            c = coefficients[:, column]
            keep = np.abs(c) > _COEFFICIENT_CUTOFF * max(np.max(np.abs(c)), 1e-300)
            absorbed.append(
                tuple(
                    (base[k], float(c[k] * scale[j] / scale[base[k]]))
                    for k in np.flatnonzero(keep)
                )
            )
    else:
        absorbed = [() for _ in eliminated]

    condition = float(full[0] / full[rank - 1]) if rank > 0 else float("inf")
    return IdentifiabilityReport(
        n_params=n_params,
        rank=rank,
        base_indices=base,
        eliminated_indices=eliminated,
        absorbed_by=tuple(absorbed),
        singular_values=full,
        condition_number=condition,
        rtol=rtol,
        names=tuple(names),
    )
