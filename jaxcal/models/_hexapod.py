"""6-UPS Gough-Stewart hexapod (six degrees of freedom, six extensible legs).

Geometry (nominal, a representative design of our own; lengths in m, angles in rad). Base
frame: origin at the centre of the base joint circle, z up. Platform frame: origin at the
centre of the platform joint circle, z along the platform normal.

- Six universal joints on the base, on a circle of radius ``base_radius`` (0.5 m), in three
  pairs 20 deg apart centred on azimuths 0, 120, 240 deg: leg ``i`` at
  ``120 floor(i/2) -+ 10`` deg (minus for even ``i``).
- Six spherical joints on the platform, radius ``platform_radius`` (0.3 m), in three pairs
  30 deg apart centred on azimuths 60, 180, 300 deg; each leg runs to the nearer joint of the
  neighbouring pair: leg ``i`` at ``120 floor(i/2) -+ 45`` deg.
- Home: the platform ``home_height`` (0.6 m) above the base, parallel to it, not turned; every
  leg is then 0.674 m between its joint centres and at mid-stroke: strokes ``q_i`` in
  [0, 0.35] m, ``leg_offset = 0.674 - 0.175`` m.

Complete geometric parameters of leg ``i`` (7 per leg, 42 in all):

- ``leg_offset[i]``: the leg's length between joint centres at ``q_i = 0``, m.
- ``base_joint[i]`` (x, y, z): base joint centre ``b_i``, base frame, m.
- ``platform_joint[i]`` (x, y, z): platform joint centre ``c_i``, platform frame, m.

Loop closure (six equations, m): ``|p + R c_i - b_i| - (q_i + leg_offset_i) = 0``. The leg's
spin about its own axis is passive and its joint axes do not enter: only the two centres and
the length do. Configuration = pose = task coordinates: all six (x, y, z, alpha, beta, gamma).

Output range: x and y within 50 mm of home, z within 40 mm, alpha, beta and gamma within
10 deg; ``jaxcal.check_workspace`` finds it inside the stroke and far from singularities.
"""

import math
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from .._kinematics.manipulator import AbstractManipulator
from .._kinematics.parameters import AbstractParameters
from .._kinematics.rotation import rotation_from_angles

_XYZ = ("x", "y", "z")


class HexapodParameters(AbstractParameters):
    """Complete geometric parameters of the hexapod; leading axis = leg (6)."""

    leg_offset: jax.Array  # (6,) m
    base_joint: jax.Array  # (6, 3) m
    platform_joint: jax.Array  # (6, 3) m

    component_labels: ClassVar[dict] = {"base_joint": _XYZ, "platform_joint": _XYZ}
    units: ClassVar[dict] = {"leg_offset": "m", "base_joint": "m", "platform_joint": "m"}


def _circle(radius, azimuths_deg):
    # jnp, not np: the design dimensions may be tracers (jaxcal.design.structure_gradient).
    azimuths = jnp.deg2rad(azimuths_deg)
    return radius * jnp.stack([jnp.cos(azimuths), jnp.sin(azimuths), jnp.zeros(6)], axis=-1)


