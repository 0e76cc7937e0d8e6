import jax.numpy as jnp
import numpy as np
import pytest

import jaxcal
from jaxcal._kinematics.rotation import rotation_from_angles


def test_components_per_dof():
    assert jaxcal.Measurement(dof=6).component_names == ("x", "y", "z", "alpha", "beta", "gamma")
    assert jaxcal.Measurement(dof=5).component_names == ("x", "y", "z", "alpha", "beta")
    assert jaxcal.Measurement(dof=3).component_names == ("x", "y", "z")
    assert jaxcal.Measurement(dof=5).component_units == ("m", "m", "m", "rad", "rad")


def test_measure_selects_components_and_moves_to_the_tool_point():
    pose = jnp.array([0.1, -0.2, 0.3, 0.2, -0.1, 0.05])
    tool = (0.0, 0.0, -0.1)
    measured = jaxcal.Measurement(dof=5, tool_point=tool).measure(pose)
    expected_position = pose[:3] + rotation_from_angles(pose[3:]) @ jnp.array(tool)
    np.testing.assert_allclose(measured[:3], expected_position, atol=1e-15)
    np.testing.assert_allclose(measured[3:], pose[3:5], atol=0)
    np.testing.assert_allclose(jaxcal.Measurement(dof=3).measure(pose), pose[:3], atol=0)


def test_weights_are_inverse_standard_deviations():
    m = jaxcal.Measurement(dof=6, position_std=1e-5, orientation_std=2.5e-5)
    np.testing.assert_allclose(m.weights, [1e5] * 3 + [4e4] * 3)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"dof": 4}, "dof must be 6, 5 or 3"),
        ({"position_std": 0.0}, "position_std must be a positive number"),
        ({"orientation_std": -1e-5}, "orientation_std must be a positive number"),
        ({"tool_point": (0.0, 1.0)}, "tool_point must have 3 entries"),
    ],
)
def test_bad_measurement_settings_are_named(kwargs, message):
    with pytest.raises(jaxcal.JaxcalInputError, match=message):
        jaxcal.Measurement(**kwargs)
