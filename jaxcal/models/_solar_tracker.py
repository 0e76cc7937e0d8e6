"""RU-PUS-PRS two-axis solar tracker (two rotations about a fixed centre).

Geometry (nominal, metre scale; lengths in m, angles in rad). Base frame: origin at the foot
of the central column, z up.

- Central passive RU chain: a revolute joint R at the foot of the column, axis vertical, lets
  the column turn; a universal joint U on top of the column, at height ``column_height``,
  carries the platform. Its first axis is fixed in the column (along x at home), its second in
  the platform (along y at home). With the R axis through the U centre the chain is a spherical
  joint: it fixes the centre of rotation. Its configuration is the three joint angles
  ``(column, first, second)``, and the platform frame (origin at the U centre at home) is, by
  the product of exponentials about the joint axes as placed at home,
  ``T = Rot(axis_R, column) Rot(axis_U1, first) Rot(axis_U2, second) T_home``.
- PRS chain (actuated) at azimuth 0: a slider on a vertical rail at ``base_radius`` from the
  column, a revolute joint whose axis is tangential (along y), a link of ``link_length`` up to
  a spherical joint on the platform at ``platform_radius`` along the platform x axis. It keeps
  that spherical joint in the xz plane, which removes the spin about the normal: two degrees of
  freedom remain.
- PUS chain (actuated) at azimuth 90 degrees: a slider on a vertical rail, a universal joint, a
  link of ``link_length`` up to a spherical joint at ``platform_radius`` along the platform y
  axis. Only the link length constrains (the universal joint's axes do not enter).

Complete geometric parameters (43):

- ``column_axis_point`` (x, y, z), ``column_axis_tilt`` (about_x, about_y): the R axis, m, rad.
- ``first_axis_point``, ``first_axis_direction`` (azimuth, elevation): the first U axis.
- ``second_axis_point``, ``second_axis_direction``: the second U axis.
- ``platform_home_position``, ``platform_home_orientation`` (alpha, beta, gamma): the platform
  frame at zero joint angles.
- ``prs_actuator_offset``, ``prs_link_length``, ``prs_base_point``, ``prs_rail_tilt``,
  ``prs_revolute_axis``, ``prs_platform_joint``: as in the 3-PRS model.
- ``pus_actuator_offset``, ``pus_link_length``, ``pus_base_point``, ``pus_rail_tilt``,
  ``pus_platform_joint``.

Loop closure (three equations, m): the PRS link length and its perpendicularity to the
revolute axis, and the PUS link length.
"""

import math
from typing import ClassVar

import jax
import jax.numpy as jnp

from .._kinematics.manipulator import AbstractManipulator
from .._kinematics.parameters import AbstractParameters
from .._kinematics.rotation import (
    angles_from_rotation,
    axis_angle_rotation,
    direction_from_azimuth_elevation,
    direction_from_tilts,
    rotation_from_angles,
)
from .._kinematics.small_linalg import small_dot, small_matmul

_XYZ = ("x", "y", "z")
_TILTS = ("about_x", "about_y")
_AZ_EL = ("azimuth", "elevation")


class SolarTrackerParameters(AbstractParameters):
    """Complete geometric parameters of the RU-PUS-PRS solar tracker."""

    column_axis_point: jax.Array  # (3,) m
    column_axis_tilt: jax.Array  # (2,) rad
    first_axis_point: jax.Array  # (3,) m
    first_axis_direction: jax.Array  # (2,) rad
    second_axis_point: jax.Array  # (3,) m
    second_axis_direction: jax.Array  # (2,) rad
    platform_home_position: jax.Array  # (3,) m
    platform_home_orientation: jax.Array  # (3,) rad
    prs_actuator_offset: jax.Array  # () m
    prs_link_length: jax.Array  # () m
    prs_base_point: jax.Array  # (3,) m
    prs_rail_tilt: jax.Array  # (2,) rad
    prs_revolute_axis: jax.Array  # (2,) rad
    prs_platform_joint: jax.Array  # (3,) m
    pus_actuator_offset: jax.Array  # () m
    pus_link_length: jax.Array  # () m
    pus_base_point: jax.Array  # (3,) m
    pus_rail_tilt: jax.Array  # (2,) rad
    pus_platform_joint: jax.Array  # (3,) m

    component_labels: ClassVar[dict] = {
        "column_axis_point": _XYZ,
        "column_axis_tilt": _TILTS,
        "first_axis_point": _XYZ,
        "first_axis_direction": _AZ_EL,
        "second_axis_point": _XYZ,
        "second_axis_direction": _AZ_EL,
        "platform_home_position": _XYZ,
        "platform_home_orientation": ("alpha", "beta", "gamma"),
        "prs_base_point": _XYZ,
        "prs_rail_tilt": _TILTS,
        "prs_revolute_axis": _AZ_EL,
        "prs_platform_joint": _XYZ,
        "pus_base_point": _XYZ,
        "pus_rail_tilt": _TILTS,
        "pus_platform_joint": _XYZ,
    }
    units: ClassVar[dict] = {
        "column_axis_point": "m",
        "column_axis_tilt": "rad",
        "first_axis_point": "m",
        "first_axis_direction": "rad",
        "second_axis_point": "m",
        "second_axis_direction": "rad",
        "platform_home_position": "m",
        "platform_home_orientation": "rad",
        "prs_actuator_offset": "m",
        "prs_link_length": "m",
        "prs_base_point": "m",
        "prs_rail_tilt": "rad",
        "prs_revolute_axis": "rad",
        "prs_platform_joint": "m",
        "pus_actuator_offset": "m",
        "pus_link_length": "m",
        "pus_base_point": "m",
        "pus_rail_tilt": "rad",
        "pus_platform_joint": "m",
    }


