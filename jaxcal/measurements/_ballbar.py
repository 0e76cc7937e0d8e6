"""A telescoping ballbar: one distance per pose, between a pivot on the base and one on the
platform.

With the base pivot ``b`` (base frame, m), the platform pivot ``p`` (platform frame, m) and the
platform at pose ``(t, R)``, the ballbar reads

    reading = |t + R p - b| + length_offset   (m),

``length_offset`` being the instrument's zero error (its reading minus the true pivot
distance; 0 nominally, set by its calibration against a setting fixture).

**What it sees.** One number per pose: the distance is unchanged by a rigid motion of the
whole base (every base joint and the base pivot moved together) and by a rotation of the
platform's joints about its pivot, so a ballbar never sees the base frame's place or the
platform frame's orientation about the pivot; it sees the geometry only through how the distance changes
from pose to pose. The pivots' places and the zero error are identified with the geometry
where they are unknown (``unknown``), as far as the data see them (the base set decides).
Real campaigns move the pivots between several set-ups to see more; one file is one set-up.
"""

from typing import ClassVar, Optional

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._arrays import device_array
from .._errors import JaxcalInputError
from .._measurement import AbstractMeasurement
from .._parameters import AbstractParameters
from .._rotation import rotation_from_angles
from .._small_linalg import small_dot, small_matmul
from ._common import check_std, check_vector, chosen_unknowns

_XYZ = ("x", "y", "z")
_UNKNOWNS = ("base_pivot", "platform_pivot", "length_offset")


class BallbarParameters(AbstractParameters):
    """A ballbar's unknowns: `base_pivot` (3,) base frame, m; `platform_pivot` (3,) platform
    frame, m; `length_offset` () m; each None where it is known."""

    base_pivot: Optional[jax.Array] = None
    platform_pivot: Optional[jax.Array] = None
    length_offset: Optional[jax.Array] = None

    component_labels: ClassVar[dict] = {"base_pivot": _XYZ, "platform_pivot": _XYZ}
    units: ClassVar[dict] = {"base_pivot": "m", "platform_pivot": "m", "length_offset": "m"}


class Ballbar(AbstractMeasurement):
    """A ballbar between a base pivot and a platform pivot (see the module docstring).

    **Arguments:**

    - `base_pivot`: the base pivot's centre, base frame, m (3 numbers).
    - `platform_pivot`: the platform pivot's centre, platform frame, m (3 numbers).
    - `std`: noise standard deviation of a reading, m (1e-6).
    - `unknown`: which of ``"base_pivot"``, ``"platform_pivot"``, ``"length_offset"`` are
      identified with the geometry (through :class:`jaxcal.Instrumented`; all by default);
      the others are known (the length offset then 0).
    """

    base_pivot: tuple = eqx.field(static=True)
    platform_pivot: tuple = eqx.field(static=True)
    std: float = eqx.field(static=True, default=1e-6)
    unknown: tuple = eqx.field(static=True, default=_UNKNOWNS)

    component_names: ClassVar[tuple] = ("distance",)
    component_units: ClassVar[tuple] = ("m",)

    def __init__(self, base_pivot, platform_pivot, std: float = 1e-6, unknown=_UNKNOWNS):
        self.base_pivot = check_vector("base_pivot", base_pivot)
        self.platform_pivot = check_vector("platform_pivot", platform_pivot)
        check_std("std", std)
        self.std = float(std)
        self.unknown = chosen_unknowns(Ballbar, unknown, _UNKNOWNS)

    @property
    def standard_deviations(self):
        return device_array(np.full(1, self.std))

    def nominal_parameters(self):
        if not self.unknown:
            return None
        values = {
            "base_pivot": jnp.asarray(self.base_pivot, dtype=jnp.float64),
            "platform_pivot": jnp.asarray(self.platform_pivot, dtype=jnp.float64),
            "length_offset": jnp.zeros((), dtype=jnp.float64),
        }
        return BallbarParameters(**{name: values[name] for name in self.unknown})

    def read(self, pose, params):
        def value(name, constant):
            own = None if params is None else getattr(params, name)
            return jnp.asarray(constant, dtype=jnp.float64) if own is None else own

        base = value("base_pivot", self.base_pivot)
        platform = value("platform_pivot", self.platform_pivot)
        offset = value("length_offset", 0.0)
        bar = pose[:3] + small_matmul(rotation_from_angles(pose[3:]), platform) - base
        return jnp.reshape(jnp.sqrt(small_dot(bar, bar)) + offset, (1,))
