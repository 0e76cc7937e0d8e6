"""Host values onto the device without compiling anything.

With jax 0.10, ``jnp.asarray(numpy_array)`` outside ``jit`` compiles a small program (named
``stage``) for every shape and dtype it meets, and a Python number becomes a weakly typed
array, a second program for every function it reaches. :func:`device_array` transfers instead:
the value NumPy makes of it, as it is, strongly typed. JAX arrays and tracers pass through,
converted only where their dtype differs, so it is safe inside traced code as well.

:func:`array_namespace` is the other half: small reductions over results (a status, a rank,
a maximum) read on the host with NumPy when the values are concrete, with ``jax.numpy`` when
they are traced, so that reading a result compiles nothing.
"""

import jax
import jax.numpy as jnp
import numpy as np


def device_array(value, dtype=None) -> jax.Array:
    """``value`` (a Python number or sequence, a NumPy or JAX array, a tracer) as a JAX array of
    ``dtype`` (NumPy's choice by default: float64 for a Python float)."""
    if isinstance(value, jax.Array):
        return value if dtype is None or value.dtype == dtype else jnp.asarray(value, dtype=dtype)
    return jax.device_put(np.asarray(value, dtype=dtype))


def array_namespace(*trees):
    """``jax.numpy`` where any leaf of ``trees`` is traced, else ``numpy``."""
    leaves = jax.tree_util.tree_leaves(trees)
    return jnp if any(isinstance(leaf, jax.core.Tracer) for leaf in leaves) else np


def row_blocks(rows: np.ndarray, size: int):
    """``rows`` (N, ...) in consecutive blocks of ``size`` rows (the last one shorter)."""
    for start in range(0, rows.shape[0], size):
        yield rows[start:start + size]


def map_in_chunks(fn, blocks, size: int):
    """For each host block (n <= ``size`` rows) of ``blocks``, ``fn`` of it padded to exactly
    ``size`` rows (its last row repeated), so that one compiled program of ``size`` rows serves
    every block; yields the outputs (a tuple of arrays with the rows first) on the host, cut
    back to the block's n rows."""
    for block in blocks:
        n = block.shape[0]
        if n < size:
            block = np.concatenate([block, np.repeat(block[-1:], size - n, axis=0)])
        outputs = jax.device_get(fn(jax.device_put(np.ascontiguousarray(block))))
        yield tuple(np.asarray(out)[:n] for out in jax.tree_util.tree_leaves(outputs))
