"""A two-axis inclinometer on the platform: the tilt of the platform normal about the base's
x and y axes (rad), each plus the sensor's unknown zero error (rad)."""

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp

import jaxcal


class InclinometerZeros(jaxcal.AbstractParameters):
    """The sensor's zero errors: `zero` (2,) rad, about x and about y."""

    zero: jax.Array

    component_labels: ClassVar[dict] = {"zero": ("x", "y")}
    units: ClassVar[dict] = {"zero": "rad"}


class Inclinometer(jaxcal.AbstractMeasurement):
    """Reads the platform normal ``n = R e_z`` as two tilts: ``atan2(-n_y, n_z)`` about x and
    ``atan2(n_x, n_z)`` about y (rad), plus the zero errors; noise std ``std`` rad."""

    std: float = eqx.field(static=True, default=1e-5)

    component_names: ClassVar[tuple] = ("tilt_x", "tilt_y")
    component_units: ClassVar[tuple] = ("rad", "rad")

    @property
    def standard_deviations(self):
        return jnp.full(2, self.std, dtype=jnp.float64)

    def nominal_parameters(self):
        return InclinometerZeros(zero=jnp.zeros(2, dtype=jnp.float64))

    def read(self, pose, params):
        normal = jaxcal.internal.rotation_from_angles(pose[3:])[:, 2]
        tilts = jnp.stack([jnp.arctan2(-normal[1], normal[2]), jnp.arctan2(normal[0], normal[2])])
        return tilts + params.zero
