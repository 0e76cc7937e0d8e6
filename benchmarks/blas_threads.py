"""The number of OpenBLAS threads both sides of the benchmark run with.

NumPy (``libscipy_openblas64_``) and SciPy (``libscipy_openblas``, whose LAPACK jaxlib's CPU
kernels call for SVD, LU and QR) each load an OpenBLAS. On this 2-core machine, shared with
other jobs, their default of one thread per core made a LAPACK call inside an XLA program
(a (1000, 33) SVD) take from 2 ms to 0.4 s, depending on the load (OpenBLAS's worker
threads compete with XLA's own thread pool), and NumPy's 2 to 6 times slower than on one
thread. The benchmark therefore runs both sides with the same, configurable count, one thread
by default, and records it.

Before NumPy is imported the count is set through ``OPENBLAS_NUM_THREADS``; afterwards (the
runner called from a test) through ``openblas_set_num_threads`` of every OpenBLAS the process
has loaded, as threadpoolctl does.
"""

import ctypes
import os
import sys

_SETTERS = (
    "scipy_openblas_set_num_threads64_",
    "scipy_openblas_set_num_threads",
    "openblas_set_num_threads",
)
_GETTERS = (
    "scipy_openblas_get_num_threads64_",
    "scipy_openblas_get_num_threads",
    "openblas_get_num_threads",
)


def _call_first(path, names, *args):
    library = ctypes.CDLL(path)
    for name in names:
        function = getattr(library, name, None)
        if function is not None:
            return function(*args)
    return None


def configure(threads):
    """Use ``threads`` OpenBLAS threads (an int >= 1), or leave the default (``None``)."""
    if threads is None:
        return
    if "numpy" not in sys.modules:
        for variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ[variable] = str(threads)
        return
    from jaxcal._core.threads import loaded_openblas  # NumPy is loaded by now

    for path in loaded_openblas():
        _call_first(path, _SETTERS, int(threads))


def report() -> dict:
    """``{library file name: thread count}`` of every OpenBLAS loaded (call after NumPy, SciPy
    and a JAX linear-algebra call have loaded theirs)."""
    from jaxcal._core.threads import loaded_openblas

    counts = {}
    for path in loaded_openblas():
        count = _call_first(path, _GETTERS)
        if count is not None:
            counts[os.path.basename(path)] = int(count)
    return counts


_PROBE = r"""
import json, statistics, time
import numpy as np
import jax
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
a = np.random.default_rng(0).standard_normal((1000, 33))
svd = jax.jit(lambda m: jnp.linalg.svd(m, full_matrices=False))
b = jnp.asarray(a)
def median(fn, n=20):
    jax.block_until_ready(fn())
    times = []
    for _ in range(n):
        t = time.perf_counter(); jax.block_until_ready(fn()); times.append(time.perf_counter() - t)
    return statistics.median(times)
print(json.dumps({"numpy_svd_s": median(lambda: np.linalg.svd(a, full_matrices=False)),
                  "jax_svd_s": median(lambda: svd(b))}))
"""


def probe(timeout_s: float = 120.0) -> dict:
    """The median time of one (1000, 33) SVD in NumPy and inside a jitted JAX program, in a
    fresh process with OpenBLAS's default thread count and with one thread (what the choice
    of :func:`configure` rests on). ``{"default": {...}, "1": {...}}``, seconds."""
    import json
    import subprocess

    results = {}
    for label, threads in (("default", None), ("1", "1")):
        env = {
            k: v
            for k, v in os.environ.items()
            if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
        }
        if threads is not None:
            env["OPENBLAS_NUM_THREADS"] = threads
        try:
            done = subprocess.run(
                [sys.executable, "-c", _PROBE],
                env=env,
                capture_output=True,
                text=True,
                timeout=timeout_s,
                check=True,
            )
            results[label] = json.loads(done.stdout.strip().splitlines()[-1])
        except (subprocess.SubprocessError, ValueError, IndexError) as error:
            results[label] = {"error": str(error)[:300]}
    return results
