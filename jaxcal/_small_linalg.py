"""Small dense linear solves written as elementwise arithmetic, for batches of tiny systems.

``jnp.linalg.solve`` calls LAPACK (``getrf`` + ``getrs``), and XLA's CPU backend runs a batch
of such solves (what ``vmap`` over poses makes of it) as one LAPACK call per matrix: for the
6 x 6 loop-closure systems of a few hundred poses the calls' overhead is most of the time.
:func:`small_solve` does the same Gaussian elimination with partial pivoting, but unrolled in
Python over the ``n`` columns (n up to about 8), on whole rows and columns: every operation is
then elementwise over whatever batch axes the arrays carry (``vmap`` over poses, over
tangents), and XLA fuses them into a few vectorised loops. No LAPACK call. (Written on the
matrix entries as separate arrays it was 200 times slower: XLA's CPU fusion copied the
elimination chain into every consumer.)

- Pivoting: at column ``k`` the row with the largest ``|a[i, k]|`` (``i >= k``; the first of
  equal ones, as LAPACK) is chosen by comparisons and moved up by ``jnp.where`` selects, so
  every batch element pivots on its own.
- Exactness: the same algorithm as LAPACK's ``getrf``/``getrs`` (row-wise, multipliers by
  the reciprocal of the pivot); results agree with ``numpy.linalg.solve`` to rounding. A
  singular matrix gives ``inf``/``nan``, as LAPACK's solve does.
- Sharing: the elimination of ``a`` does not depend on ``b``, so under ``vmap`` over right-hand
  sides only (``jax.jacfwd``'s tangents, say) it is done once, not once per right-hand side.
- Differentiable: only differentiable primitives (products, sums, reciprocals, selects with
  ``a``-dependent predicates), so ``jvp``, ``grad`` and higher derivatives go through it.

The cost grows as n^3 operations per batch element (and the program as n^3 operations): meant
for n <= ~8; larger systems should use ``jnp.linalg.solve``.
"""

import jax.numpy as jnp


def small_solve(a, b):
    """Solve ``a x = b`` by unrolled Gaussian elimination with partial pivoting.

    **Arguments:**

    - `a`: (n, n) the matrix (n static and small, up to about 8).
    - `b`: (n,) one right-hand side, or (n, k) k of them.

    Returns ``x`` with the shape of ``b``. Batch with ``jax.vmap``. Jit-, vmap- and
    differentiation-compatible.
    """
    a = jnp.asarray(a)
    b = jnp.asarray(b)
    n = a.shape[-1]
    if a.shape != (n, n):
        raise ValueError(f"small_solve: a must be (n, n), got shape {a.shape}")
    vector = b.ndim == 1
    if vector:
        b = b[:, None]
    if b.ndim != 2 or b.shape[0] != n:
        raise ValueError(f"small_solve: b must be ({n},) or ({n}, k), got shape {b.shape}")
    dtype = jnp.result_type(a, b)
    a, b = a.astype(dtype), b.astype(dtype)
    index = jnp.arange(n)
    reciprocals = []
    for k in range(n):
        if k + 1 < n:
            # Pivot: the first row p >= k with the largest |a[p, k]|; swap rows k and p.
            p = jnp.argmax(jnp.where(index >= k, jnp.abs(a[:, k]), -1.0))
            at_k, at_p = (index == k)[:, None], (index == p)[:, None]
            a = jnp.where(at_k, a[p], jnp.where(at_p, a[k], a))
            b = jnp.where(at_k, b[p], jnp.where(at_p, b[k], b))
        inverse = 1.0 / a[k, k]
        reciprocals.append(inverse)
        if k + 1 < n:
            # Eliminate column k below the pivot (rows above it are left as they are).
            factor = jnp.where(index > k, a[:, k] * inverse, 0.0)
            a = a - factor[:, None] * a[k][None, :]
            b = b - factor[:, None] * b[k][None, :]
    # Back substitution on the upper triangle.
    x = [None] * n
    for i in reversed(range(n)):
        value = b[i]
        for j in range(i + 1, n):
            value = value - a[i, j] * x[j]
        x[i] = value * reciprocals[i]
    out = jnp.stack(x)
    return out[:, 0] if vector else out


def small_matmul(a, b):
    """``a @ b`` as elementwise products and sums, for tiny matrices (3 x 3 rotations).

    Same shapes and broadcasting as ``jnp.matmul``: ``a`` (..., m, k) or (k,), ``b`` (..., k, n)
    or (k,). Under ``vmap`` over poses a tiny ``jnp.matmul`` becomes a batched ``dot_general``
    that XLA's CPU backend runs as a matrix-product kernel per call site (and lays its
    operands out for it); written out, the products fuse with the elementwise code around
    them. The sum runs over ``k`` in order (the rounding of a plain dot product).
    """
    a = jnp.asarray(a)
    b = jnp.asarray(b)
    vector_a, vector_b = a.ndim == 1, b.ndim == 1
    if vector_a:
        a = a[None, :]
    if vector_b:
        b = b[:, None]
    if a.shape[-1] != b.shape[-2]:
        raise ValueError(f"small_matmul: shapes {a.shape} and {b.shape} do not match")
    out = a[..., :, 0, None] * b[..., 0, None, :]
    for j in range(1, a.shape[-1]):
        out = out + a[..., :, j, None] * b[..., j, None, :]
    if vector_b:
        out = out[..., 0]
    if vector_a:
        out = out[..., 0, :]
    return out


def small_dot(a, b):
    """``sum(a * b, axis=-1)`` over a short last axis (3-vectors), as unrolled sums.

    A ``jnp.sum`` over a tiny axis is a reduction that XLA's CPU backend runs as a kernel of
    its own (under ``vmap`` over poses and tangents, one per call site); written out it fuses
    with the elementwise code around it. The sum runs over the axis in order.
    """
    product = jnp.asarray(a) * jnp.asarray(b)
    out = product[..., 0]
    for j in range(1, product.shape[-1]):
        out = out + product[..., j]
    return out
