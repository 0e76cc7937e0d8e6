"""Shared fixtures: the two models, their nominal parameters, and random parameter errors."""

import os
import tempfile

import jax
import pytest

import jaxcal

# One persistent compilation cache for the whole test run, shared by the xdist workers and by
# the modules after each one drops its compiled programs (below): a program compiled once
# (the tracker's two-stage identification, say) is loaded, not compiled, the next time. Keyed
# by JAX on the program and the versions, so a cache left by an earlier run is safe to reuse.
TEST_CACHE = os.environ.get("JAXCAL_TEST_CACHE_DIR") or os.path.join(
    tempfile.gettempdir(), f"jaxcal-test-cache-{os.getuid()}"
)
jaxcal.configure(compilation_cache=TEST_CACHE)
# The jaxcal command (run in this process by run_cli, or as a subprocess) uses the same cache
# rather than the user's default one.
os.environ["JAXCAL_CACHE_DIR"] = TEST_CACHE

MODEL_NAMES = ("3prs", "ru-pus-prs")


def run_cli(capsys, *argv):
    """``(exit status, stdout, stderr)`` of ``jaxcal ARGV`` run in this process."""
    from jaxcal.cli import main

    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def executed_notebook_outputs(notebook, tmp_path):
    """Execute a notebook (nbformat) in ``tmp_path``; check that every code cell ran without an
    error; return the outputs of all its cells."""
    from nbclient import NotebookClient

    # The kernel (a process of its own, whose notebook calls jaxcal.configure() alone) shares
    # the test run's compilation cache through JAX's own settings, read from its environment.
    with pytest.MonkeyPatch.context() as environment:
        environment.setenv("JAX_COMPILATION_CACHE_DIR", TEST_CACHE)
        environment.setenv("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
        environment.setenv("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")
        NotebookClient(notebook, timeout=600, kernel_name="python3",
                       resources={"metadata": {"path": str(tmp_path)}}).execute()
    code = [cell for cell in notebook.cells if cell.cell_type == "code"]
    assert all(cell.get("execution_count") for cell in code)  # every cell ran
    outputs = [o for cell in code for o in cell.get("outputs", [])]
    assert not [o for o in outputs if o.output_type == "error"]
    return outputs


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