def _rotate_about_line(point, direction, angle, rotation, position):
    """Apply the rotation by ``angle`` about the line (``point``, ``direction``) to a frame."""
    turn = axis_angle_rotation(direction, angle)
    return small_matmul(turn, rotation), point + small_matmul(turn, position - point)


class SolarTracker(AbstractManipulator):
    """The RU-PUS-PRS solar tracker (see the module docstring for the geometry).

    **Arguments** (design values, nominal geometry):

    - `column_height`: height of the U centre above the column foot, m (1.2).
    - `base_radius`: distance of both rails from the column axis, m (0.55).
    - `platform_radius`: distance of both spherical joints from the U centre, m (0.5).
    - `link_length`: both links, m (0.8).
    - `stroke`: per actuator ``(lower, upper)``, m.
    - `output_range`: ``(lower, upper)`` of alpha and beta, rad.
    """

    name: ClassVar[str] = "ru-pus-prs"
    description: ClassVar[str] = "RU-PUS-PRS two-axis solar tracker"
    actuator_names: ClassVar[tuple] = ("q_prs", "q_pus")
    configuration_names: ClassVar[tuple] = ("column", "first", "second")
    task_components: ClassVar[tuple] = (3, 4)
    #: Measured point in the platform frame (m): a target 0.4 m out along the panel normal
    #: (at the centre of rotation itself a position-only measurement would see nothing).
    measurement_point: ClassVar[tuple] = (0.0, 0.0, 0.4)
    evaluation_points_per_axis: ClassVar[int] = 15
    #: The flat indices each base set leaves out, per measured DOF, at the default geometry
    #: (:func:`jaxcal.internal.base_parameter_indices`) and at the generic one
    #: (:func:`jaxcal.internal.generic_base_indices`): shipped, so that a first calibration does not build
    #: the 50-pose Jacobians that find them (``tests/test_identifiability.py`` finds them again).
    base_set_exclusions: ClassVar[dict] = {
        "nominal": {6: (2, 3, 4, 5, 8, 9, 11, 13, 14, 18, 19, 20, 25, 37), 5: (2, 3, 4, 5, 8, 9, 11, 13, 14, 18, 19, 20, 25, 37, 40), 3: (2, 3, 4, 5, 8, 9, 11, 13, 14, 15, 16, 18, 19, 20, 25, 37, 40)},
        "generic": {6: (2, 5, 11, 18, 19, 20, 25, 37), 5: (2, 5, 11, 18, 19, 20, 25, 37, 40), 3: (2, 5, 11, 15, 16, 18, 19, 20, 25, 37, 40)},
    }

    column_height: float = 1.2
    base_radius: float = 0.55
    platform_radius: float = 0.5
    link_length: float = 0.8
    stroke: tuple = ((0.0, 1.0), (0.0, 1.0))
    output_range: tuple = (
        (-math.radians(45.0), math.radians(45.0)),
        (-math.radians(45.0), math.radians(45.0)),
    )

    def nominal_parameters(self) -> SolarTrackerParameters:
        centre = jnp.array([0.0, 0.0, self.column_height])
        r_b, r_p, length = self.base_radius, self.platform_radius, self.link_length
        return SolarTrackerParameters(
            column_axis_point=jnp.zeros(3),
            column_axis_tilt=jnp.zeros(2),
            first_axis_point=centre,
            first_axis_direction=jnp.array([0.0, 0.0]),
            second_axis_point=centre,
            second_axis_direction=jnp.array([math.pi / 2, 0.0]),
            platform_home_position=centre,
            platform_home_orientation=jnp.zeros(3),
            prs_actuator_offset=jnp.asarray(0.0, dtype=jnp.float64),
            prs_link_length=jnp.asarray(length, dtype=jnp.float64),
            prs_base_point=jnp.array([r_b, 0.0, 0.0]),
            prs_rail_tilt=jnp.zeros(2),
            prs_revolute_axis=jnp.array([math.pi / 2, 0.0]),
            prs_platform_joint=jnp.array([r_p, 0.0, 0.0]),
            pus_actuator_offset=jnp.asarray(0.0, dtype=jnp.float64),
            pus_link_length=jnp.asarray(length, dtype=jnp.float64),
            pus_base_point=jnp.array([0.0, r_b, 0.0]),
            pus_rail_tilt=jnp.zeros(2),
            pus_platform_joint=jnp.array([0.0, r_p, 0.0]),
        )

    def _platform_frame(self, configuration, params: SolarTrackerParameters):
        rotation = rotation_from_angles(params.platform_home_orientation)
        position = params.platform_home_position
        axes = (
            (params.second_axis_point, direction_from_azimuth_elevation(params.second_axis_direction)),
            (params.first_axis_point, direction_from_azimuth_elevation(params.first_axis_direction)),
            (params.column_axis_point, direction_from_tilts(params.column_axis_tilt)),
        )
        # Product of exponentials: the joint nearest the platform acts first.
        for (point, direction), angle in zip(axes, configuration[::-1]):
            rotation, position = _rotate_about_line(point, direction, angle, rotation, position)
        return rotation, position

    def _links(self, configuration, actuators, params: SolarTrackerParameters):
        """Slider-to-joint vectors of the PRS and PUS chains (3,) each, and their rails."""
        rotation, position = self._platform_frame(configuration, params)
        prs_rail = direction_from_tilts(params.prs_rail_tilt)
        pus_rail = direction_from_tilts(params.pus_rail_tilt)
        prs_slider = params.prs_base_point + (actuators[0] + params.prs_actuator_offset) * prs_rail
        pus_slider = params.pus_base_point + (actuators[1] + params.pus_actuator_offset) * pus_rail
        prs_link = position + small_matmul(rotation, params.prs_platform_joint) - prs_slider
        pus_link = position + small_matmul(rotation, params.pus_platform_joint) - pus_slider
        return prs_link, pus_link, prs_rail, pus_rail

    def constraint(self, configuration, actuators, params: SolarTrackerParameters):
        prs_link, pus_link, _, _ = self._links(configuration, actuators, params)
        return jnp.stack(
            [
                jnp.sqrt(small_dot(prs_link, prs_link)) - params.prs_link_length,
                small_dot(prs_link, direction_from_azimuth_elevation(params.prs_revolute_axis)),
                jnp.sqrt(small_dot(pus_link, pus_link)) - params.pus_link_length,
            ]
        )

    def in_working_mode(self, configuration, actuators, params):
        """Both links rise from their sliders, and every joint angle is below 90 deg."""
        prs_link, pus_link, prs_rail, pus_rail = self._links(configuration, actuators, params)
        rising = (small_dot(prs_link, prs_rail) > 0.0) & (small_dot(pus_link, pus_rail) > 0.0)
        return rising & jnp.all(jnp.abs(configuration) < jnp.pi / 2)

    def platform_pose(self, configuration, params):
        rotation, position = self._platform_frame(configuration, params)
        return jnp.concatenate([position, angles_from_rotation(rotation)])

    def home_configuration(self):
        return jnp.zeros(3)

    def closed_form_inverse_kinematics(self, task):
        """Exact inverse kinematics of the *nominal* geometry: ``(configuration (3,), actuators (2,))``.

        The PRS joint stays in the xz plane, so ``R[1, 0] = 0``, which fixes
        ``tan(gamma) = -tan(alpha) sin(beta)``; the joint angles follow from
        ``R = Rz(column) Rx(first) Ry(second)`` and each actuator input from its link length.
        """
        alpha, beta = task[0], task[1]
        gamma = jnp.arctan2(-jnp.sin(alpha) * jnp.sin(beta), jnp.cos(alpha))
        r = rotation_from_angles(jnp.stack([alpha, beta, gamma]))
        configuration = jnp.stack(
            [
                jnp.arctan2(-r[0, 1], r[1, 1]),
                jnp.arcsin(jnp.clip(r[2, 1], -1.0, 1.0)),
                jnp.arctan2(-r[2, 0], r[2, 2]),
            ]
        )
        centre = jnp.array([0.0, 0.0, self.column_height])
        joints = centre + self.platform_radius * jnp.stack([r[:, 0], r[:, 1]])
        rails = self.base_radius * jnp.array([[1.0, 0.0], [0.0, 1.0]])
        horizontal = jnp.linalg.norm(joints[:, :2] - rails, axis=-1)
        actuators = joints[:, 2] - jnp.sqrt(self.link_length**2 - horizontal**2)
        return configuration, actuators

    def inverse_kinematics_guess(self, task, params):
        del params
        return self.closed_form_inverse_kinematics(task)
