"""Indices of a measurement plan (jaxcal.design): against an independent NumPy computation, and
their gradients against central differences (with respect to the poses and to the geometry)."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcal
from jaxcal import design

N_POSES = 12


@pytest.fixture(scope="module")
def setup():
    """The 3-PRS under 5-DOF measurement, 27 targets (3 per axis), a random plan of 12 poses."""
    robot = jaxcal.get_model("3prs")
    problem = design.design_problem(robot, dof=5, points_per_axis=3)
    tasks = jaxcal.sample_tasks(robot, jax.random.PRNGKey(3), N_POSES)
    return robot, problem, tasks


def _central_jacobian(function, flat, index, step):
    """NumPy central differences of ``function(flat) -> (..., k)`` in the entries ``index``:
    (..., k, len(index)); all perturbed vectors evaluated in one vmapped call."""
    eye = np.eye(flat.shape[0])[list(index)] * step
    points = np.concatenate([flat + eye, flat - eye])
    values = np.asarray(jax.jit(jax.vmap(function))(jnp.asarray(points)))
    plus, minus = values[: len(index)], values[len(index):]
    return np.moveaxis((plus - minus) / (2 * step), 0, -1)


def _numpy_reference(robot, problem, tasks):
    """The weighted Jacobian of the plan, the column scale and the task Jacobian at the targets
    by central differences of forward kinematics (no automatic differentiation), and the indices
    and the predicted error from them with NumPy (explicit inverse, covariance propagation)."""
    measurement = problem.measurement
    params = robot.nominal_parameters()
    flat, unflatten = jaxcal.internal.flatten_parameters(params)
    flat = np.asarray(flat)
    index = problem.identified
    weights = np.asarray(measurement.weights)
    step = 1e-6

    def weighted(actuators):
        def measured(p):
            prediction, _ = jaxcal.predict_measurements(robot, unflatten(p), actuators, measurement)
            return prediction

        jac = _central_jacobian(measured, flat, index, step)  # (N, dof, n)
        return (jac * weights[None, :, None]).reshape(-1, len(index))

    def commands(t):
        return np.asarray(jaxcal.inverse_kinematics(robot, params, t).actuators)

    reference = weighted(commands(problem.targets))
    scale = np.linalg.norm(reference, axis=0) / np.sqrt(problem.targets.shape[0])
    jacobian = weighted(commands(tasks)) / scale

    target_q = commands(problem.targets)
    point = np.asarray(robot.measurement_point)

    def frame(p):
        fk = jaxcal.forward_kinematics(robot, unflatten(p), target_q)
        rotation = jax.vmap(jaxcal.internal.rotation_from_angles)(fk.pose[:, 3:])
        return jnp.concatenate([fk.pose[:, :3] + rotation @ point, rotation[:, :, 2]], axis=-1)

    task_jacobian = _central_jacobian(frame, flat, index, step) / scale  # (M, 6, n), scaled

    m, n = jacobian.shape
    s = np.linalg.svd(jacobian, compute_uv=False)
    information = jacobian.T @ jacobian
    covariance = np.linalg.inv(information)
    spread = np.einsum("mri,ij,mrj->mr", task_jacobian, covariance, task_jacobian)
    position = np.sqrt(spread[:, :3].sum(-1))
    tilt = np.sqrt(spread[:, 3:].sum(-1))
    return {
        "jacobian": jacobian,
        "scale": scale,
        "o1": np.prod(s ** (1.0 / n)) / np.sqrt(m),
        "o2": s.min() / s.max(),
        "o3": s.min(),
        "o4": s.min() ** 2 / s.max(),
        "o5": 1.0 / np.sum(1.0 / s),
        "d_optimality": np.linalg.slogdet(information)[1],
        "a_optimality": np.trace(covariance),
        "position": position,
        "tilt": tilt,
    }


def test_indices_against_numpy(setup):
    robot, problem, tasks = setup
    expected = _numpy_reference(robot, problem, tasks)
    assert problem.n_identified == 32 and problem.minimum_poses == 7
    # The Jacobians: automatic differentiation through the implicit kinematics against differences.
    np.testing.assert_allclose(problem.column_scale, expected["scale"], rtol=1e-6)
    jacobian = np.asarray(design.plan_jacobian(problem, tasks))
    assert np.linalg.norm(jacobian - expected["jacobian"]) < 1e-6 * np.linalg.norm(jacobian)
    indices = design.plan_indices(problem, tasks)
    # The difference Jacobian is accurate to ~1e-8; the smallest singular values (condition
    # number ~1e5) inherit that error, amplified: 1e-3 relative on O2-O5 and A-optimality.
    for name, rtol in (("o1", 1e-6), ("o2", 1e-3), ("o3", 1e-3), ("o4", 1e-3), ("o5", 1e-3), ("a_optimality", 2e-3)):
        np.testing.assert_allclose(getattr(indices, name), expected[name], rtol=rtol, err_msg=name)
    np.testing.assert_allclose(indices.d_optimality, expected["d_optimality"], atol=1e-4)
    predicted = indices.predicted
    np.testing.assert_allclose(predicted.position, expected["position"], rtol=1e-3)
    np.testing.assert_allclose(predicted.tilt, expected["tilt"], rtol=1e-3)
    np.testing.assert_allclose(predicted.max_position, expected["position"].max(), rtol=1e-3)
    np.testing.assert_allclose(predicted.mean_tilt, expected["tilt"].mean(), rtol=1e-3)
    # The formulas alone, on the same Jacobian: agreement to rounding.
    s = np.linalg.svd(jacobian, compute_uv=False)
    np.testing.assert_allclose(indices.o2, s[-1] / s[0], rtol=1e-9)
    # (The normal equations square the condition number, ~1e5: 1e-5 is their rounding.)
    np.testing.assert_allclose(indices.a_optimality, np.trace(np.linalg.inv(jacobian.T @ jacobian)), rtol=1e-5)
    np.testing.assert_allclose(indices.d_optimality, 2 * np.sum(np.log(s)), rtol=1e-10)
    # plan_criterion reads the same values; the predicted error is what predicted_error returns.
    np.testing.assert_allclose(design.plan_criterion(problem, "o4", tasks), indices.o4, rtol=1e-12)
    np.testing.assert_allclose(design.predicted_error(problem, tasks).max_position, predicted.max_position, rtol=1e-12)


def _directional_check(function, x, direction, step, rtol):
    gradient = jax.grad(function)(x)
    analytic = float(jnp.vdot(gradient, direction))
    numeric = (float(function(x + step * direction)) - float(function(x - step * direction))) / (2 * step)
    assert np.isfinite(analytic)
    assert abs(analytic - numeric) <= rtol * max(abs(numeric), 1e-12), (analytic, numeric)
    return analytic


def test_index_gradients_with_respect_to_the_poses(setup):
    """Every criterion's loss (the logarithm the optimiser minimises, so the index's own
    gradient up to its value), in one compiled function: reverse mode against differences."""
    robot, problem, tasks = setup
    names = sorted(design.CRITERIA)

    @eqx.filter_jit
    def losses(t):
        indices = design.plan_indices(problem, t)
        return jnp.stack([design.CRITERIA[name].loss(indices) for name in names])

    lower, upper = robot.output_range_bounds
    direction = (upper - lower) * jax.random.normal(jax.random.PRNGKey(7), tasks.shape)
    analytic = np.asarray(jnp.tensordot(eqx.filter_jit(jax.jacrev(losses))(tasks), direction, 2))
    # 1e-5 of the output range: the truncation error ~1e-10, rounding ~1e-11 / 1e-5.
    step = 1e-5
    numeric = (np.asarray(losses(tasks + step * direction)) - np.asarray(losses(tasks - step * direction))) / (2 * step)
    assert np.all(np.isfinite(analytic))
    np.testing.assert_allclose(analytic, numeric, rtol=1e-5, err_msg=str(names))


@pytest.mark.parametrize("dimension", ["base_radius", "rail_spacing"])
def test_predicted_error_gradient_with_respect_to_the_geometry(setup, dimension):
    """Through the design Jacobian (second derivatives of forward kinematics) and the task
    Jacobian at the targets; the plan's commands follow the geometry (its inverse kinematics)."""
    robot, problem, tasks = setup
    value = getattr(robot, dimension)

    @eqx.filter_jit
    def error(x):
        changed = design.with_geometry(problem, eqx.tree_at(lambda m: getattr(m, dimension), robot, x))
        return design.predicted_error(changed, tasks).mean_position

    _directional_check(error, jnp.asarray(value), jnp.asarray(1.0), 1e-5 * value, 1e-5)


def test_design_studies_run_on_a_model_measured_in_an_instrument_frame():
    # A model wrapped in MeasurementFrames (the instrument's frame and the target point
    # identified with the geometry) goes through the same design studies: the identified set
    # holds frame parameters, the indices are finite and positive, and the optimised plan is
    # no worse than the best of its random starts.
    framed = jaxcal.MeasurementFrames(jaxcal.ThreePRS(), instrument=True)
    problem = design.design_problem(framed, dof=6, points_per_axis=2)
    gauge = set(framed.gauge_parameters)
    assert any(i in gauge for i in problem.identified), "no frame parameter is identified"
    tasks = jaxcal.sample_tasks(framed, jax.random.PRNGKey(4), 24)
    indices = design.plan_indices(problem, tasks)
    assert np.isfinite(float(indices.o1)) and float(indices.o1) > 0
    result = design.optimise_plan(problem, 24, "o1", steps=10, starts=2, key=jax.random.PRNGKey(5))
    assert float(result.value) >= float(jnp.max(result.start_values)) - 1e-15
