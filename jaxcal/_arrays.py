"""Host values onto the device without compiling anything.

With jax 0.10, ``jnp.asarray(numpy_array)`` outside ``jit`` compiles a small program (named
``stage``) for every shape and dtype it meets, and a Python number becomes a weakly typed
array, a second program for every function it reaches. :func:`device_array` transfers instead:
the value NumPy makes of it, as it is, strongly typed. JAX arrays and tracers pass through,
converted only where their dtype differs, so it is safe inside traced code as well.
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
