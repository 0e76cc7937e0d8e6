"""Steady-state timing, compile time and peak memory of one workload.

- Time: the first call (for JAX: tracing, compiling and one run) is timed on its own; then
  ``repeats`` calls, each waited for with ``jax.block_until_ready``, and their median is the
  steady-state time. Compile time = first call - steady-state median.
- Memory, measured in a separate call so that the measurement does not slow the timed ones:
  for NumPy code, the peak of Python's allocations (``tracemalloc``, which NumPy reports its
  array buffers to); for JAX code (which allocates outside Python), the peak resident set of
  the process during the call above its resident set before it (``VmHWM`` in
  ``/proc/self/status``, reset through ``/proc/self/clear_refs``, after glibc's
  ``malloc_trim`` has returned the free pages that the call would otherwise reuse unseen;
  where that is unavailable,
  ``resource.getrusage``'s ``ru_maxrss``, a process-lifetime maximum). ``memory_method`` says
  which. ``jax.devices()[0].memory_stats()`` is reported instead where the device has it (the
  CPU has not). An RSS increment misses memory the allocator hands out again without the
  system seeing it, so for JAX programs :func:`compiled_memory` also reports XLA's own buffer
  assignment (arguments, outputs, temporaries) of the program compiled ahead of time.
"""

import ctypes
import re
import resource
import statistics
import time
import tracemalloc

import equinox as eqx
import jax


def _status_kib(field):
    with open("/proc/self/status") as status:
        match = re.search(rf"^{field}:\s+(\d+) kB", status.read(), re.MULTILINE)
    return int(match.group(1)) if match else None


def _release_free_memory():
    """Give the allocator's free pages back to the system (glibc ``malloc_trim``), so that
    memory a call reuses from earlier calls counts in its resident-set increment."""
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


def _reset_peak_rss() -> bool:
    _release_free_memory()
    try:
        with open("/proc/self/clear_refs", "w") as clear:
            clear.write("5")
        return _status_kib("VmHWM") is not None
    except OSError:
        return False


def peak_rss_increment(fn):
    """``(bytes, method)``: peak resident set during ``fn()`` above the resident set before."""
    if _reset_peak_rss():
        before = _status_kib("VmRSS")
        jax.block_until_ready(fn())
        return 1024 * max(_status_kib("VmHWM") - before, 0), "peak RSS increment (VmHWM reset)"
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    jax.block_until_ready(fn())
    after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return 1024 * (after - before), "ru_maxrss increment (process maximum; 0 if not exceeded)"


def device_memory_peak(fn):
    """``(bytes, method)`` from the device's own allocator statistics, or ``(None, None)``."""
    stats = jax.devices()[0].memory_stats()
    if not stats or "peak_bytes_in_use" not in stats:
        return None, None
    jax.block_until_ready(fn())
    return jax.devices()[0].memory_stats()["peak_bytes_in_use"], "device peak_bytes_in_use"


def python_allocation_peak(fn):
    """``(bytes, method)``: peak of the allocations traced by ``tracemalloc`` during ``fn()``."""
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        fn()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak, "tracemalloc peak"


def compiled_memory(fn, *args) -> dict:
    """XLA's memory plan for ``fn(*args)`` (arrays in ``args`` traced, the rest static),
    compiled ahead of time: ``{"peak_bytes"`` (arguments + outputs + temporaries - aliased),
    ``"argument_bytes", "output_bytes", "temp_bytes", "xla_reported_peak_bytes",
    "lower_and_compile_s"}``. Compiles ``fn`` once more (there is no persistent cache)."""
    start = time.perf_counter()
    compiled = eqx.filter_jit(fn).lower(*args).compile().compiled
    elapsed = time.perf_counter() - start
    stats = compiled.memory_analysis()
    sizes = {
        "argument_bytes": int(stats.argument_size_in_bytes),
        "output_bytes": int(stats.output_size_in_bytes),
        "temp_bytes": int(stats.temp_size_in_bytes),
    }
    # XLA's CPU runtime allocates the temporaries as one buffer for the whole program, so the
    # footprint is their sum (its ``peak_memory_in_bytes`` comes out below ``temp_bytes`` on the
    # CPU, and is only recorded).
    peak = (
        sizes["argument_bytes"]
        + sizes["output_bytes"]
        + sizes["temp_bytes"]
        - int(stats.alias_size_in_bytes)
    )
    reported = getattr(stats, "peak_memory_in_bytes", None)
    return {
        "peak_bytes": int(peak),
        **sizes,
        "xla_reported_peak_bytes": None if reported is None else int(reported),
        "lower_and_compile_s": elapsed,
    }


def measure(fn, repeats: int, kind: str, min_total_s: float = 0.0, max_repeats: int = 200) -> dict:
    """Time ``fn`` (no arguments) at steady state and its peak memory; ``kind`` is ``"jax"``
    (compile time reported, memory by RSS) or ``"numpy"`` (memory by tracemalloc).

    At least ``repeats`` timed calls, more (up to ``max_repeats``) until they add up to
    ``min_total_s``: short calls get enough samples for their median to mean something on a
    shared machine.

    Returns ``{"first_s", "median_s", "min_s", "times_s", "repeats", "compile_s",
    "peak_memory_bytes", "memory_method", "output"}`` (``output``: the last call's result).
    """
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    start = time.perf_counter()
    output = jax.block_until_ready(fn())
    first = time.perf_counter() - start
    times = []
    while len(times) < repeats or (sum(times) < min_total_s and len(times) < max_repeats):
        start = time.perf_counter()
        output = jax.block_until_ready(fn())
        times.append(time.perf_counter() - start)
    median = statistics.median(times)
    if kind == "jax":
        peak, method = device_memory_peak(fn)
        if peak is None:
            peak, method = peak_rss_increment(fn)
    elif kind == "numpy":
        peak, method = python_allocation_peak(fn)
    else:
        raise ValueError(f"kind must be 'jax' or 'numpy', got {kind!r}")
    return {
        "first_s": first,
        "median_s": median,
        "min_s": min(times),
        "times_s": times,
        "repeats": len(times),
        "compile_s": max(first - median, 0.0) if kind == "jax" else None,
        "peak_memory_bytes": int(peak),
        "memory_method": method,
        "output": output,
    }
