"""A workaround for jaxlib 0.10: one XLA thread and one OpenBLAS thread (:func:`limit_threads`).

This is not precision policy (that is :func:`jaxcal.configure`) but a defence against two
faults of the jaxlib releases named in :data:`AFFECTED_JAXLIB`, applied by the ``jaxcal``
command and the test harness for their own processes, and by a notebook or script that calls it
before its first computation:

- **A deadlock of batched LAPACK kernels on a larger XLA pool.** With jaxlib 0.10.2, a batched
  LAPACK kernel (the SVDs and LU solves of a vmapped identification) splits its batch into tasks
  on the pool it runs on and waits for them; two such kernels running side by side on a
  2-thread pool wait for each other for ever (both pool threads blocked in
  ``ParallelBatchMap``; seen in ``jaxcal reproduce`` and the reference study's notebook). With
  one pool thread (``NPROC=1``, which sizes XLA's CPU pool) the kernels run their batches in
  turn. It also spares a shared machine: with another busy process on 2 cores, XLA's pool made
  a vmapped identification 4-9x slower; on an idle machine one thread ran as fast
  (``benchmarks/README.md``).
- **OpenBLAS threads beside XLA's.** jaxlib's CPU LAPACK kernels call SciPy's OpenBLAS, which
  starts its own threads; under load one (1000, 33) SVD inside an XLA program took 0.4 s
  instead of 0.8 ms with OpenBLAS's default thread count.

What it does *not* set: XLA's ``--xla_cpu_multi_thread_eigen=false``, which would serve the same
ends. With jaxlib 0.10.2 it gives wrong numbers: a matrix product whose transposed result is
used twice, ``(d.T, d.T)`` with ``d = dot_general(A.T, V)`` (what ``vmap`` makes of ``A.T @ v``
returned twice), comes out wrong by O(1) (``tests/test_config.py`` keeps the reproduction).
"""

import ctypes
import os
import warnings

import jaxlib

#: jaxlib release series (major.minor) the workaround is for: the deadlock was seen with 0.10.2.
#: A later series is left to XLA's defaults until it is shown to need the same.
AFFECTED_JAXLIB = ("0.10",)

_OPENBLAS_SETTERS = (
    "scipy_openblas_set_num_threads64_",
    "scipy_openblas_set_num_threads",
    "openblas_set_num_threads",
)


def needs_thread_limit(version: str = None) -> bool:
    """Whether jaxlib ``version`` (the installed one by default) is one of :data:`AFFECTED_JAXLIB`."""
    version = jaxlib.__version__ if version is None else version
    return ".".join(version.split(".")[:2]) in AFFECTED_JAXLIB


def loaded_openblas() -> list:
    """Paths of the OpenBLAS libraries mapped into this process."""
    try:
        with open("/proc/self/maps") as maps:
            paths = {line.split()[-1] for line in maps if "/" in line}
    except OSError:
        return []
    return sorted(p for p in paths if "openblas" in os.path.basename(p).lower() and ".so" in p)


def _set_openblas_threads(threads: int) -> None:
    """Set the thread count of every OpenBLAS loaded in the process (as threadpoolctl does),
    and of those loaded later (through ``OPENBLAS_NUM_THREADS``)."""
    os.environ["OPENBLAS_NUM_THREADS"] = str(threads)
    for path in loaded_openblas():
        try:
            library = ctypes.CDLL(path)
        except OSError:
            continue
        for name in _OPENBLAS_SETTERS:
            setter = getattr(library, name, None)
            if setter is not None:
                setter(int(threads))
                break


def limit_threads(*, force: bool = False) -> bool:
    """One XLA intra-op thread (``NPROC=1``, unless ``NPROC`` is set) and one OpenBLAS thread
    (in the libraries already loaded, and through ``OPENBLAS_NUM_THREADS`` in those loaded
    later), where the installed jaxlib needs it (:func:`needs_thread_limit`) or ``force``.
    Returns whether it applied. Changes this process's environment: the ``jaxcal`` command and
    the test harness call it; a notebook or script calls it before its first computation.

    The XLA setting takes effect only before JAX's first computation in the process; a warning
    says so when it comes too late. Safe to call more than once.
    """
    if not (force or needs_thread_limit()):
        return False
    if "NPROC" not in os.environ:
        from jax._src import xla_bridge  # jax has no public "have the backends started?"

        if xla_bridge.backends_are_initialized():
            warnings.warn(
                "jaxcal.internal.limit_threads(): JAX has already run a computation, so XLA's "
                "thread pool cannot change in this process; call it first (see its docstring)",
                stacklevel=2,
            )
        else:
            os.environ["NPROC"] = "1"
    _set_openblas_threads(1)
    return True
