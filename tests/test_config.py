"""jaxcal.configure(): what it sets, and the XLA setting it must not set."""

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
