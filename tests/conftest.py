"""Shared fixtures: the two models, their nominal parameters, and random parameter errors."""

import os

import jax
import jax.numpy as jnp
import pytest

import jaxcal

# Reuse compiled XLA programs across test runs (compilation dominates the suite's time; the
# cache is keyed by the program, so it cannot change a result).
jax.config.update(
    "jax_compilation_cache_dir",
    os.environ.get("JAXCAL_TEST_CACHE", os.path.expanduser("~/.cache/jaxcal/xla-tests")),
)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)

MODEL_NAMES = ("3prs", "ru-pus-prs")


def perturbed_parameters(params, key, length_error=1e-4, angle_error=1e-3):
    """Nominal parameters plus Gaussian errors: ``length_error`` m and ``angle_error`` rad (std)."""
    flat, unflatten = jaxcal.flatten_parameters(params)
    units = jaxcal.parameter_units(params)
    scale = jnp.array([length_error if u == "m" else angle_error for u in units])
    return unflatten(flat + scale * jax.random.normal(key, flat.shape))


@pytest.fixture(params=MODEL_NAMES)
def model(request):
    return jaxcal.get_model(request.param)


@pytest.fixture(scope="session")
def models():
    return {name: jaxcal.get_model(name) for name in MODEL_NAMES}
