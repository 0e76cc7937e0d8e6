import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import MODEL_NAMES, perturbed_parameters

import jaxcal


def _poses(manipulator, params, n, seed):
    tasks = jaxcal.sample_tasks(manipulator, jax.random.PRNGKey(seed), n)
    return jaxcal.inverse_kinematics(manipulator, params, tasks).actuators


@pytest.mark.parametrize("name", MODEL_NAMES)
@pytest.mark.parametrize("dof", [6, 3])
def test_identification_jacobian_matches_central_differences(name, dof):
    manipulator = jaxcal.get_model(name)
    params = perturbed_parameters(manipulator.nominal_parameters(), jax.random.PRNGKey(11))
    measurement = jaxcal.Measurement(dof=dof, tool_point=manipulator.measurement_point)
    q = _poses(manipulator, params, 6, 12)
    result = jaxcal.identification_jacobian(manipulator, params, q, measurement)
    assert bool(result.converged.all())
    flat, unflatten = jaxcal.internal.flatten_parameters(params)

    def predicted(f):
        return jaxcal.predict_measurements(manipulator, unflatten(f), q, measurement)[0]

    h = 1e-6
    fd = jnp.stack(
        [
            (predicted(flat.at[i].add(h)) - predicted(flat.at[i].add(-h))) / (2 * h)
            for i in range(flat.shape[0])
        ],
        axis=-1,
    )
    error = float(jnp.max(jnp.abs(result.jacobian - fd)))
    assert error <= 1e-6 * float(jnp.max(jnp.abs(result.jacobian)))
    np.testing.assert_allclose(result.prediction, predicted(flat), atol=1e-15)


def test_identification_jacobian_jit_equals_eager():
    # One model: eager execution of a jacfwd through Newton is slow, and the kinematics'
    # jit-against-eager check covers both models.
    manipulator = jaxcal.ThreePRS()
    params = manipulator.nominal_parameters()
    measurement = jaxcal.Measurement(dof=5)
    q = _poses(manipulator, params, 1, 13)
    jitted = jaxcal.identification_jacobian(manipulator, params, q, measurement)
    with jax.disable_jit():
        eager = jaxcal.identification_jacobian(manipulator, params, q, measurement)
    np.testing.assert_allclose(eager.jacobian, jitted.jacobian, atol=1e-12)


def test_identification_jacobian_vmap_equals_loop(model):
    params = model.nominal_parameters()
    measurement = jaxcal.Measurement(dof=5)
    q = _poses(model, params, 2, 13)
    batched = jaxcal.identification_jacobian(model, params, q, measurement)
    for k in range(q.shape[0]):
        single = jaxcal.identification_jacobian(model, params, q[k : k + 1], measurement)
        np.testing.assert_allclose(single.jacobian[0], batched.jacobian[k], atol=1e-14)


def test_weighted_jacobian_divides_rows_by_their_standard_deviation():
    manipulator = jaxcal.ThreePRS()
    params = manipulator.nominal_parameters()
    measurement = jaxcal.Measurement(dof=5, position_std=1e-5, orientation_std=4e-5)
    q = _poses(manipulator, params, 2, 14)
    result = jaxcal.identification_jacobian(manipulator, params, q, measurement)
    stacked = result.weighted(measurement)
    assert stacked.shape == (2 * 5, 36)
    np.testing.assert_allclose(stacked[5 + 1], result.jacobian[1, 1] / 1e-5)
    np.testing.assert_allclose(stacked[5 + 4], result.jacobian[1, 4] / 4e-5)


def test_parameter_names_follow_the_flat_order(model):
    params = model.nominal_parameters()
    flat, unflatten = jaxcal.internal.flatten_parameters(params)
    names = jaxcal.parameter_names(params)
    assert len(names) == flat.shape[0] == len(set(names))
    assert len(jaxcal.parameter_units(params)) == flat.shape[0]
    # Bumping the entry called e.g. "link_length[1]" changes exactly that field entry.
    index = next(i for i, n in enumerate(names) if "link_length" in n)
    bumped = unflatten(flat.at[index].add(1.0))
    field = names[index].split("[")[0]
    difference = jnp.asarray(getattr(bumped, field)) - jnp.asarray(getattr(params, field))
    assert int(jnp.sum(difference != 0)) == 1
    assert float(jnp.sum(difference)) == pytest.approx(1.0, abs=1e-15)


