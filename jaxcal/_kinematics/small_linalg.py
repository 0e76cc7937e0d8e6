"""Tiny matrix products and sums written out as elementwise arithmetic, for batched kinematics.

Under ``vmap`` over poses (and ``jacfwd``'s tangents), a ``jnp.matmul`` of 3 x 3 rotations or a
``jnp.sum`` over a 3-vector becomes a batched ``dot_general`` or a reduction that XLA's CPU
backend runs as a kernel of its own per call site; written out, they fuse with the elementwise
code around them. With the rotation matrix written out entry by entry
(:func:`jaxcal.internal.rotation_from_angles`), in the measurement model and the 3-PRS constraint this
makes the identification Jacobian about 2x faster at N = 200 and N = 1000 poses, for 7 % more
compilation time (a fresh ``jaxcal calibrate``, 12.3 s against 11.5 s).

A Newton step solved the same way (Gaussian elimination unrolled over the 6 x 6 system) gained
another 1.1x at N = 200 for 24-41 % more compilation time, and as a ``fori_loop`` it was slower
than LAPACK: the Newton step keeps ``jnp.linalg.solve``. So does the identification Jacobian's
adjoint solve (6 x 6, 5-6 right-hand sides per pose): unrolled, inside the vmap or with the
batch axis last, it took 0.30 ms at N = 200 against LAPACK's 0.14 ms.
"""


import jax.numpy as jnp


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
    # Slices that keep their axis: one primitive each, where an index and a new axis are three
    # (the tracker's Jacobian traced 7966 -> 6796 equations, 1.93 -> 1.58 s).
    out = a[..., :, 0:1] * b[..., 0:1, :]
    for j in range(1, a.shape[-1]):
        out = out + a[..., :, j : j + 1] * b[..., j : j + 1, :]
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
