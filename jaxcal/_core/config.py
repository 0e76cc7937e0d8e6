"""Precision policy, set only when asked: :func:`configure`.

Importing jaxcal changes nothing global: not JAX's configuration, not ``os.environ``. jaxcal
needs float64 (calibration resolves micrometres over metres) and refuses to run without it
(:func:`require_float64`); :func:`configure` switches it on, and the ``jaxcal`` command calls it
for its own process. The thread settings jaxlib 0.10 needs are apart, in
:func:`jaxcal.internal.limit_threads`.
"""

import os

import jax

from .programs import enable_program_store


def require_float64() -> None:
    """Raise a clear error unless JAX computes in float64 (``jax_enable_x64``)."""
    if not jax.config.jax_enable_x64:
        from .errors import JaxcalInputError

        raise JaxcalInputError(
            "jaxcal computes in float64, but JAX is in float32 mode: call jaxcal.configure() "
            "(or jax.config.update('jax_enable_x64', True)) before using jaxcal"
        )


def configure(*, compilation_cache: str = None) -> None:
    """Set up this process for jaxcal: float64 (``jax_enable_x64``), optionally the cache.

    **Arguments:**

    - `compilation_cache`: a directory for JAX's persistent compilation cache, so that a later
      process reuses compiled programs (see :func:`enable_compilation_cache`); ``None`` leaves
      the cache as JAX has it.

    Call it before JAX's first computation. With jaxlib 0.10, call
    :func:`jaxcal.internal.limit_threads` first too (the ``jaxcal`` command does both): it
    avoids a deadlock of that release's batched LAPACK kernels. Safe to call more than once.
    """
    jax.config.update("jax_enable_x64", True)
    if compilation_cache is not None:
        enable_compilation_cache(compilation_cache)


def enable_compilation_cache(directory, *, store_programs: bool = True) -> None:
    """Keep every compiled XLA program in ``directory`` (created private, mode 0700), so that a
    later process with the same programs loads them instead of compiling; with
    ``store_programs``, jaxcal's traced programs too, in ``directory/jaxcal-programs`` (see
    :func:`jaxcal.internal.enable_program_store`), so that it does not trace them again either.

    Every program is kept (no minimum compile time or size): ``jaxcal reproduce --quick``
    writes about 330 programs, 4 MB, and a second run compiles none. JAX treats the directory
    as trusted code: keep it private. A process that keeps very many compiled programs alive
    can run out of memory mappings (about 50 per program), which shows first as a crash in the
    cache's write; the write is not the cause.
    """
    directory = os.fspath(directory)
    os.makedirs(directory, mode=0o700, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", directory)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    if store_programs:
        enable_program_store(os.path.join(directory, "jaxcal-programs"))


__all__ = ["configure", "enable_compilation_cache", "require_float64"]
