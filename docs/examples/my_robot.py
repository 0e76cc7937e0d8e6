"""A planar 3-RPR positioner: a triangular platform moved in the horizontal plane by three
telescopic legs (R: passive revolute joint, P: actuated prismatic leg, R: revolute joint).

Base frame: origin at the centre of the base joint circle, z up; the platform moves in the
plane z = 0. Base joints 0.5 m from the centre at azimuths 90, 210, 330 deg; platform joints
0.15 m from the platform centre, each 90 deg ahead of its base joint. Leg i is
q_i + leg_offset_i long, stroke q_i in [0, 0.3] m, mid-stroke at home (centred, not turned).
Lengths in m, angles in rad.
"""

import math
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

import jaxcal

_XY = ("x", "y")


class MyRobotParameters(jaxcal.AbstractParameters):
    """Complete geometric parameters; leading axis = leg (3)."""

    leg_offset: jax.Array  # (3,) m, leg length at q = 0
    base_joint: jax.Array  # (3, 2) m, base frame
    platform_joint: jax.Array  # (3, 2) m, platform frame

    component_labels: ClassVar[dict] = {"base_joint": _XY, "platform_joint": _XY}
    units: ClassVar[dict] = {"leg_offset": "m", "base_joint": "m", "platform_joint": "m"}


class MyRobot(jaxcal.AbstractManipulator):
    """Planar 3-RPR positioner; configuration (x, y, phi): the platform's position and turn."""

    name: ClassVar[str] = "planar-3rpr"
    description: ClassVar[str] = "planar 3-RPR positioner (docs/your_own_manipulator.md)"
    actuator_names: ClassVar[tuple] = ("q0", "q1", "q2")
    configuration_names: ClassVar[tuple] = ("x", "y", "phi")
    task_components: ClassVar[tuple] = (0, 1, 5)  # x, y and gamma (= phi) of the pose 6-vector
    measurement_point: ClassVar[tuple] = (0.0, 0.0, 0.0)  # the platform centre, m

    stroke: tuple = ((0.0, 0.3),) * 3
    output_range: tuple = ((-0.05, 0.05), (-0.05, 0.05), (-math.radians(20), math.radians(20)))

    def nominal_parameters(self) -> MyRobotParameters:
        azimuths = np.deg2rad([90.0, 210.0, 330.0])
        base = 0.5 * np.stack([np.cos(azimuths), np.sin(azimuths)], axis=-1)
        turned = azimuths + np.pi / 2
        platform = 0.15 * np.stack([np.cos(turned), np.sin(turned)], axis=-1)
        home_length = np.linalg.norm(platform - base, axis=-1)
        return MyRobotParameters(
            leg_offset=jnp.asarray(home_length - 0.15),
            base_joint=jnp.asarray(base),
            platform_joint=jnp.asarray(platform),
        )

    def _legs(self, configuration, params):
        """(3, 2) vectors from each base joint to its platform joint, and the (3, 2) arms."""
        c, s = jnp.cos(configuration[2]), jnp.sin(configuration[2])
        arms = params.platform_joint @ jnp.array([[c, s], [-s, c]])  # rows: R(phi) @ c_i
        return configuration[:2] + arms - params.base_joint, arms

    def constraint(self, configuration, actuators, params):
        legs, _ = self._legs(configuration, params)
        return jnp.linalg.norm(legs, axis=-1) - (actuators + params.leg_offset)

    def _determinant(self, configuration, params):
        # Rows (u_i, arm_i x u_i): the legs' lines; zero at a singularity.
        legs, arms = self._legs(configuration, params)
        u = legs / jnp.linalg.norm(legs, axis=-1, keepdims=True)
        moment = arms[:, 0] * u[:, 1] - arms[:, 1] * u[:, 0]
        return jnp.linalg.det(jnp.concatenate([u, moment[:, None]], axis=-1))

    def in_working_mode(self, configuration, actuators, params):
        # The other assembly modes lie across a singularity, where the determinant changes sign.
        same_side = self._determinant(configuration, params) * self._determinant(
            self.home_configuration(), params
        )
        return (same_side > 0.0) & (jnp.abs(configuration[2]) < jnp.pi / 2)

    def platform_pose(self, configuration, params):
        x, y, phi = configuration
        return jnp.stack([x, y, 0.0, 0.0, 0.0, phi])

    def home_configuration(self):
        return jnp.zeros(3)

    def inverse_kinematics_guess(self, task, params):
        # Exact for any parameters: the configuration is the task; the legs follow.
        legs, _ = self._legs(task, params)
        return task, jnp.linalg.norm(legs, axis=-1) - params.leg_offset
