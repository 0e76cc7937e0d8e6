"""Implicit differentiation of the kinematics: forward, reverse and second order, against
central finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import MODEL_NAMES, perturbed_parameters
from hypothesis import given, settings
from hypothesis import strategies as st

import jaxcal


def _central_difference(fn, x, h):
    """Central finite-difference Jacobian of fn at x (x: 1-D), columns per entry of x."""
    columns = []
    for i in range(x.shape[0]):
        e = jnp.zeros_like(x).at[i].set(h)
        columns.append((fn(x + e) - fn(x - e)) / (2 * h))
    return jnp.stack(columns, axis=-1)


def _richardson_difference(fn, x, h):
    """Central differences at h and h / 2 extrapolated (error O(h^4), not O(h^2)): near a
    steep part of the workspace (d alpha / d q of 11.7 rad/m on the tracker, seed 363), plain
    central differences at h = 1e-6 are off by 1.2e-8 from truncation alone."""
    return (4.0 * _central_difference(fn, x, h / 2) - _central_difference(fn, x, h)) / 3.0


def _setup(name, seed=0):
    manipulator = jaxcal.get_model(name)
    params = perturbed_parameters(manipulator.nominal_parameters(), jax.random.PRNGKey(seed))
    task = jaxcal.sample_tasks(manipulator, jax.random.PRNGKey(seed + 1), 1)[0]
    q = jaxcal.inverse_kinematics(manipulator, params, task).actuators
    return manipulator, params, task, q


@pytest.mark.parametrize("name", MODEL_NAMES)
@settings(max_examples=5, deadline=None)
@given(seed=st.integers(0, 1000))
def test_pose_derivative_in_actuators_matches_finite_differences(name, seed):
    manipulator, params, _, q = _setup(name, seed)

    def pose(qq):
        return jaxcal.forward_kinematics(manipulator, params, qq).pose

    forward = jax.jacfwd(pose)(q)
    reverse = jax.jacrev(pose)(q)
    np.testing.assert_allclose(forward, reverse, rtol=0, atol=1e-12)
    np.testing.assert_allclose(forward, _richardson_difference(pose, q, 1e-5), rtol=0, atol=1e-8)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_second_derivative_matches_finite_differences_of_the_first(name):
    manipulator, params, _, q = _setup(name)

    def pose(qq):
        return jaxcal.forward_kinematics(manipulator, params, qq).pose

    hessian = jax.jacfwd(jax.jacfwd(pose))(q)  # (6, n_q, n_q)
    hessian_mixed = jax.jacrev(jax.jacfwd(pose))(q)
    np.testing.assert_allclose(hessian, hessian_mixed, atol=1e-10)
    fd = _central_difference(jax.jacfwd(pose), q, 1e-5)
    scale = float(jnp.max(jnp.abs(hessian)))
    assert float(jnp.max(jnp.abs(hessian - fd))) <= 1e-6 * scale


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_derivative_of_the_identification_jacobian_in_the_parameters(name):
    # Design studies differentiate the identification Jacobian itself: check its directional
    # derivative along a random parameter direction against central differences.
    manipulator, params, _, q = _setup(name)
    measurement = jaxcal.Measurement(dof=6)
    flat, unflatten = jaxcal.internal.flatten_parameters(params)
    direction = jax.random.normal(jax.random.PRNGKey(7), flat.shape) * 1e-3

    def jacobian_along(t):
        p = unflatten(flat + t * direction)
        return jaxcal.identification_jacobian(manipulator, p, q[None], measurement).jacobian

    _, tangent = jax.jvp(jacobian_along, (0.0,), (1.0,))
    h = 1e-4
    fd = (jacobian_along(h) - jacobian_along(-h)) / (2 * h)
    scale = float(jnp.max(jnp.abs(tangent)))
    assert scale > 0
    assert float(jnp.max(jnp.abs(tangent - fd))) <= 1e-6 * scale


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_reverse_mode_in_the_parameters_matches_forward_mode(name):
    manipulator, params, task, q = _setup(name)

    def height_error(p):
        # A scalar design objective through both forward and inverse kinematics.
        fk = jaxcal.forward_kinematics(manipulator, p, q)
        ik = jaxcal.inverse_kinematics(manipulator, p, task)
        return jnp.sum(fk.pose**2) + jnp.sum(ik.actuators**2)

    flat, unflatten = jaxcal.internal.flatten_parameters(params)
    grad_reverse = jax.grad(lambda f: height_error(unflatten(f)))(flat)
    grad_forward = jax.jacfwd(lambda f: height_error(unflatten(f)))(flat)
    np.testing.assert_allclose(grad_reverse, grad_forward, rtol=1e-10, atol=1e-13)


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_inverse_kinematics_derivative_matches_finite_differences(name):
    manipulator, params, task, _ = _setup(name)

    def actuators(t):
        return jaxcal.inverse_kinematics(manipulator, params, t).actuators

    np.testing.assert_allclose(
        jax.jacfwd(actuators)(task), _central_difference(actuators, task, 1e-6), atol=1e-8
    )
