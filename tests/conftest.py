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
jaxcal.internal.limit_threads()  # jaxlib 0.10's deadlock (jaxcal/_core/threads.py); a no-op elsewhere
jaxcal.configure(compilation_cache=TEST_CACHE)
# The jaxcal command (run in this process by run_cli, or as a subprocess) uses the same cache
# rather than the user's default one.
os.environ["JAXCAL_CACHE_DIR"] = TEST_CACHE

MODEL_NAMES = ("3prs", "ru-pus-prs")

_approx = pytest.approx


def _approx_of_host_values(expected, *args, **kwargs):
    """``pytest.approx`` that refuses a JAX array as the expected value, whatever the pytest
    version: pytest 9.2 reads ``expected.flat``, which JAX arrays do not have, so such a test
    passes with an older pytest and fails with a newer one. Convert with ``float()`` or
    ``np.asarray()`` first."""
    if isinstance(expected, jax.Array):
        raise TypeError("pytest.approx(expected) got a JAX array: pass float(...) or np.asarray(...)")
    return _approx(expected, *args, **kwargs)


pytest.approx = _approx_of_host_values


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


#: The slowest test modules (tens of seconds to minutes each, warm), started first: xdist hands
#: out whole modules (``--dist loadfile``), in collection order, and the study's module,
#: collected near the end, left one worker running it alone for minutes at the end of the run.
SLOW_MODULES = ("test_study.py", "test_design_notebook.py", "test_campaign_frames.py", "test_design_structure.py")


def pytest_collection_modifyitems(config, items):
    """The :data:`SLOW_MODULES` first, in that order; every other test as collected."""
    rank = {name: i for i, name in enumerate(SLOW_MODULES)}
    items.sort(key=lambda item: rank.get(item.path.name, len(SLOW_MODULES)))


def _memory_maps():
    """``(in use, limit)`` of this process's memory mappings, or None where the system does not
    say (no ``/proc``)."""
    try:
        with open("/proc/self/maps") as maps:
            used = sum(1 for _ in maps)
        with open("/proc/sys/vm/max_map_count") as limit:
            return used, int(limit.read())
    except (OSError, ValueError):
        return None


@pytest.fixture(scope="module", autouse=True)
def _release_compiled_programs():
    """Drop JAX's compiled programs after a test module once they hold a quarter of the
    process's memory mappings (the other three quarters leave room for about a thousand more
    programs in the next module). A test process compiles hundreds of programs (about 50
    mappings each); kept alive together they exhausted the mappings, and XLA's compiler
    aborted ("LLVM compilation error: Cannot allocate memory"). Dropped after every module, as
    they were before, the programs the modules share (the tracker's identification, say) were
    traced and loaded again by each of them. Where the count is unknown, after every module."""
    yield
    maps = _memory_maps()
    if maps is None or maps[0] > maps[1] // 4:
        jax.clear_caches()


@pytest.fixture(params=MODEL_NAMES)
def model(request):
    return jaxcal.get_model(request.param)


@pytest.fixture(scope="session")
def models():
    return {name: jaxcal.get_model(name) for name in MODEL_NAMES}
