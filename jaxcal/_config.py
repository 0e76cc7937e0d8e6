"""Process-wide settings, changed only when asked: :func:`configure`.

Importing jaxcal changes nothing global: not JAX's configuration, not ``os.environ``. jaxcal
needs float64 (calibration resolves micrometres over metres) and refuses to run without it
(:func:`require_float64`); :func:`configure` switches it on, with two thread settings, and the
``jaxcal`` command calls it for its own process. Call it before JAX's first computation: the
XLA setting cannot change afterwards.

- **One XLA intra-op thread** (``NPROC=1``, which sizes XLA's CPU thread pool). With jaxlib
  0.10.2, a batched LAPACK kernel (the SVDs and LU solves of a vmapped identification) splits
  its batch into tasks on the pool it runs on and waits for them; two such kernels running
  side by side on a 2-thread pool wait for each other for ever (a deadlock: both pool threads
  blocked in ``ParallelBatchMap``, seen in ``jaxcal reproduce`` and the notebook). With one
  pool thread the kernels run their batches in turn. It also spares the machine: with another
  busy process on 2 cores, XLA's pool made a vmapped identification 4-9x slower; on an idle
  machine the pool and one thread ran as fast (``benchmarks/README.md``).
- **One OpenBLAS thread**: jaxlib's CPU LAPACK kernels call SciPy's OpenBLAS, which starts its
  own threads beside XLA's; under load one (1000, 33) SVD inside an XLA program took 0.4 s
  instead of 0.8 ms with OpenBLAS's default thread count.

What :func:`configure` does *not* set: XLA's ``--xla_cpu_multi_thread_eigen=false``, which
an earlier jaxcal set for the same reasons. With jaxlib 0.10.2 it gives wrong numbers: a
matrix product whose transposed result is used twice, ``(d.T, d.T)`` with
``d = dot_general(A.T, V)`` (what ``vmap`` makes of ``A.T @ v`` returned twice), comes out
wrong by O(1) (``tests/test_config.py`` keeps the reproduction).
"""

import ctypes
import os
import warnings

import jax

from ._programs import enable_program_store

_OPENBLAS_SETTERS = (
    "scipy_openblas_set_num_threads64_",
    "scipy_openblas_set_num_threads",
    "openblas_set_num_threads",
)


def require_float64() -> None:
    """Raise a clear error unless JAX computes in float64 (``jax_enable_x64``)."""
    if not jax.config.jax_enable_x64:
        from ._errors import JaxcalInputError

        raise JaxcalInputError(
            "jaxcal computes in float64, but JAX is in float32 mode: call jaxcal.configure() "
            "(or jax.config.update('jax_enable_x64', True)) before using jaxcal"
        )


def _loaded_openblas() -> list:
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
    for path in _loaded_openblas():
        try:
            library = ctypes.CDLL(path)
        except OSError:
            continue
        for name in _OPENBLAS_SETTERS:
            setter = getattr(library, name, None)
            if setter is not None:
                setter(int(threads))
                break


def configure(*, single_threaded: bool = True, compilation_cache: str = None) -> None:
    """Set up this process for jaxcal: float64, the thread settings, optionally the cache.

    **Arguments:**

    - `single_threaded`: one XLA intra-op thread (``NPROC=1``, unless ``NPROC`` is set) and one
      OpenBLAS thread (in the libraries already loaded, and through ``OPENBLAS_NUM_THREADS``
      in those loaded later); see the module docstring for why. The XLA setting takes effect
      only before JAX's first computation in the process; a warning says so when it comes
      too late.
    - `compilation_cache`: a directory for JAX's persistent compilation cache, so that a later
      process reuses compiled programs (see :func:`enable_compilation_cache`); ``None`` leaves
      the cache as JAX has it.

    Safe to call more than once.
    """
    jax.config.update("jax_enable_x64", True)
    if single_threaded:
        if "NPROC" not in os.environ:
            from jax._src import xla_bridge

            if xla_bridge.backends_are_initialized():
                warnings.warn(
                    "jaxcal.configure(): JAX has already run a computation, so XLA's thread pool "
                    "cannot change in this process; call configure() first (see its docstring)",
                    stacklevel=2,
                )
            else:
                os.environ["NPROC"] = "1"
        _set_openblas_threads(1)
    if compilation_cache is not None:
        enable_compilation_cache(compilation_cache)


def enable_compilation_cache(directory, *, store_programs: bool = True) -> None:
    """Keep every compiled XLA program in ``directory`` (created private, mode 0700), so that a
    later process with the same programs loads them instead of compiling; with
    ``store_programs``, jaxcal's traced programs too, in ``directory/jaxcal-programs`` (see
    :func:`jaxcal.enable_program_store`), so that it does not trace them again either.

    Every program is kept (no minimum compile time or size): ``jaxcal reproduce --quick``
    writes about 330 programs, 4 MB, and a second run compiles none. JAX treats the directory
    as trusted code: keep it private. (The crashes an earlier jaxcal saw in the cache's write
    were the process running out of memory mappings, about 50 per compiled program alive; the
    write was only where it ran out.)
    """
    directory = os.fspath(directory)
    os.makedirs(directory, mode=0o700, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", directory)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    if store_programs:
        enable_program_store(os.path.join(directory, "jaxcal-programs"))


__all__ = ["configure", "enable_compilation_cache", "require_float64"]
