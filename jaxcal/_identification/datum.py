"""The datum: how a problem whose parameters duplicate freedoms of each other (the frame
parameters of :class:`jaxcal.MeasurementFrames` against the geometry) fixes them.

Among all the parameter sets that explain the measurements equally, the datum takes the one
whose geometry deviates least from the reference in tolerance units (:func:`datum_metric`):
the inner constraints of free-network adjustment (``jaxcal._identification.frames`` explains
why, and what it defines). :func:`gauge_basis` gives the duplicated directions from the
identification Jacobian, :func:`datum_constraints` the constraint rows a
:class:`jaxcal.CalibrationProblem` appends.
"""

import jax.numpy as jnp
import numpy as np

from .._kinematics.parameters import parameter_units
from .identifiability import RANK_RTOL


#: The datum's units of a geometric deviation (m, rad): those of the tolerances a real machine
#: is built to, and of the errors jaxcal simulates (0.1 mm, 1 mrad).
DATUM_LENGTH_UNIT, DATUM_ANGLE_UNIT = 1e-4, 1e-3


def datum_metric(units, index):
    """(len(index),) weights ``1 / unit^2`` of the flat parameters ``index`` (units: the flat
    ``"m"`` / ``"rad"`` list): the datum's measure of a geometry's deviation."""
    return np.asarray([1.0 / (DATUM_LENGTH_UNIT if units[i] == "m" else DATUM_ANGLE_UNIT) ** 2 for i in index])


def gauge_basis(jacobian, is_gauge):
    """``(basis, unseen)`` for a ``jacobian`` (rows, n) whose k gauge columns duplicate
    freedoms of the others.

    - `basis`: (n, k) for each gauge column j, the direction ``e_j + c_j`` with
      ``c_j = -pinv(J_other) J_j`` on the other columns: the minimum-norm combination, with no
      part along the directions the other columns cannot see at all (a 5-DOF measurement's
      spin, say).
    - `unseen`: (n, n) the orthogonal projector onto those directions of the other columns
      (zero on the gauge columns): what no datum may fix, so that the datum leaves them to the
      method as it would without the frames.

    ``is_gauge``: (n,) bool, a NumPy array (static). Jit- and vmap-compatible."""
    gauge, other = np.flatnonzero(is_gauge), np.flatnonzero(~is_gauge)
    u, s, vt = jnp.linalg.svd(jacobian[:, other], full_matrices=False)
    seen = s > RANK_RTOL * s[..., :1]
    combination = -(vt.T * jnp.where(seen, 1.0 / s, 0.0)) @ (u.T @ jacobian[:, gauge])  # (n_other, k)
    n = jacobian.shape[1]
    basis = jnp.zeros((n, gauge.size), dtype=jacobian.dtype)
    basis = basis.at[other].set(combination).at[gauge].set(jnp.eye(gauge.size, dtype=jacobian.dtype))
    # Directions of the other columns beyond their rank: those of vt's rows that are not seen,
    # and every direction vt (rows: min(rows, n_other)) does not reach.
    projector = jnp.eye(other.size, dtype=jacobian.dtype) - (vt.T * seen) @ vt
    unseen = jnp.zeros((n, n), dtype=jacobian.dtype).at[np.ix_(other, other)].set(projector)
    return basis, unseen


def datum_constraints(manipulator, identified, reference, jacobian, column_scale):
    """(k, n) orthonormal rows ``C`` of the datum ``C x = 0`` that fixes the k freedoms the
    identified gauge parameters duplicate, or None where there are none.

    The freedoms are the k directions ``G`` (n, k) of :func:`gauge_basis` at the start (k = the
    number of identified gauge parameters), in the column-scaled coordinates. Among the
    parameters equivalent to the solution along them, the datum takes the one whose geometric
    (non-gauge) parameters deviate least from the reference in tolerance units
    (:func:`datum_metric`): ``G_geo^T W (I - P) (p - p_ref)_geo = 0``, the inner constraints of
    free-network adjustment, with ``P`` the projector onto the directions the geometry's own
    columns cannot see (which the method handles as without frames). The data cannot see these directions, so the rows change nothing
    else the identification finds.
    """
    gauge = set(manipulator.gauge_parameters)
    is_gauge = np.asarray([i in gauge for i in identified])
    k = int(is_gauge.sum())
    if k == 0:
        return None
    weights = datum_metric(parameter_units(reference), identified)
    directions, unseen = gauge_basis(jacobian, is_gauge)  # in x coordinates; p - p_ref = x / D
    metric = jnp.where(jnp.asarray(is_gauge), 0.0, jnp.asarray(weights) / column_scale**2)
    rows = (directions * metric[:, None]).T
    q, _ = jnp.linalg.qr((rows - rows @ unseen).T)
    return q.T
