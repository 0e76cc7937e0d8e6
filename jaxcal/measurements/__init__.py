"""Built-in instruments beyond the pose (:class:`jaxcal.Measurement`): points and their
coordinates (:class:`Points`), a telescoping ballbar's distance (:class:`Ballbar`), and
contacts, a platform point held at a fixed point (:class:`FixedPoint`) or on a plane
(:class:`Plane`) from many poses.

Each is an :class:`jaxcal.AbstractMeasurement`; one whose constants are unknown identifies them
with the geometry through :class:`jaxcal.Instrumented`. An instrument of your own is a
subclass of :class:`jaxcal.AbstractMeasurement` (see ``docs/your_own_measurement.md``), loaded
from its file by :func:`jaxcal.io.get_measurement` and checked by :func:`jaxcal.testing.check_measurement`.
"""

from ._ballbar import Ballbar, BallbarParameters
from ._contacts import FixedPoint, FixedPointParameters, Plane, PlaneParameters
from ._points import Points, PointsParameters

__all__ = [
    "Ballbar",
    "BallbarParameters",
    "FixedPoint",
    "FixedPointParameters",
    "Plane",
    "PlaneParameters",
    "Points",
    "PointsParameters",
]