def test_jacobian_rejects_a_single_pose_without_batch_axis():
    manipulator = jaxcal.ThreePRS()
    with pytest.raises(jaxcal.JaxcalInputError, match=r"batch of shape \(N, 3\)"):
        jaxcal.identification_jacobian(
            manipulator, manipulator.nominal_parameters(), jnp.zeros(3), jaxcal.Measurement()
        )


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_a_warm_started_jacobian_equals_the_cold_one(name):
    # Identification warm-starts forward kinematics from the previous iterate's solutions:
    # the root, and so the Jacobian, must not depend on where Newton started.
    manipulator = jaxcal.get_model(name)
    nominal = manipulator.nominal_parameters()
    params = perturbed_parameters(nominal, jax.random.PRNGKey(21))
    measurement = jaxcal.Measurement(dof=6, tool_point=manipulator.measurement_point)
    q = _poses(manipulator, nominal, 8, 22)
    nearby = jaxcal.forward_kinematics(manipulator, nominal, q).configuration
    cold = jaxcal.identification_jacobian(manipulator, params, q, measurement)
    warm = jaxcal.identification_jacobian(manipulator, params, q, measurement, initial_configurations=nearby)
    assert bool(cold.converged.all()) and bool(warm.converged.all())
    np.testing.assert_allclose(warm.configuration, cold.configuration, rtol=0, atol=1e-12)
    np.testing.assert_allclose(warm.jacobian, cold.jacobian, rtol=0, atol=1e-10 * float(jnp.max(jnp.abs(cold.jacobian))))


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_the_adjoint_jacobian_equals_jacfwd_through_forward_kinematics(name):
    # The implicit-function form (one adjoint solve per pose) against jax.jacfwd pushed through
    # the implicitly differentiated Newton solve, tangent by tangent: the same derivative.
    manipulator = jaxcal.get_model(name)
    params = perturbed_parameters(manipulator.nominal_parameters(), jax.random.PRNGKey(31))
    measurement = jaxcal.Measurement(dof=5, tool_point=manipulator.measurement_point)
    q = _poses(manipulator, params, 4, 32)
    flat, unflatten = jaxcal.internal.flatten_parameters(params)

    def measured(f, qk):
        return measurement.measure(jaxcal.forward_kinematics(manipulator, unflatten(f), qk).pose)

    through_newton = jax.vmap(lambda qk: jax.jacfwd(measured)(flat, qk))(q)
    result = jaxcal.identification_jacobian(manipulator, params, q, measurement)
    scale = float(jnp.max(jnp.abs(through_newton)))
    np.testing.assert_allclose(result.jacobian, through_newton, rtol=0, atol=1e-12 * scale)


def test_a_column_subset_is_those_columns_of_the_whole_jacobian():
    manipulator = jaxcal.ThreePRS()
    params = perturbed_parameters(manipulator.nominal_parameters(), jax.random.PRNGKey(33))
    measurement = jaxcal.Measurement(dof=6, tool_point=manipulator.measurement_point)
    q = _poses(manipulator, params, 3, 34)
    whole = jaxcal.identification_jacobian(manipulator, params, q, measurement)
    columns = (35, 0, 7, 20)  # any order: the result follows it
    subset = jaxcal.identification_jacobian(manipulator, params, q, measurement, columns)
    np.testing.assert_allclose(subset.jacobian, whole.jacobian[:, :, list(columns)], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(subset.prediction, whole.prediction)


@pytest.mark.parametrize("columns, what", [((36,), r"\[0, 36\)"), ((-1,), r"\[0, 36\)"), ((3, 3), "distinct"), ((), "non-empty"), ((1.5,), "flat indices")])
def test_bad_columns_are_refused_by_name(columns, what):
    manipulator = jaxcal.ThreePRS()
    params = manipulator.nominal_parameters()
    q = _poses(manipulator, params, 2, 35)
    with pytest.raises(jaxcal.JaxcalInputError, match="columns must be.*" + what):
        jaxcal.identification_jacobian(manipulator, params, q, jaxcal.Measurement(), columns)


def test_the_pose_depends_on_the_parameters_it_reads_and_on_no_others():
    # The Jacobian gives tangents of the measurement only to the parameters the platform pose
    # can depend on, found from the data flow: the tracker's pose is its platform frame's
    # (column, first and second axes, home position and orientation), not the legs'; the
    # 3-PRS's pose is its configuration; the constraints read every parameter.
    from jaxcal._identification.jacobian import _flat_entries_used

    tracker = jaxcal.get_model("ru-pus-prs")
    params = tracker.nominal_parameters()
    used = _flat_entries_used(tracker.platform_pose, tracker.home_configuration(), params)
    frame_fields = ("column_axis", "first_axis", "second_axis", "platform_home")
    expected = [name.split(".")[0].split("[")[0].startswith(frame_fields) for name in jaxcal.parameter_names(params)]
    assert used.tolist() == expected and sum(expected) == 21
    q = jnp.zeros(tracker.n_actuators)
    assert _flat_entries_used(lambda x, p: tracker.constraint(x, q, p), tracker.home_configuration(), params).all()
    prs = jaxcal.ThreePRS()
    assert not _flat_entries_used(prs.platform_pose, prs.home_configuration(), prs.nominal_parameters()).any()
