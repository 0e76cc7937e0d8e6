"""jaxcal.configure(): what it sets, and the XLA setting it must not set."""

import json
import os
import subprocess
import sys
import textwrap

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# With --xla_cpu_multi_thread_eigen=false, jaxlib 0.10.2 computes the first of two outputs
# that both transpose one dot_general wrong (by O(1)); jaxcal's sweeps build exactly that
# pattern (vmap of A.T @ v with A shared by the grid). configure() must not set that flag.
_PRODUCT_TWICE = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    import jaxcal
    jaxcal.configure()
    import jax
    V = np.random.default_rng(1).standard_normal((3, 33))
    A = np.random.default_rng(2).standard_normal((33, 33))
    twice = jax.jit(jax.vmap(lambda v, A: (lambda s: (s, s))(A.T @ v), in_axes=(0, None)))
    first, second = twice(V, A)
    expected = V @ A
    print(json.dumps({"x64": bool(jax.config.jax_enable_x64),
                      "openblas": __import__("os").environ.get("OPENBLAS_NUM_THREADS"),
                      "nproc": __import__("os").environ.get("NPROC"),
                      "error": float(max(np.abs(np.asarray(first) - expected).max(),
                                         np.abs(np.asarray(second) - expected).max()))}))
    """
)


def _run(env_extra=None):
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "OPENBLAS_NUM_THREADS", "NPROC")}
    env.update(env_extra or {})
    done = subprocess.run([sys.executable, "-c", _PRODUCT_TWICE], capture_output=True, text=True, env=env, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    import json

    return json.loads(done.stdout.strip().splitlines()[-1])


def test_configure_sets_float64_and_one_openblas_thread_and_keeps_products_right():
    result = _run()
    assert result["x64"] is True and result["openblas"] == "1" and result["nproc"] == "1"
    assert result["error"] < 1e-12


def test_the_xla_flag_configure_avoids_still_breaks_that_product():
    # The reason above, kept observable: if a later jaxlib fixes it, this test says so and the
    # flag (faster under load) can be reconsidered.
    result = _run({"XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false"})
    assert result["error"] > 1.0


_CACHE_PROBE = """
import json, sys
import jax
from jax import monitoring
import jaxcal
events = {}
monitoring.register_event_listener(lambda name, **kw: events.__setitem__(name, events.get(name, 0) + 1))
jaxcal.configure(compilation_cache=sys.argv[1])
manipulator = jaxcal.get_model("3prs")
inverse = jaxcal.inverse_kinematics(manipulator, manipulator.nominal_parameters(), jaxcal.task_grid(manipulator, 2))
jax.block_until_ready(inverse.actuators)
print(json.dumps(events))
"""


def test_a_second_process_loads_its_programs_from_the_persistent_cache(tmp_path):
    # The first process compiles and writes its programs; the second, with the same programs,
    # finds every one of them in the cache and compiles none.
    def run():
        result = subprocess.run([sys.executable, "-c", _CACHE_PROBE, str(tmp_path / "cache")],
                                capture_output=True, text=True, timeout=300)
        assert result.returncode == 0, result.stderr[-2000:]
        return json.loads(result.stdout.strip().splitlines()[-1])

    first, second = run(), run()
    requests = first["/jax/compilation_cache/compile_requests_use_cache"]
    assert first.get("/jax/compilation_cache/cache_misses", 0) >= 1
    assert second.get("/jax/compilation_cache/cache_misses", 0) == 0
    assert second["/jax/compilation_cache/cache_hits"] == requests >= 1
