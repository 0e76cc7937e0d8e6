"""3-PRS parallel module of a 5-axis hybrid machine tool (z translation, two tilts).

Geometry (nominal, in the style of a Sprint Z3 head; all lengths in m, angles in rad). Base
frame: origin on the axis of the machine, z up, at the height where the actuator inputs are
zero. Three vertical rails at azimuths ``0``, ``rail_spacing`` and ``2 rail_spacing`` (0, 120
and 240 degrees by default), at ``base_radius`` from the axis.
Chain ``i``: a slider moves along rail ``i`` (prismatic joint P, the actuator); a revolute joint
R on the slider, its axis tangential (horizontal, perpendicular to the radial plane); a link of
length ``link_length`` hanging down from the revolute axis to a spherical joint S on the
platform, at ``platform_radius`` from the platform centre at the same azimuth. Each link
therefore moves in the radial plane of its rail, and the platform has three degrees of freedom
(z, alpha, beta) with small parasitic x, y and gamma.

Complete geometric parameters of chain ``i`` (12 per chain, 36 in all):

- ``actuator_offset[i]``: zero offset of the actuator, m. The slider's revolute-axis point is
  ``base_point[i] + (q[i] + actuator_offset[i]) * rail_direction[i]``.
- ``link_length[i]``: distance from the revolute axis to the spherical-joint centre, m.
- ``base_point[i]`` (x, y, z): point of rail ``i`` at zero actuator input, base frame, m.
- ``rail_tilt[i]`` (about_x, about_y): rail direction ``Rx(a) Ry(b) e_z``, rad.
- ``revolute_axis[i]`` (azimuth, elevation): revolute-axis direction, rad.
- ``platform_joint[i]`` (x, y, z): spherical-joint centre in the platform frame, m.

Loop closure of chain ``i`` (two equations, m): with ``d = P_i - s_i`` from the revolute-axis
point ``s_i`` to the spherical-joint centre ``P_i = p + R c_i``,
``|d| - link_length[i] = 0`` and ``d . w_i = 0`` (the link is perpendicular to its revolute
axis ``w_i``; an offset of the link along that axis is the same as moving the base point along
it, so it needs no parameter of its own).

Configuration: the platform pose itself (x, y, z, alpha, beta, gamma).
"""

import math
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from .._kinematics.manipulator import AbstractManipulator
from .._kinematics.parameters import AbstractParameters
from .._kinematics.rotation import (
    direction_from_azimuth_elevation,
    direction_from_tilts,
    rotation_from_angles,
)
from .._kinematics.small_linalg import small_dot, small_matmul

_XYZ = ("x", "y", "z")


class ThreePRSParameters(AbstractParameters):
    """Complete geometric parameters of the 3-PRS module; leading axis = chain (3)."""

    actuator_offset: jax.Array  # (3,) m
    link_length: jax.Array  # (3,) m
    base_point: jax.Array  # (3, 3) m
    rail_tilt: jax.Array  # (3, 2) rad
    revolute_axis: jax.Array  # (3, 2) rad
    platform_joint: jax.Array  # (3, 3) m

    component_labels: ClassVar[dict] = {
        "base_point": _XYZ,
        "rail_tilt": ("about_x", "about_y"),
        "revolute_axis": ("azimuth", "elevation"),
        "platform_joint": _XYZ,
    }
    units: ClassVar[dict] = {
        "actuator_offset": "m",
        "link_length": "m",
        "base_point": "m",
        "rail_tilt": "rad",
        "revolute_axis": "rad",
        "platform_joint": "m",
    }


