"""The unrolled small solver and products against NumPy: values, pivoting, jit, vmap, derivatives."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxcal._small_linalg import small_dot, small_matmul, small_solve


def _system(seed, n, condition, k=None):
    """A random (n, n) matrix of the given condition number and a right-hand side."""
    rng = np.random.default_rng(seed)
    u, _ = np.linalg.qr(rng.normal(size=(n, n)))
    v, _ = np.linalg.qr(rng.normal(size=(n, n)))
    a = u @ np.diag(np.logspace(0.0, -np.log10(condition), n)) @ v.T
    b = rng.normal(size=(n,) if k is None else (n, k))
    return a, b


def _relative_error(x, reference, a):
    """Error of ``x`` in the norm it can be expected in: the residual, relative to |a| |x|."""
    x, reference = np.asarray(x), np.asarray(reference)
    scale = np.linalg.norm(a, 2) * np.linalg.norm(reference) + np.linalg.norm(a @ reference)
    return np.linalg.norm(a @ x - a @ reference) / scale


@settings(max_examples=60, deadline=None)
@given(
    st.integers(0, 2**31 - 1),
    st.integers(1, 8),
    st.sampled_from([1.0, 1e3, 1e8, 1e12]),
    st.sampled_from([None, 1, 5, 33]),
)
def test_matches_numpy(seed, n, condition, k):
    a, b = _system(seed, n, condition, k)
    x = small_solve(jnp.asarray(a), jnp.asarray(b))
    reference = np.linalg.solve(a, b if k is not None else b[:, None])
    reference = reference if k is not None else reference[:, 0]
    assert x.shape == reference.shape
    # Backward stable, as LAPACK: a tiny residual whatever the conditioning, and the solution
    # itself as close as the condition number allows.
    assert _relative_error(x, reference, a) < 1e-14
    error = np.linalg.norm(np.asarray(x) - reference) / np.linalg.norm(reference)
    assert error < 1e-13 * condition


def test_pivoting_is_needed_and_done():
    # Without row exchanges these fail: a zero (then a tiny) leading pivot, and a permutation.
    for a in (
        np.array([[0.0, 1.0], [1.0, 0.0]]),
        np.array([[1e-20, 1.0], [1.0, 1.0]]),
        np.eye(6)[[3, 1, 5, 0, 2, 4]] * np.arange(1.0, 7.0)[:, None],
    ):
        b = np.arange(1.0, a.shape[0] + 1.0)
        np.testing.assert_allclose(small_solve(a, b), np.linalg.solve(a, b), rtol=1e-15, atol=0)


def test_singular_gives_non_finite():
    x = small_solve(jnp.zeros((3, 3)), jnp.ones(3))
    assert not np.any(np.isfinite(np.asarray(x)))


def test_jit_eager_vmap_and_loop_agree():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(20, 6, 6))
    b = rng.normal(size=(20, 6, 4))
    eager = np.stack([small_solve(a[i], b[i]) for i in range(20)])
    jitted = np.stack([jax.jit(small_solve)(a[i], b[i]) for i in range(20)])
    batched = jax.jit(jax.vmap(small_solve))(a, b)
    np.testing.assert_allclose(jitted, eager, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(batched, eager, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(batched, np.linalg.solve(a, b), rtol=1e-10, atol=1e-12)
    # Right-hand sides batched on their own (jacfwd's tangents): one matrix for all.
    columns = jax.vmap(small_solve, in_axes=(None, 1), out_axes=1)(a[0], b[0])
    np.testing.assert_allclose(columns, np.linalg.solve(a[0], b[0]), rtol=1e-12, atol=1e-12)


def test_shape_errors():
    with pytest.raises(ValueError, match="a must be"):
        small_solve(jnp.zeros((2, 3)), jnp.zeros(2))
    with pytest.raises(ValueError, match="b must be"):
        small_solve(jnp.eye(3), jnp.zeros(2))


def test_derivatives_match_lapack_solve():
    a, b = _system(3, 6, 1e2, 2)
    da, db = _system(4, 6, 1.0, 2)
    a, b, da, db = map(jnp.asarray, (a, b, da, db))
    primal, tangent = jax.jvp(small_solve, (a, b), (da, db))
    ref_primal, ref_tangent = jax.jvp(jnp.linalg.solve, (a, b), (da, db))
    np.testing.assert_allclose(primal, ref_primal, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(tangent, ref_tangent, rtol=1e-11, atol=1e-12)

    def scalar(solve):
        return lambda a, b: jnp.sum(jnp.sin(solve(a, b)))

    for argnums in (0, 1):
        ours = jax.grad(scalar(small_solve), argnums)(a, b)
        theirs = jax.grad(scalar(jnp.linalg.solve), argnums)(a, b)
        np.testing.assert_allclose(ours, theirs, rtol=1e-10, atol=1e-12)
    # Second derivatives (jaxcal's design studies differentiate forward kinematics twice).
    ours = jax.hessian(scalar(small_solve), 1)(a, b)
    theirs = jax.hessian(scalar(jnp.linalg.solve), 1)(a, b)
    np.testing.assert_allclose(ours, theirs, rtol=1e-9, atol=1e-11)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 4), st.integers(1, 4), st.integers(1, 4))
def test_matmul_and_dot_match_numpy(seed, m, k, n):
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=(2, m, k)), rng.normal(size=(2, k, n))
    np.testing.assert_allclose(small_matmul(a, b), a @ b, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(small_matmul(a[0], b[0, :, 0]), a[0] @ b[0, :, 0], rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(small_matmul(a[0, 0], b[0]), a[0, 0] @ b[0], rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(small_dot(a, a), np.sum(a * a, axis=-1), rtol=1e-14, atol=1e-15)
    with pytest.raises(ValueError, match="do not match"):
        small_matmul(a, b[:, :0])
