"""Contacts: a platform point held at a fixed point, or on a plane, from many poses
(self-calibration without a measuring instrument: a ball in a magnetic nest, a probe tip
brought onto a surface plate).

The reading is the contact's residual, zero at every recorded pose (the machine was driven
until it touched, and its actuator inputs were recorded); its std is how well the contact is
made. With the platform at pose ``(t, R)`` and the platform point ``p`` (platform frame, m):

- :class:`FixedPoint`, a point ``c`` of the base (base frame, m): ``gap = t + R p - c`` (3, m).
- :class:`Plane` of unit normal ``n`` and offset ``d`` (base frame; the plane
  ``n . x = d``): ``gap = n . (t + R p) - d`` (1, m). The normal is the nominal ``n_0`` tilted
  by ``(a, b)`` (rad) along two directions ``u, v`` perpendicular to it:
  ``n = (n_0 + a u + b v) / sqrt(1 + a^2 + b^2)``.

The constraint's own unknowns (the fixed point, the plane's tilt and offset, the platform
point) are identified with the geometry through :class:`jaxcal.Instrumented`. Recorded poses
are not free: simulation and identifiability find them with
:func:`jaxcal.internal.touching_actuators` (``touches = True``).

**What they see.** Only motions that break the contact: nothing moves the gap while the
machine slides within the constraint, so the geometry is seen only through how the commands
that keep the contact vary across the poses. A rigid motion of the whole base that carries
the constraint with it (any, for a fixed point or a plane whose place is unknown) and a turn
of the platform's joints about the platform point are unseen. A machine needs more actuators
than the contact has components to touch at more than isolated poses: a fixed point needs
four or more (the hexapod: the platform turning about the point), a plane two or more.
"""

from typing import ClassVar, Optional

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._core.arrays import device_array
from .._core.errors import JaxcalInputError
from .._measurement.measurement import AbstractMeasurement
from .._kinematics.parameters import AbstractParameters
from .._kinematics.rotation import rotation_from_angles
from .._kinematics.small_linalg import small_dot, small_matmul
from ._common import check_std, check_vector, chosen_unknowns

_XYZ = ("x", "y", "z")


def _value(params, name, constant):
    own = None if params is None else getattr(params, name)
    return jnp.asarray(constant, dtype=jnp.float64) if own is None else own


def _platform_point(pose, point):
    return pose[:3] + small_matmul(rotation_from_angles(pose[3:]), point)


class FixedPointParameters(AbstractParameters):
    """A fixed-point contact's unknowns: `base_point` (3,) base frame, m; `platform_point` (3,)
    platform frame, m; each None where it is known."""

    base_point: Optional[jax.Array] = None
    platform_point: Optional[jax.Array] = None

    component_labels: ClassVar[dict] = {"base_point": _XYZ, "platform_point": _XYZ}
    units: ClassVar[dict] = {"base_point": "m", "platform_point": "m"}


class FixedPoint(AbstractMeasurement):
    """A platform point held at a fixed point of the base (see the module docstring).

    **Arguments:**

    - `platform_point`: the point on the platform, platform frame, m (3 numbers).
    - `base_point`: the fixed point, base frame, m (3 numbers).
    - `std`: how well the contact holds, m per component (5e-6).
    - `unknown`: which of ``"base_point"``, ``"platform_point"`` are identified with the
      geometry (both by default).
    """

    platform_point: tuple = eqx.field(static=True)
    base_point: tuple = eqx.field(static=True)
    std: float = eqx.field(static=True, default=5e-6)
    unknown: tuple = eqx.field(static=True, default=("base_point", "platform_point"))

    component_names: ClassVar[tuple] = ("gap_x", "gap_y", "gap_z")
    component_units: ClassVar[tuple] = ("m", "m", "m")
    touches: ClassVar[bool] = True

    def __init__(self, platform_point, base_point, std: float = 5e-6, unknown=("base_point", "platform_point")):
        self.platform_point = check_vector("platform_point", platform_point)
        self.base_point = check_vector("base_point", base_point)
        check_std("std", std)
        self.std = float(std)
        self.unknown = chosen_unknowns(FixedPoint, unknown, ("base_point", "platform_point"))

    @property
    def standard_deviations(self):
        return device_array(np.full(3, self.std))

    def nominal_parameters(self):
        if not self.unknown:
            return None
        values = {"base_point": self.base_point, "platform_point": self.platform_point}
        return FixedPointParameters(**{u: jnp.asarray(values[u], dtype=jnp.float64) for u in self.unknown})

    def read(self, pose, params):
        platform = _value(params, "platform_point", self.platform_point)
        return _platform_point(pose, platform) - _value(params, "base_point", self.base_point)


