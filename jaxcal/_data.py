"""Measurements for identification: :class:`CalibrationData`."""

import equinox as eqx
import jax
import jax.numpy as jnp


class CalibrationData(eqx.Module):
    """Measured poses of a machine, in SI units.

    **Fields:**

    - `actuators`: (N, n_actuators) commanded actuator inputs, m.
    - `measured`: (N, dof) measured components, m and rad (see :class:`jaxcal.Measurement`).
    - `row_weights`: (N,) relative weight of each pose (1 by default), multiplying the
      measurement model's ``1 / std`` weights. A weight of zero leaves the pose out while
      keeping the shapes, and so the compiled programs, of the whole data set.
    """

    actuators: jax.Array
    measured: jax.Array
    row_weights: jax.Array

    def __init__(self, actuators, measured, row_weights=None):
        self.actuators = jnp.asarray(actuators, dtype=jnp.float64)
        self.measured = jnp.asarray(measured, dtype=jnp.float64)
        self.row_weights = (
            jnp.ones(self.actuators.shape[:-1])
            if row_weights is None
            else jnp.asarray(row_weights, dtype=jnp.float64)
        )

    @property
    def n_poses(self) -> int:
        return self.actuators.shape[-2]

    def subset(self, index) -> "CalibrationData":
        """The poses ``index`` (an integer array) as a new :class:`CalibrationData`."""
        return CalibrationData(self.actuators[index], self.measured[index], self.row_weights[index])

    def masked(self, keep) -> "CalibrationData":
        """The same poses with those outside the boolean mask ``keep`` (N,) weighted zero."""
        return CalibrationData(self.actuators, self.measured, self.row_weights * jnp.asarray(keep, jnp.float64))

    def repeated(self, count: int) -> "CalibrationData":
        """This data set stacked ``count`` times along a new leading axis (for batches)."""
        return jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (count, *a.shape)), self)
