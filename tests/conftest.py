"""Shared fixtures: the two models, their nominal parameters, and random parameter errors."""

import os

import jax
import pytest

import jaxcal

# Reuse compiled XLA programs across test runs (compilation dominates the suite's time; the
# cache is keyed by the program, so it cannot change a result).
CACHE = os.environ.get("JAXCAL_TEST_CACHE", os.path.expanduser("~/.cache/jaxcal/xla-tests"))
jax.config.update("jax_compilation_cache_dir", CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)
# The CLI (run in-process by the tests), subprocesses and notebook kernels use the same cache.
os.environ["JAXCAL_CACHE_DIR"] = CACHE
os.environ["JAX_COMPILATION_CACHE_DIR"] = CACHE

MODEL_NAMES = ("3prs", "ru-pus-prs")


def perturbed_parameters(params, key):
    """Nominal parameters plus the default simulated errors (0.1 mm, 1 mrad std)."""
    return jaxcal.perturb_parameters(params, key)


@pytest.fixture(params=MODEL_NAMES)
def model(request):
    return jaxcal.get_model(request.param)


@pytest.fixture(scope="session")
def models():
    return {name: jaxcal.get_model(name) for name in MODEL_NAMES}