class ThreePRS(AbstractManipulator):
    """The 3-PRS parallel module (see the module docstring for the geometry).

    **Arguments** (design values, nominal geometry):

    - `base_radius`: rail distance from the machine axis, m (0.25).
    - `platform_radius`: spherical-joint distance from the platform centre, m (0.15).
    - `link_length`: m (0.40).
    - `rail_spacing`: azimuth between consecutive rails, rad (2 pi / 3: rails at 0, 120 and
      240 deg). Another value keeps the layout mirror-symmetric about rail 1 (``pi / 2`` is a
      T: rails at 0, 90 and 180 deg); the design studies (:mod:`jaxcal.design`) vary it.
    - `stroke`: per actuator ``(lower, upper)``, m.
    - `output_range`: ``(lower, upper)`` of the tool's z (m), alpha and beta (rad).
    """

    name: ClassVar[str] = "3prs"
    description: ClassVar[str] = "3-PRS parallel module of a 5-axis hybrid machine tool"
    actuator_names: ClassVar[tuple] = ("q0", "q1", "q2")
    configuration_names: ClassVar[tuple] = ("x", "y", "z", "alpha", "beta", "gamma")
    task_components: ClassVar[tuple] = (2, 3, 4)
    #: Measured point in the platform frame (m): the spindle nose, 100 mm below the centre.
    measurement_point: ClassVar[tuple] = (0.0, 0.0, -0.1)
    evaluation_points_per_axis: ClassVar[int] = 7
    #: The tool centre point (m): the spindle nose; task z is its height.
    tool_point: ClassVar[tuple] = (0.0, 0.0, -0.1)
    #: The flat indices each base set leaves out, per measured DOF, at the default geometry
    #: (:func:`jaxcal.internal.base_parameter_indices`) and at the generic one
    #: (:func:`jaxcal.internal.generic_base_indices`): shipped, so that a first calibration does not build
    #: the 50-pose Jacobians that find them (``tests/test_identifiability.py`` finds them again).
    base_set_exclusions: ClassVar[dict] = {
        "nominal": {6: (8, 11, 14), 5: (8, 11, 14, 33), 3: (8, 11, 14, 28, 29, 35)},
        "generic": {6: (8, 11, 14), 5: (8, 11, 14, 33), 3: (8, 11, 14, 28, 29, 35)},
    }

    base_radius: float = 0.25
    platform_radius: float = 0.15
    link_length: float = 0.40
    rail_spacing: float = 2.0 * math.pi / 3.0
    stroke: tuple = ((0.0, 0.30),) * 3
    output_range: tuple = (
        (-0.36, -0.30),
        (-math.radians(20.0), math.radians(20.0)),
        (-math.radians(20.0), math.radians(20.0)),
    )

    @property
    def chain_azimuths(self):
        """(3,) azimuth of each rail, rad: ``0, rail_spacing, 2 rail_spacing``."""
        # jnp, so that the design studies can differentiate with respect to the spacing.
        return jnp.arange(3.0) * self.rail_spacing

    def nominal_parameters(self) -> ThreePRSParameters:
        az = self.chain_azimuths
        radial = jnp.stack([jnp.cos(az), jnp.sin(az), jnp.zeros(3)], axis=-1)
        return ThreePRSParameters(
            actuator_offset=jnp.zeros(3),
            link_length=jnp.full(3, self.link_length, dtype=jnp.float64),
            base_point=self.base_radius * radial,
            rail_tilt=jnp.zeros((3, 2)),
            revolute_axis=jnp.stack([az + jnp.pi / 2, jnp.zeros(3)], axis=-1),
            platform_joint=self.platform_radius * radial,
        )

    def constraint(self, configuration, actuators, params: ThreePRSParameters):
        links, _ = self._links(configuration, actuators, params)
        revolute_axes = jax.vmap(direction_from_azimuth_elevation)(params.revolute_axis)
        lengths = jnp.sqrt(small_dot(links, links)) - params.link_length
        perpendicular = small_dot(links, revolute_axes)
        return jnp.stack([lengths, perpendicular], axis=-1).reshape(-1)

    def _links(self, configuration, actuators, params):
        """(3, 3) vectors from each slider's revolute-axis point to its spherical joint, m."""
        position, rotation = configuration[:3], rotation_from_angles(configuration[3:])
        rails = jax.vmap(direction_from_tilts)(params.rail_tilt)
        sliders = params.base_point + (actuators + params.actuator_offset)[:, None] * rails
        return position + small_matmul(params.platform_joint, rotation.T) - sliders, rails

    def in_working_mode(self, configuration, actuators, params):
        """Every link hangs down from its slider, and the platform is tilted less than 90 deg."""
        links, rails = self._links(configuration, actuators, params)
        hanging = jnp.all(small_dot(links, rails) < 0.0)
        return hanging & jnp.all(jnp.abs(configuration[3:]) < jnp.pi / 2)

    def platform_pose(self, configuration, params):
        del params
        return configuration

    def home_configuration(self):
        z = float(np.mean(self.output_range[0])) - self.tool_point[2]  # the platform's, below the tool's
        return jnp.array([0.0, 0.0, z, 0.0, 0.0, 0.0])

    def closed_form_inverse_kinematics(self, task):
        """Exact inverse kinematics of the *nominal* geometry: ``(pose (6,), actuators (3,))``.

        With every link in the radial plane of its rail, the three spherical-joint centres lie
        in three planes through the machine axis at 120 degrees. Summing the three plane
        conditions gives ``R[0, 1] = R[1, 0]``, that is
        ``tan(gamma) = -sin(alpha) sin(beta) / (cos(alpha) + cos(beta))``; then x and y follow
        linearly and each actuator input from its link length. With another ``rail_spacing``
        that gamma is only close (the rest follows from it as before): a starting point for
        :func:`jaxcal.inverse_kinematics`, which then solves the loops exactly.
        """
        z, alpha, beta = task[0], task[1], task[2]
        gamma = jnp.arctan2(-jnp.sin(alpha) * jnp.sin(beta), jnp.cos(alpha) + jnp.cos(beta))
        rotation = rotation_from_angles(jnp.stack([alpha, beta, gamma]))
        az = jnp.asarray(self.chain_azimuths)
        radial = jnp.stack([jnp.cos(az), jnp.sin(az), jnp.zeros(3)], axis=-1)
        tangential = jnp.stack([-jnp.sin(az), jnp.cos(az), jnp.zeros(3)], axis=-1)
        joints = self.platform_radius * radial @ rotation.T  # rows: R @ c_i
        # Plane conditions (p + R c_i) . t_i = 0, solved for x, y in the least-squares sense
        # (exactly: the tangential rows satisfy A^T A = 1.5 I at 120 degrees).
        rhs = -jnp.sum(joints * tangential, axis=-1)
        rows = tangential[:, :2]
        xy = jnp.linalg.solve(rows.T @ rows, rows.T @ rhs)
        position = jnp.stack([xy[0], xy[1], z])
        centres = position + joints
        horizontal = jnp.linalg.norm(centres[:, :2] - self.base_radius * radial[:, :2], axis=-1)
        actuators = centres[:, 2] + jnp.sqrt(self.link_length**2 - horizontal**2)
        return jnp.stack([xy[0], xy[1], z, alpha, beta, gamma]), actuators

    def inverse_kinematics_guess(self, task, params):
        del params
        return self.closed_form_inverse_kinematics(task)
