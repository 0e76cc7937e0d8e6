import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import MODEL_NAMES, perturbed_parameters
from hypothesis import given, settings
from hypothesis import strategies as st

import jaxcal


def _task_from_unit(manipulator, unit):
    lower, upper = manipulator.output_range_bounds
    return lower + jnp.asarray(unit) * (upper - lower)


unit_task = st.lists(st.floats(0.0, 1.0), min_size=3, max_size=3)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_closed_form_inverse_kinematics_closes_the_loops(name):
    # The closed form is derived independently of the Newton solver: check it against the
    # constraint itself, then check the Newton solution against it.
    manipulator = jaxcal.get_model(name)
    params = manipulator.nominal_parameters()
    # The closed form takes the platform frame's task coordinates, inverse kinematics the
    # tool's: at the platform frame's task of the inverse kinematics' pose, the two agree.
    components = jnp.asarray(manipulator.task_components)
    for task in jaxcal.task_grid(manipulator, 4):
        ik = jaxcal.inverse_kinematics(manipulator, params, task)
        assert bool(ik.converged)
        np.testing.assert_allclose(jaxcal.internal.task_coordinates(manipulator, ik.pose), task, atol=1e-13)
        platform = ik.pose[components]
        configuration, actuators = manipulator.closed_form_inverse_kinematics(platform)
        loops = manipulator.constraint(configuration, actuators, params)
        np.testing.assert_allclose(loops, 0.0, atol=1e-14)
        pose = manipulator.platform_pose(configuration, params)
        np.testing.assert_allclose(pose[components], platform, atol=1e-14)
        np.testing.assert_allclose(ik.actuators, actuators, atol=1e-13)


@pytest.mark.parametrize("name", MODEL_NAMES)
@settings(max_examples=15, deadline=None)
@given(unit=unit_task, seed=st.integers(0, 2**31 - 1))
def test_inverse_then_forward_round_trip(name, unit, seed):
    # With random geometric errors (0.1 mm, 1 mrad): IK of a task, then FK of its actuator
    # inputs, returns the same full pose, and the pose has the requested task coordinates.
    manipulator = jaxcal.get_model(name)
    params = perturbed_parameters(manipulator.nominal_parameters(), jax.random.PRNGKey(seed))
    task = _task_from_unit(manipulator, unit[: len(manipulator.task_components)])
    ik = jaxcal.inverse_kinematics(manipulator, params, task)
    assert bool(ik.converged) and bool(ik.within_stroke)
    fk = jaxcal.forward_kinematics(manipulator, params, ik.actuators)
    assert bool(fk.converged)
    np.testing.assert_allclose(fk.pose, ik.pose, atol=1e-11)
    np.testing.assert_allclose(jaxcal.internal.task_coordinates(manipulator, fk.pose), task, atol=1e-11)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_forward_then_inverse_round_trip(name):
    manipulator = jaxcal.get_model(name)
    params = manipulator.nominal_parameters()
    tasks = jaxcal.sample_tasks(manipulator, jax.random.PRNGKey(1), 8)
    actuators = jaxcal.inverse_kinematics(manipulator, params, tasks).actuators
    fk = jaxcal.forward_kinematics(manipulator, params, actuators)
    ik = jaxcal.inverse_kinematics(manipulator, params, jax.vmap(lambda p: jaxcal.internal.task_coordinates(manipulator, p))(fk.pose))
    np.testing.assert_allclose(ik.actuators, actuators, atol=1e-12)


def test_jit_equals_eager(model):
    params = perturbed_parameters(model.nominal_parameters(), jax.random.PRNGKey(3))
    task = jaxcal.sample_tasks(model, jax.random.PRNGKey(4), 1)[0]
    ik = jaxcal.inverse_kinematics(model, params, task)
    fk = jaxcal.forward_kinematics(model, params, ik.actuators)
    with jax.disable_jit():
        eager_ik = jaxcal.inverse_kinematics(model, params, task)
        eager_fk = jaxcal.forward_kinematics(model, params, ik.actuators)
    np.testing.assert_allclose(eager_ik.actuators, ik.actuators, atol=1e-13)
    np.testing.assert_allclose(eager_fk.pose, fk.pose, atol=1e-13)
    assert bool(eager_fk.converged) and bool(fk.converged)


