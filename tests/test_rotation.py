import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxcal._kinematics.rotation import (
    angles_from_rotation,
    axis_angle_rotation,
    direction_from_azimuth_elevation,
    direction_from_tilts,
    rotation_from_angles,
    rotation_x,
    rotation_z,
)

angle = st.floats(-3.0, 3.0)
beta = st.floats(-1.4, 1.4)


@settings(max_examples=50, deadline=None)
@given(angle, beta, angle)
def test_angles_round_trip(alpha, b, gamma):
    angles = jnp.array([alpha, b, gamma])
    rotation = rotation_from_angles(angles)
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(rotation), 1.0, atol=1e-14)
    np.testing.assert_allclose(angles_from_rotation(rotation), angles, atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(angle, beta, angle)
def test_gamma_is_the_rotation_about_the_platform_normal(alpha, b, gamma):
    # Turning the platform about its own z axis changes gamma only.
    base = rotation_from_angles(jnp.array([alpha, b, gamma]))
    turned = angles_from_rotation(base @ rotation_z(0.1))
    np.testing.assert_allclose(turned[:2], [alpha, b], atol=1e-12)
    normal = base @ jnp.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(normal, (rotation_from_angles(jnp.array([alpha, b, 0.0])))[:, 2], atol=1e-14)


@settings(max_examples=30, deadline=None)
@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-3.0, 3.0))
def test_axis_angle_matches_elementary_rotation(a, b, theta):
    axis = direction_from_tilts(jnp.array([a, b]))
    np.testing.assert_allclose(jnp.linalg.norm(axis), 1.0, atol=1e-14)
    rotation = axis_angle_rotation(axis, theta)
    np.testing.assert_allclose(rotation @ axis, axis, atol=1e-14)
    np.testing.assert_allclose(
        axis_angle_rotation(jnp.array([1.0, 0.0, 0.0]), theta), rotation_x(theta), atol=1e-14
    )


def test_direction_helpers_at_their_reference_values():
    np.testing.assert_allclose(direction_from_tilts(jnp.zeros(2)), [0, 0, 1], atol=0)
    np.testing.assert_allclose(
        direction_from_azimuth_elevation(jnp.array([np.pi / 2, 0.0])), [0, 1, 0], atol=1e-16
    )
    np.testing.assert_allclose(
        direction_from_azimuth_elevation(jnp.array([0.0, np.pi / 2])), [0, 0, 1], atol=1e-16
    )
