"""Seeds as a user types them, any non-negative integer, to ``jax.random`` keys.

The rule (documented in docs/cli.md):

- a seed below ``2**64`` is the key ``jax.random.PRNGKey(seed)`` of JAX's default generator
  (threefry, with 64-bit integers enabled, as jaxcal runs): the two 32-bit words
  ``(seed >> 32, seed & 0xFFFFFFFF)``, built here without a compiled program, so that every seed
  a user has typed before gives the same draws;
- a larger seed is first reduced to 64 bits: the first eight bytes (big-endian) of the SHA-256 of
  its decimal digits. Two seeds that large may share a key with probability about ``2**-64``.

Anything else (a negative number, a bool, a float, a string) is refused by name.
"""

import hashlib

import jax
import numpy as np

from .errors import JaxcalInputError

_WORD = 0xFFFFFFFF


def check_seed(seed, name: str = "seed") -> int:
    """``seed`` as a Python int, or :class:`jaxcal.JaxcalInputError` naming ``name``."""
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise JaxcalInputError(f"{name} must be a whole number >= 0, got {seed!r}")
    return int(seed)


def seed_to_64_bits(seed: int) -> int:
    """The 64-bit seed the key is made from (see the module docstring)."""
    seed = check_seed(seed)
    if seed < 2**64:
        return seed
    digest = hashlib.sha256(str(seed).encode("ascii")).digest()
    return int.from_bytes(digest[:8], "big")


def key_from_seed(seed) -> jax.Array:
    """The ``jax.random`` key (2,) uint32 of ``seed`` (see the module docstring); a traced seed
    goes through ``jax.random.PRNGKey``."""
    if isinstance(seed, jax.core.Tracer):
        return jax.random.PRNGKey(seed)
    bits = seed_to_64_bits(seed)
    return jax.device_put(np.array([bits >> 32, bits & _WORD], dtype=np.uint32))