def test_vmap_equals_loop(model):
    params = perturbed_parameters(model.nominal_parameters(), jax.random.PRNGKey(5))
    tasks = jaxcal.sample_tasks(model, jax.random.PRNGKey(6), 3)
    batch_ik = jaxcal.inverse_kinematics(model, params, tasks)
    batch_fk = jaxcal.forward_kinematics(model, params, batch_ik.actuators)
    for k in range(tasks.shape[0]):
        ik = jaxcal.inverse_kinematics(model, params, tasks[k])
        fk = jaxcal.forward_kinematics(model, params, ik.actuators)
        np.testing.assert_allclose(ik.actuators, batch_ik.actuators[k], atol=1e-14)
        np.testing.assert_allclose(fk.pose, batch_fk.pose[k], atol=1e-14)
        assert bool(fk.converged) == bool(batch_fk.converged[k])


def test_three_prs_parasitic_motion_matches_closed_form():
    # Nominal 3-PRS: gamma is tied to the tilts by tan(gamma) = -sin(a) sin(b) / (cos a + cos b).
    manipulator = jaxcal.ThreePRS()
    params = manipulator.nominal_parameters()
    task = jnp.array([-0.33, 0.3, -0.2])
    ik = jaxcal.inverse_kinematics(manipulator, params, task)
    a, b = 0.3, -0.2
    np.testing.assert_allclose(
        ik.pose[5], np.arctan2(-np.sin(a) * np.sin(b), np.cos(a) + np.cos(b)), atol=1e-13
    )


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_output_range_is_free_of_singularities_and_failures(name):
    manipulator = jaxcal.get_model(name)
    report = jaxcal.check_workspace(manipulator, manipulator.nominal_parameters(), 7)
    assert report.all_ok
    # Far from singular: the loop-closure Jacobians stay well conditioned everywhere.
    assert float(jnp.max(report.constraint_condition)) < 1e3
    assert float(jnp.max(report.inverse_condition)) < 1e3


def test_unreachable_inputs_are_flagged_not_raised():
    manipulator = jaxcal.ThreePRS()
    params = manipulator.nominal_parameters()
    # Slider heights 0.3 m apart cannot be bridged, in the working mode, by a platform
    # 0.26 m across; the loop equations do have other solutions (platform flipped over, links
    # pointing up), which must not count as converged either.
    q = jnp.array([[0.0, 0.3, 0.0], [0.3, 0.0, 0.0], [0.12, 0.12, 0.12]])
    fk = jaxcal.forward_kinematics(manipulator, params, q)
    assert fk.converged.tolist() == [False, False, True]
    assert bool(jnp.all(jnp.isfinite(fk.pose[2])))


def test_inputs_outside_the_stroke_are_flagged():
    manipulator = jaxcal.ThreePRS()
    params = manipulator.nominal_parameters()
    q = jnp.array([[0.12, 0.12, 0.12], [0.12, 0.12, -0.01], [0.31, 0.12, 0.12]])
    assert jaxcal.forward_kinematics(manipulator, params, q).within_stroke.tolist() == [
        True,
        False,
        False,
    ]


@pytest.mark.parametrize("shape", [(2,), (4,), (5, 2), (2, 3, 3)])
def test_wrong_actuator_shape_names_the_expected_shape(shape):
    manipulator = jaxcal.ThreePRS()
    with pytest.raises(jaxcal.JaxcalInputError, match=r"must have shape \(3,\) or \(N, 3\)"):
        jaxcal.forward_kinematics(manipulator, manipulator.nominal_parameters(), jnp.zeros(shape))


def test_wrong_task_shape_names_the_task_coordinates():
    manipulator = jaxcal.SolarTracker()
    with pytest.raises(jaxcal.JaxcalInputError, match=r"alpha.*beta.*\(2,\)"):
        jaxcal.inverse_kinematics(manipulator, manipulator.nominal_parameters(), jnp.zeros(3))


def test_unknown_model_lists_the_known_ones():
    with pytest.raises(jaxcal.JaxcalInputError, match="known models: 3prs, hexapod, ru-pus-prs"):
        jaxcal.get_model("delta")