class Hexapod(AbstractManipulator):
    """The 6-UPS Gough-Stewart hexapod (see the module docstring for the geometry).

    **Arguments** (design values, nominal geometry):

    - `base_radius`: radius of the base joint circle, m (0.5).
    - `platform_radius`: radius of the platform joint circle, m (0.3).
    - `base_pair_angle`, `platform_pair_angle`: angle between the two joints of a pair, deg
      (20, 30).
    - `home_height`: height of the platform centre above the base at home, m (0.6).
    - `stroke`: per leg ``(lower, upper)``, m.
    - `output_range`: ``(lower, upper)`` of x, y, z (m), alpha, beta, gamma (rad).
    """

    name: ClassVar[str] = "hexapod"
    description: ClassVar[str] = "6-UPS Gough-Stewart hexapod"
    actuator_names: ClassVar[tuple] = ("q0", "q1", "q2", "q3", "q4", "q5")
    configuration_names: ClassVar[tuple] = ("x", "y", "z", "alpha", "beta", "gamma")
    task_components: ClassVar[tuple] = (0, 1, 2, 3, 4, 5)
    #: Measured point in the platform frame (m): 100 mm above the platform centre, where a tool
    #: or workpiece sits, so that errors are reported where the work is done, lever arm of the
    #: orientation errors included. (6-DOF identifiability does not depend on the point.)
    measurement_point: ClassVar[tuple] = (0.0, 0.0, 0.1)
    evaluation_points_per_axis: ClassVar[int] = 3
    #: The tool centre point (m): the same point; task x, y, z are its position.
    tool_point: ClassVar[tuple] = (0.0, 0.0, 0.1)
    #: The flat indices each base set leaves out, per measured DOF, at the default geometry
    #: (:func:`jaxcal.internal.base_parameter_indices`) and at the generic one
    #: (:func:`jaxcal.internal.generic_base_indices`): shipped, so that a first calibration does not build
    #: the 50-pose Jacobians that find them (``tests/test_identifiability.py`` finds them again).
    base_set_exclusions: ClassVar[dict] = {
        "nominal": {6: (), 5: (34,), 3: (32, 34, 35)},
        "generic": {6: (), 5: (34,), 3: (32, 34, 35)},
    }

    base_radius: float = 0.5
    platform_radius: float = 0.3
    base_pair_angle: float = 20.0
    platform_pair_angle: float = 30.0
    home_height: float = 0.6
    stroke: tuple = ((0.0, 0.35),) * 6
    output_range: tuple = ((-0.05, 0.05), (-0.05, 0.05), (0.65, 0.73)) + (
        (-math.radians(10.0), math.radians(10.0)),
    ) * 3

    def nominal_parameters(self) -> HexapodParameters:
        pair = 120.0 * (np.arange(6) // 2)
        side = np.where(np.arange(6) % 2 == 0, -1.0, 1.0)
        base = _circle(self.base_radius, pair + side * self.base_pair_angle / 2)
        platform = _circle(
            self.platform_radius, pair + side * (60.0 - self.platform_pair_angle / 2)
        )
        home_length = jnp.linalg.norm(platform + jnp.array([0.0, 0.0, 1.0]) * self.home_height - base, axis=-1)
        mid_stroke = np.mean(np.asarray(self.stroke, dtype=np.float64), axis=-1)
        return HexapodParameters(
            leg_offset=home_length - mid_stroke,
            base_joint=base,
            platform_joint=platform,
        )

    def _legs(self, configuration, params: HexapodParameters):
        """(6, 3) vectors from each base joint centre to its platform joint centre, m."""
        rotation = rotation_from_angles(configuration[3:])
        return configuration[:3] + params.platform_joint @ rotation.T - params.base_joint

    def constraint(self, configuration, actuators, params: HexapodParameters):
        lengths = jnp.linalg.norm(self._legs(configuration, params), axis=-1)
        return lengths - (actuators + params.leg_offset)

    def _line_determinant(self, configuration, params):
        """det of the legs' Plucker lines (u_i, (R c_i) x u_i): zero at a singularity."""
        legs = self._legs(configuration, params)
        directions = legs / jnp.linalg.norm(legs, axis=-1, keepdims=True)
        arms = params.platform_joint @ rotation_from_angles(configuration[3:]).T
        return jnp.linalg.det(jnp.concatenate([directions, jnp.cross(arms, directions)], axis=-1))

    def in_working_mode(self, configuration, actuators, params):
        """Every leg rises, every angle is below 90 deg, and the legs' lines are oriented as at
        home (the sign of their determinant). The last rules out the assembly modes across a
        singularity: the mirror image in the base plane and, for many leg lengths of the output
        range, a platform tipped over by about 86 deg on legs that all still rise."""
        del actuators
        rising = jnp.all(self._legs(configuration, params)[:, 2] > 0.0)
        upright = jnp.all(jnp.abs(configuration[3:]) < jnp.pi / 2)
        same_side = self._line_determinant(configuration, params) * self._line_determinant(
            self.home_configuration(), params
        )
        return rising & upright & (same_side > 0.0)

    def platform_pose(self, configuration, params):
        del params
        return configuration

    def home_configuration(self):
        return jnp.array([0.0, 0.0, self.home_height, 0.0, 0.0, 0.0])

    def inverse_kinematics_guess(self, task, params):
        """Exact inverse kinematics for any parameters: the pose is the task, and each stroke
        is its leg's length less the leg offset."""
        lengths = jnp.linalg.norm(self._legs(task, params), axis=-1)
        return task, lengths - params.leg_offset
