"""Process-wide JAX settings: calibration resolves micrometres over metres, so float64."""

import jax

jax.config.update("jax_enable_x64", True)
