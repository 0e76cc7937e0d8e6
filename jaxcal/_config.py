"""Process-wide JAX settings.

- float64: calibration resolves micrometres over metres.
- XLA's CPU backend single-threaded in its Eigen pool (``--xla_cpu_multi_thread_eigen=false``),
  unless ``XLA_FLAGS`` already sets it: jaxcal's programs are many small batched linear-algebra
  operations, which the pool splits into work items that wait for each other. With another
  busy process on a 2-core machine a vmapped identification batch ran 4-9x slower with the
  pool on (0.75-7.3 s against 0.8 s, ``benchmarks`` and a reproduce stage, measured here);
  the test suite's parallel workers are such processes. It only takes effect if no JAX
  computation ran before jaxcal was imported.
"""

import os

_EIGEN_FLAG = "--xla_cpu_multi_thread_eigen"
if _EIGEN_FLAG not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + f" {_EIGEN_FLAG}=false").strip()

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
