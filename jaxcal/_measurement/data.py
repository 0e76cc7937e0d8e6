"""Measurements for identification: :class:`CalibrationData`."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._core.arrays import device_array
from .._core.errors import JaxcalInputError

class CalibrationData(eqx.Module):
    """Measured poses of a machine, in SI units.

    **Fields:**

    - `actuators`: (N, n_actuators) commanded actuator inputs, m.
    - `measured`: (N, dof) measured components, m and rad (see :class:`jaxcal.Measurement`).
    - `row_weights`: (N,) relative weight of each pose (1 by default), multiplying the
      measurement model's ``1 / std`` weights. A weight of zero leaves the pose out while
      keeping the shapes, and so the compiled programs, of the whole data set.
    """

    actuators: Float[Array, "N n_actuators"]
    measured: Float[Array, "N dof"]
    row_weights: Float[Array, " N"]

    def __init__(self, actuators, measured, row_weights=None):
        self.actuators = device_array(actuators, jnp.float64)
        self.measured = device_array(measured, jnp.float64)
        self.row_weights = (
            device_array(np.ones(self.actuators.shape[:-1]))
            if row_weights is None
            else device_array(row_weights, jnp.float64)
        )

    @property
    def n_poses(self) -> int:
        return self.actuators.shape[-2]

    def subset(self, index) -> "CalibrationData":
        """The poses ``index`` (an integer array) as a new :class:`CalibrationData`."""
        return CalibrationData(self.actuators[index], self.measured[index], self.row_weights[index])

    def padded_to(self, n_poses: int) -> "CalibrationData":
        """The same data with copies of the first pose appended, weighted zero, up to
        ``n_poses`` poses: the same identification, in the shape of another data set of that
        many poses (see :func:`pose_bucket`). On the host; no compiled program."""
        count = self.n_poses
        if n_poses < count:
            raise JaxcalInputError(f"cannot pad {count} poses to {n_poses}")
        extra = n_poses - count

        def pad(array, value=None):
            array = np.asarray(array)
            fill = np.repeat(array[:1], extra, axis=0) if value is None else np.full(extra, value)
            return np.concatenate([array, fill])

        return CalibrationData(pad(self.actuators), pad(self.measured), pad(self.row_weights, 0.0))

    def masked(self, keep) -> "CalibrationData":
        """The same poses with those outside the boolean mask ``keep`` (N,) weighted zero."""
        return CalibrationData(self.actuators, self.measured, self.row_weights * jnp.asarray(keep, jnp.float64))

    def repeated(self, count: int) -> "CalibrationData":
        """This data set stacked ``count`` times along a new leading axis (for batches)."""
        return jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (count, *a.shape)), self)


#: The pose counts a measurement file is padded to (:func:`pose_bucket`): each step at most
#: 1.5 times the last (8, 12, 16, 24, 32, 48, ...), so padding adds at most half the
#: arithmetic, while every file of a length within one step reuses the same compiled programs.
def pose_bucket(n_poses: int) -> int:
    """The smallest of ``8, 12, 16, 24, 32, 48, 64, 96, ...`` (``2^k`` and ``1.5 * 2^k``) that
    holds ``n_poses``."""
    bucket = 8
    while bucket < n_poses:
        half = bucket // 2
        bucket = bucket + half if bucket & (bucket - 1) == 0 else bucket + bucket // 3
    return bucket
