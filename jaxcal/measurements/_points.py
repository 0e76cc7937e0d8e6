"""Points fixed to the platform, each read in the base frame: laser-tracker reflectors, or one
or two coordinates of a probe's point.

A point ``p_j`` (platform frame, m) of the platform at pose ``(t, R)`` is at ``t + R p_j`` in
the base frame; :class:`Points` reads the chosen ``coordinates`` of each, point after point:

    reading = [(t + R p_1)[c] for c in coordinates] + ... + [(t + R p_k)[c] ...]   (m).

**What it sees.** Three reflectors not on one line give the whole pose (their positions fix
position and orientation), so they see what a 6-DOF measurement sees. One point sees the
orientation only through that point's offset from the platform origin: a rotation about the
line through it is unseen. A single coordinate (a dial gauge reading z against a flat, a
touch probe along one axis) sees one direction of the point's motion per pose: the rest of
the geometry only through how that one coordinate changes from pose to pose, which the base
set makes precise (``jaxcal identifiability``). With the points unknown (``unknown=True``)
their places are identified too, as far as the data see them: a shift of every point and the
opposite shift of the platform's own joints give the same readings.
"""

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._core.arrays import device_array
from .._core.errors import JaxcalInputError
from .._measurement.measurement import AbstractMeasurement
from .._kinematics.parameters import AbstractParameters
from .._kinematics.rotation import rotation_from_angles
from .._kinematics.small_linalg import small_matmul
from ._common import check_std, check_vector

_XYZ = ("x", "y", "z")


class PointsParameters(AbstractParameters):
    """The points' places on the platform: `points` (k, 3), platform frame, m."""

    points: jax.Array

    component_labels: ClassVar[dict] = {"points": _XYZ}
    units: ClassVar[dict] = {"points": "m"}


class Points(AbstractMeasurement):
    """The base-frame coordinates of points fixed to the platform (see the module docstring).

    **Arguments:**

    - `points`: the points, platform frame, m: one (3 numbers) or several (a tuple of them).
    - `coordinates`: which coordinates of each point are read, a subset of ``("x", "y", "z")``
      in that order (all by default; ``("z",)`` for a probe reading heights).
    - `std`: noise standard deviation of each coordinate, m (5e-6).
    - `unknown`: whether the points' places are identified with the geometry (through
      :class:`jaxcal.Instrumented`; ``points`` is then their starting value).
    """

    points: tuple = eqx.field(static=True)
    coordinates: tuple = eqx.field(static=True, default=_XYZ)
    std: float = eqx.field(static=True, default=5e-6)
    unknown: bool = eqx.field(static=True, default=False)

    def __init__(self, points, coordinates=_XYZ, std: float = 5e-6, unknown: bool = False):
        listed = list(points) if isinstance(points, (tuple, list, np.ndarray)) else [points]
        if listed and all(np.ndim(p) == 0 for p in listed):
            listed = [points]
        if not 1 <= len(listed) <= 16:
            raise JaxcalInputError(f"Points needs 1 to 16 points (m), got {len(listed)}")
        self.points = tuple(check_vector(f"point {j + 1}", p) for j, p in enumerate(listed))
        coordinates = tuple(coordinates)
        if not coordinates or any(c not in _XYZ for c in coordinates) or list(coordinates) != sorted(set(coordinates), key=_XYZ.index):
            raise JaxcalInputError(f"coordinates must be a non-empty subset of ('x', 'y', 'z') in that order, got {coordinates!r}")
        self.coordinates = coordinates
        check_std("std", std)
        self.std = float(std)
        if not isinstance(unknown, bool):
            raise JaxcalInputError(f"unknown must be True or False, got {unknown!r}")
        self.unknown = unknown

    @property
    def component_names(self) -> tuple:
        if len(self.points) == 1:
            return self.coordinates
        return tuple(f"p{j + 1}_{c}" for j in range(len(self.points)) for c in self.coordinates)

    @property
    def component_units(self) -> tuple:
        return ("m",) * self.dof

    @property
    def standard_deviations(self):
        return device_array(np.full(self.dof, self.std))

    def nominal_parameters(self):
        if not self.unknown:
            return None
        return PointsParameters(points=jnp.asarray(self.points, dtype=jnp.float64))

    def read(self, pose, params):
        points = jnp.asarray(self.points, dtype=jnp.float64) if params is None else params.points
        rotation = rotation_from_angles(pose[3:])
        chosen = np.asarray([_XYZ.index(c) for c in self.coordinates])
        where = [pose[:3] + small_matmul(rotation, points[j]) for j in range(len(self.points))]
        return jnp.concatenate([w[chosen] for w in where])
