"""The 6-UPS hexapod: geometry, kinematics, workspace, working mode and identifiability.

Expected values come from the design in the module docstring, computed here with NumPy, never
from the model's own code."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import perturbed_parameters
from hypothesis import given, settings
from hypothesis import strategies as st

import jaxcal
from jaxcal.cli import main
from jaxcal.testing import check_manipulator

BASE_AZIMUTHS = np.deg2rad([-10.0, 10.0, 110.0, 130.0, 230.0, 250.0])
PLATFORM_AZIMUTHS = np.deg2rad([-45.0, 45.0, 75.0, 165.0, 195.0, 285.0])
HOME = np.array([0.0, 0.0, 0.6, 0.0, 0.0, 0.0])
MID_STROKE = 0.175


def _rotation(alpha, beta, gamma):
    """R = Rx(alpha) Ry(beta) Rz(gamma), written out in NumPy."""
    (ca, cb, cg), (sa, sb, sg) = np.cos([alpha, beta, gamma]), np.sin([alpha, beta, gamma])
    rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    rz = np.array([[cg, -sg, 0], [sg, cg, 0], [0, 0, 1]])
    return rx @ ry @ rz


def _circle(radius, azimuths):
    return radius * np.stack([np.cos(azimuths), np.sin(azimuths), np.zeros(6)], axis=-1)


#: The tool point (platform frame, m): task poses are its poses.
TOOL = np.array([0.0, 0.0, 0.1])


def _platform_pose(tool_pose):
    """The platform pose whose tool point has the pose ``tool_pose`` (6,)."""
    tool_pose = np.asarray(tool_pose, dtype=float)
    return np.concatenate([tool_pose[:3] - _rotation(*tool_pose[3:]) @ TOOL, tool_pose[3:]])


def _leg_lengths(pose, base, platform):
    return np.linalg.norm(pose[:3] + platform @ _rotation(*pose[3:]).T - base, axis=-1)


@pytest.fixture(scope="module")
def hexapod():
    return jaxcal.get_model("hexapod")


def test_nominal_geometry_is_the_documented_design(hexapod):
    params = hexapod.nominal_parameters()
    base, platform = _circle(0.5, BASE_AZIMUTHS), _circle(0.3, PLATFORM_AZIMUTHS)
    np.testing.assert_allclose(params.base_joint, base, atol=1e-15)
    np.testing.assert_allclose(params.platform_joint, platform, atol=1e-15)
    # Home: each leg spans 35 deg of azimuth between the circles and rises 0.6 m, at mid-stroke.
    horizontal_squared = 0.5**2 + 0.3**2 - 2 * 0.5 * 0.3 * np.cos(np.deg2rad(35.0))
    np.testing.assert_allclose(
        params.leg_offset, np.sqrt(horizontal_squared + 0.36) - MID_STROKE, atol=1e-15
    )
    assert len(jaxcal.parameter_names(params)) == 42
    assert set(jaxcal.parameter_units(params)) == {"m"}
    assert "platform_joint[5].z" in jaxcal.parameter_names(params)


def test_mid_stroke_is_home(hexapod):
    params = hexapod.nominal_parameters()
    fk = jaxcal.forward_kinematics(hexapod, params, jnp.full(6, MID_STROKE))
    assert bool(fk.converged)
    np.testing.assert_allclose(fk.pose, HOME, atol=1e-12)
    np.testing.assert_allclose(hexapod.home_configuration(), HOME)


def test_closed_form_inverse_kinematics_is_exact_for_any_parameters(hexapod):
    params = perturbed_parameters(hexapod.nominal_parameters(), jax.random.PRNGKey(3))
    poses = np.asarray(jaxcal.sample_tasks(hexapod, jax.random.PRNGKey(4), 20))
    for pose in poses:
        configuration, actuators = hexapod.inverse_kinematics_guess(jnp.asarray(pose), params)
        expected = _leg_lengths(
            pose, np.asarray(params.base_joint), np.asarray(params.platform_joint)
        )
        np.testing.assert_allclose(actuators, expected - np.asarray(params.leg_offset), atol=1e-14)
        np.testing.assert_allclose(configuration, pose)
        np.testing.assert_allclose(
            hexapod.constraint(configuration, actuators, params), 0.0, atol=1e-14
        )


unit_pose = st.lists(st.floats(0.0, 1.0), min_size=6, max_size=6)


@settings(max_examples=20, deadline=None)
@given(unit=unit_pose, seed=st.integers(0, 2**31 - 1))
def test_forward_kinematics_inverts_the_leg_lengths(hexapod, unit, seed):
    # Leg strokes computed in NumPy for a random pose of a random real machine; forward
    # kinematics from home must find that pose again.
    params = perturbed_parameters(hexapod.nominal_parameters(), jax.random.PRNGKey(seed))
    lower, upper = (np.asarray(b) for b in hexapod.output_range_bounds)
    pose = _platform_pose(lower + np.asarray(unit) * (upper - lower))
    q = _leg_lengths(pose, np.asarray(params.base_joint), np.asarray(params.platform_joint))
    q = q - np.asarray(params.leg_offset)
    fk = jaxcal.forward_kinematics(hexapod, params, jnp.asarray(q))
    assert bool(fk.converged) and bool(fk.within_stroke)
    np.testing.assert_allclose(fk.pose, pose, atol=1e-11)


def test_output_range_is_inside_the_stroke_and_far_from_singularities(hexapod):
    params = hexapod.nominal_parameters()
    report = jaxcal.check_workspace(hexapod, params, 4)  # 4096 poses, corners included
    assert report.all_ok
    # Condition numbers measured 8.74 (loop closure) and 6.72 (inverse kinematics).
    assert float(jnp.max(report.constraint_condition)) < 20.0
    assert float(jnp.max(report.inverse_condition)) < 20.0
    # The stroke margins, from NumPy leg lengths at every grid pose: the legs stay at least
    # 15 mm from either end of their 0-0.35 m stroke (measured: 29 mm and 23 mm).
    base, platform = _circle(0.5, BASE_AZIMUTHS), _circle(0.3, PLATFORM_AZIMUTHS)
    strokes = np.array([_leg_lengths(_platform_pose(p), base, platform) for p in np.asarray(report.tasks)])
    strokes -= np.asarray(params.leg_offset)
    assert 0.015 < strokes.min() and strokes.max() < 0.35 - 0.015
    ik = jaxcal.inverse_kinematics(hexapod, params, report.tasks)
    np.testing.assert_allclose(ik.actuators, strokes, atol=1e-13)


def test_the_mirrored_assembly_is_not_the_working_mode(hexapod):
    # Reflected in the base plane (all joints lie in z = 0 planes), the platform at
    # (x, y, -z, -alpha, -beta, gamma) has the same leg lengths: the loops close, but it is not
    # the machine's assembly, and forward kinematics started there must not report success.
    params = hexapod.nominal_parameters()
    pose = np.array([0.02, -0.01, 0.61, 0.05, -0.08, 0.1])
    mirrored = pose * np.array([1, 1, -1, -1, -1, 1])
    q = jnp.asarray(
        _leg_lengths(pose, np.asarray(params.base_joint), np.asarray(params.platform_joint))
        - np.asarray(params.leg_offset)
    )
    np.testing.assert_allclose(
        hexapod.constraint(jnp.asarray(mirrored), q, params), 0.0, atol=1e-14
    )
    assert bool(hexapod.in_working_mode(jnp.asarray(pose), q, params))
    assert not bool(hexapod.in_working_mode(jnp.asarray(mirrored), q, params))
    fk = jaxcal.forward_kinematics(hexapod, params, q, initial_configuration=jnp.asarray(mirrored))
    assert not bool(fk.converged)


def test_another_assembly_with_rising_legs_and_small_tilts_is_rejected(hexapod):
    # The same leg lengths close the loops in a second assembly, the platform tipped over by
    # 86 deg with every leg still rising: only the orientation of the legs' lines (the sign of
    # their Plucker determinant, reversed across the singularity between the two) tells it
    # from the working mode. Found by Newton's method from a start near it.
    params = hexapod.nominal_parameters()
    pose = np.array([-0.015, -0.047, 0.567, -0.008, -0.018, 0.129])
    q = _leg_lengths(pose, np.asarray(params.base_joint), np.asarray(params.platform_joint))
    q = jnp.asarray(q - np.asarray(params.leg_offset))
    start = jnp.array([-0.2, -0.2, 0.35, -1.5, 0.2, 0.4])
    fk = jaxcal.forward_kinematics(hexapod, params, q, initial_configuration=start)
    other = np.asarray(fk.configuration)
    assert float(fk.residual_norm) < 1e-12 and np.max(np.abs(other - pose)) > 1.0
    base, platform = np.asarray(params.base_joint), np.asarray(params.platform_joint)
    legs = other[:3] + platform @ _rotation(*other[3:]).T - base
    assert np.all(legs[:, 2] > 0.0) and np.all(np.abs(other[3:]) < np.pi / 2)
    assert not bool(fk.converged)
    assert bool(jaxcal.forward_kinematics(hexapod, params, q).converged)


def _identifiability(capsys, dof):
    assert main(["identifiability", "--model", "hexapod", "--dof", str(dof), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def _rotation_null_vectors(names, platform_joint, point, axes):
    """Flat parameter directions that turn the platform joints rigidly about ``point``
    (platform frame): d c_i = w x (c_i - point), one per axis w."""
    vectors = np.zeros((len(names), len(axes)))
    for k, axis in enumerate(axes):
        for i, joint in enumerate(platform_joint):
            move = np.cross(axis, joint - point)
            for j, label in enumerate("xyz"):
                vectors[names.index(f"platform_joint[{i}].{label}"), k] = move[j]
    return vectors


@pytest.mark.parametrize(
    "dof, lost_axes",
    [(6, []), (5, [[0, 0, 1]]), (3, [[1, 0, 0], [0, 1, 0], [0, 0, 1]])],
)
def test_identifiability_loses_exactly_the_unmeasured_rotations(capsys, hexapod, dof, lost_axes):
    # 6-DOF: all 42 (the literature's count). 5-DOF: gamma is not measured, so a turn of the
    # platform joints about the tool axis is invisible (42 - 1). 3-DOF of a point: any turn of
    # the platform joints about the measured point is invisible (42 - 3).
    payload = _identifiability(capsys, dof)
    assert payload["n_params"] == 42 and payload["rank"] == 42 - len(lost_axes)
    eliminated = [item["name"] for item in payload["unidentifiable"]]
    assert len(eliminated) == len(lost_axes)
    assert all(name.startswith("platform_joint[") for name in eliminated)
    if not lost_axes:
        return

    params = hexapod.nominal_parameters()
    names = jaxcal.parameter_names(params)
    tasks = jaxcal.sample_tasks(hexapod, jax.random.PRNGKey(0), 50)
    q = jaxcal.inverse_kinematics(hexapod, params, tasks).actuators

    def weighted_jacobian(d):
        measurement = jaxcal.Measurement(dof=d, tool_point=hexapod.measurement_point)
        return np.asarray(
            jaxcal.identification_jacobian(hexapod, params, q, measurement).weighted(measurement)
        )

    jac, full = weighted_jacobian(dof), weighted_jacobian(6)
    point = np.asarray(hexapod.measurement_point)
    predicted = _rotation_null_vectors(
        names, np.asarray(params.platform_joint), point, np.asarray(lost_axes, float)
    )
    size = np.linalg.norm(predicted, axis=0)
    # The predicted directions are invisible to the measurement (every parameter is a length,
    # so the unscaled Jacobian will do) ...
    assert np.all(np.linalg.norm(jac @ predicted, axis=0) <= 1e-9 * np.linalg.norm(jac, 2) * size)
    # ... and they are all that is: the numerical null space is their span.
    null = np.linalg.svd(jac)[2][42 - len(lost_axes) :].T
    assert np.linalg.norm(predicted - null @ (null.T @ predicted)) <= 1e-6 * np.linalg.norm(
        predicted
    )
    # A 6-DOF measurement sees each of them (the orientation changes).
    assert np.all(np.linalg.norm(full @ predicted, axis=0) > 1e-3 * np.linalg.norm(full, 2) * size)


def test_hexapod_keeps_the_manipulator_contract(hexapod):
    summary = check_manipulator(hexapod)
    assert summary.max_constraint_condition < 1e3
