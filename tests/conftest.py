"""Shared fixtures: the two models, their nominal parameters, and random parameter errors."""

import os

import jax
import pytest

import jaxcal

# No persistent compilation cache: writing some of our executables to JAX's cache crashed
# (a segmentation fault inside jax's compilation_cache.put_executable_and_time, jax 0.10.2, CPU).
os.environ["JAXCAL_CACHE_DIR"] = ""

MODEL_NAMES = ("3prs", "ru-pus-prs")


def perturbed_parameters(params, key):
    """Nominal parameters plus the default simulated errors (0.1 mm, 1 mrad std)."""
    return jaxcal.perturb_parameters(params, key)


@pytest.fixture(scope="module", autouse=True)
def _release_compiled_programs():
    """Drop JAX's compiled programs after each test module. A test process compiles hundreds of
    programs; kept alive together they exhausted the process's memory mappings, and XLA's
    compiler aborted ("LLVM compilation error: Cannot allocate memory")."""
    yield
    jax.clear_caches()


@pytest.fixture(params=MODEL_NAMES)
def model(request):
    return jaxcal.get_model(request.param)


@pytest.fixture(scope="session")
def models():
    return {name: jaxcal.get_model(name) for name in MODEL_NAMES}
