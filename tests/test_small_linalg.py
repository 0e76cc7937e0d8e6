"""The written-out tiny products against NumPy, and under jit, vmap and differentiation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxcal._kinematics.small_linalg import small_dot, small_matmul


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


def test_matmul_under_jit_vmap_and_differentiation():
    rng = np.random.default_rng(0)
    a, b = jnp.asarray(rng.normal(size=(5, 3, 3))), jnp.asarray(rng.normal(size=(5, 3)))
    batched = jax.jit(jax.vmap(small_matmul))(a, b)
    np.testing.assert_allclose(batched, np.stack([np.asarray(a[i]) @ np.asarray(b[i]) for i in range(5)]), rtol=1e-14)
    ours = jax.jacfwd(lambda x: small_matmul(x, b[0]))(a[0])
    theirs = jax.jacfwd(lambda x: x @ b[0])(a[0])
    np.testing.assert_allclose(ours, theirs, rtol=1e-15, atol=1e-16)