class PlaneParameters(AbstractParameters):
    """A plane contact's unknowns: `tilt` (2,) rad, the normal's tilt from its nominal
    direction; `offset` () m; `platform_point` (3,) platform frame, m; each None where known."""

    tilt: Optional[jax.Array] = None
    offset: Optional[jax.Array] = None
    platform_point: Optional[jax.Array] = None

    component_labels: ClassVar[dict] = {"tilt": ("u", "v"), "platform_point": _XYZ}
    units: ClassVar[dict] = {"tilt": "rad", "offset": "m", "platform_point": "m"}


def _perpendiculars(normal: np.ndarray) -> tuple:
    """Two unit vectors perpendicular to ``normal`` and to each other (NumPy, static)."""
    helper = np.eye(3)[int(np.argmin(np.abs(normal)))]
    u = np.cross(normal, helper)
    u /= np.linalg.norm(u)
    return tuple(u), tuple(np.cross(normal, u))


class Plane(AbstractMeasurement):
    """A platform point held on a plane of the base (see the module docstring).

    **Arguments:**

    - `normal`: the plane's nominal normal, base frame (3 numbers, normalised here).
    - `offset`: its nominal offset ``d``, m (the plane ``n . x = d``).
    - `platform_point`: the point on the platform that touches, platform frame, m.
    - `std`: how well the contact holds, m (5e-6).
    - `unknown`: which of ``"tilt"``, ``"offset"``, ``"platform_point"`` are identified with the
      geometry (the plane's tilt and offset by default).
    """

    normal: tuple = eqx.field(static=True)
    offset: float = eqx.field(static=True)
    platform_point: tuple = eqx.field(static=True)
    std: float = eqx.field(static=True, default=5e-6)
    unknown: tuple = eqx.field(static=True, default=("tilt", "offset"))

    component_names: ClassVar[tuple] = ("gap",)
    component_units: ClassVar[tuple] = ("m",)
    touches: ClassVar[bool] = True

    def __init__(self, normal, offset, platform_point, std: float = 5e-6, unknown=("tilt", "offset")):
        normal = np.asarray(check_vector("normal", normal))
        if np.linalg.norm(normal) == 0:
            raise JaxcalInputError("normal must be a non-zero vector")
        length = np.linalg.norm(normal)
        # A unit normal is kept as given, so that writing and reading a plane gives it back.
        self.normal = tuple(float(v) for v in (normal if abs(length - 1.0) < 1e-14 else normal / length))
        if isinstance(offset, bool) or not isinstance(offset, (int, float)) or not np.isfinite(offset):
            raise JaxcalInputError(f"offset must be a finite number (m), got {offset!r}")
        self.offset = float(offset)
        self.platform_point = check_vector("platform_point", platform_point)
        check_std("std", std)
        self.std = float(std)
        self.unknown = chosen_unknowns(Plane, unknown, ("tilt", "offset", "platform_point"))

    @property
    def standard_deviations(self):
        return device_array(np.full(1, self.std))

    def nominal_parameters(self):
        if not self.unknown:
            return None
        values = {"tilt": np.zeros(2), "offset": self.offset, "platform_point": self.platform_point}
        return PlaneParameters(**{u: jnp.asarray(values[u], dtype=jnp.float64) for u in self.unknown})

    def read(self, pose, params):
        u, v = (jnp.asarray(w, dtype=jnp.float64) for w in _perpendiculars(np.asarray(self.normal)))
        tilt = _value(params, "tilt", (0.0, 0.0))
        normal = jnp.asarray(self.normal, dtype=jnp.float64) + tilt[0] * u + tilt[1] * v
        normal = normal / jnp.sqrt(1.0 + small_dot(tilt, tilt))
        point = _platform_point(pose, _value(params, "platform_point", self.platform_point))
        return jnp.reshape(small_dot(normal, point) - _value(params, "offset", self.offset), (1,))
