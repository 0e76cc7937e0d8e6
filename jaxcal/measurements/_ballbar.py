"""A telescoping ballbar: one distance per pose and set-up, between a pivot on the base and one
on the platform.

With the base pivot ``b`` (base frame, m), the platform pivot ``p`` (platform frame, m) and the
platform at pose ``(t, R)``, the ballbar reads

    reading = |t + R p - b| + length_offset   (m),

``length_offset`` being the instrument's zero error (its reading minus the true pivot
distance; 0 nominally, set by its calibration against a setting fixture).

**Set-ups.** A campaign that moves the pivots between ``K`` set-ups and runs the same program
of commands in each is one instrument of ``K`` readings per pose, ``distance_1`` ...
``distance_K``: ``base_pivot`` and ``platform_pivot`` are then ``K`` points each (or one,
shared by every set-up: the platform's cup left in place while the base's is moved), and
the bar's zero error is one, shared.

**What it sees.** One number per pose and set-up: the distances are unchanged by a rigid motion
of the whole base (every base joint and the base pivots moved together) and, where the
platform pivot is one, by a rotation of the platform's joints about it, so a ballbar never
sees the base frame's place, nor with one platform pivot the platform frame's orientation
about it; it sees the geometry only through how the distances change from pose to pose.
Three set-ups of base pivots not on one line fix the platform pivot's place (as a laser
tracker's reflector would, up to the base's rigid motion); a second platform pivot adds its
orientation. The pivots' places and the zero error are identified with the geometry where
they are unknown (``unknown``), as far as the data see them (the base set decides).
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
_UNKNOWNS = ("base_pivot", "platform_pivot", "length_offset")


class BallbarParameters(AbstractParameters):
    """A ballbar's unknowns: `base_pivot` (3,) base frame, m, or (K, 3) for K set-ups;
    `platform_pivot` (3,) or (K, 3) platform frame, m; `length_offset` () m; each None where
    it is known."""

    base_pivot: Optional[jax.Array] = None
    platform_pivot: Optional[jax.Array] = None
    length_offset: Optional[jax.Array] = None

    component_labels: ClassVar[dict] = {"base_pivot": _XYZ, "platform_pivot": _XYZ}
    units: ClassVar[dict] = {"base_pivot": "m", "platform_pivot": "m", "length_offset": "m"}


def _pivots(name: str, value) -> tuple:
    """One pivot (3 numbers) as a tuple of 3 floats, or 1 to 16 pivots as a tuple of such."""
    listed = list(value) if isinstance(value, (tuple, list, np.ndarray)) else value
    if isinstance(listed, list) and listed and all(np.ndim(v) == 1 for v in listed):
        if not 1 <= len(listed) <= 16:
            raise JaxcalInputError(f"{name} needs 1 to 16 pivots of 3 numbers (m), got {len(listed)}")
        return tuple(check_vector(f"{name} {k + 1}", v) for k, v in enumerate(listed))
    return check_vector(name, value)


def _count(pivots: tuple) -> int:
    """The number of set-ups a pivot (3 floats) or pivots (tuples) stand for; 0 for one shared."""
    return 0 if not isinstance(pivots[0], tuple) else len(pivots)


class Ballbar(AbstractMeasurement):
    """A ballbar between a base pivot and a platform pivot, in one set-up or several (see the
    module docstring).

    **Arguments:**

    - `base_pivot`: the base pivot's centre, base frame, m (3 numbers), or one per set-up.
    - `platform_pivot`: the platform pivot's centre, platform frame, m (3 numbers), or one per
      set-up. Where both are given per set-up, there are as many of each.
    - `std`: noise standard deviation of a reading, m (1e-6).
    - `unknown`: which of ``"base_pivot"``, ``"platform_pivot"``, ``"length_offset"`` are
      identified with the geometry (through :class:`jaxcal.Instrumented`; all by default);
      the others are known (the length offset then 0).
    """

    base_pivot: tuple = eqx.field(static=True)
    platform_pivot: tuple = eqx.field(static=True)
    std: float = eqx.field(static=True, default=1e-6)
    unknown: tuple = eqx.field(static=True, default=_UNKNOWNS)

    def __init__(self, base_pivot, platform_pivot, std: float = 1e-6, unknown=_UNKNOWNS):
        self.base_pivot = _pivots("base_pivot", base_pivot)
        self.platform_pivot = _pivots("platform_pivot", platform_pivot)
        counts = {_count(self.base_pivot), _count(self.platform_pivot)} - {0}
        if len(counts) > 1:
            raise JaxcalInputError(
                f"Ballbar: {_count(self.base_pivot)} base pivots and {_count(self.platform_pivot)} platform pivots; "
                "give one of each per set-up, or one shared by every set-up"
            )
        check_std("std", std)
        self.std = float(std)
        self.unknown = chosen_unknowns(Ballbar, unknown, _UNKNOWNS)

    @property
    def setups(self) -> int:
        """The number of set-ups K, readings per pose."""
        return max(1, _count(self.base_pivot), _count(self.platform_pivot))

    @property
    def component_names(self) -> tuple:
        if self.setups == 1 and not _count(self.base_pivot) and not _count(self.platform_pivot):
            return ("distance",)
        return tuple(f"distance_{k + 1}" for k in range(self.setups))

    @property
    def component_units(self) -> tuple:
        return ("m",) * self.setups

    @property
    def standard_deviations(self):
        return device_array(np.full(self.setups, self.std))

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

        shape = (self.setups, 3)
        base = jnp.broadcast_to(value("base_pivot", self.base_pivot), shape)
        platform = jnp.broadcast_to(value("platform_pivot", self.platform_pivot), shape)
        rotation = rotation_from_angles(pose[3:])
        bars = [pose[:3] + small_matmul(rotation, platform[k]) - base[k] for k in range(self.setups)]
        return jnp.stack([jnp.sqrt(small_dot(bar, bar)) for bar in bars]) + value("length_offset", 0.0)
