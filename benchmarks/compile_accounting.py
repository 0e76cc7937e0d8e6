"""Where a run's time goes in JAX's compile pipeline, by stage and by function.

Every program JAX runs goes through three stages before it computes: tracing the Python
function to a jaxpr, lowering the jaxpr to an MLIR module, and XLA's compilation of it (or, where
the persistent compilation cache has it, fetching and loading the compiled program). On a
2-core CPU these stages, not the arithmetic, are most of what ``pytest`` waits for and half of a
warm ``jaxcal reproduce``, and this module is how that was measured. Seconds are wall time in the
process (the stages run on its own thread); the per-function figures come from JAX's
``jax_log_compiles`` messages (the format of jax 0.10.2), the stage totals from
``jax.monitoring``.

As a pytest plugin, one JSON file per process (per xdist worker), from the repository's root
(``benchmarks/`` is not installed with jaxcal)::

    PYTHONPATH=. pytest -p benchmarks.compile_accounting   # into ./compile-accounting/
    python -m benchmarks.compile_accounting compile-accounting/

``JAXCAL_COMPILE_ACCOUNTING=DIR`` writes into ``DIR`` instead. The summary gives the stage
totals, and for the functions that cost most how many programs each built and how many of those
were built again (the same function and argument shapes and types, earlier in the same process
or in another one: static arguments are not in the message, so this counts some distinct programs
as repeats, eager primitives most). Processes the tests start (the ``jaxcal`` command,
notebooks) are not counted.
"""

import collections
import json
import logging
import os
import re
import sys
import zlib

_STAGE_EVENTS = {
    "/jax/core/compile/jaxpr_trace_duration": "tracing",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "lowering",
    "/jax/core/compile/backend_compile_duration": "compiling or loading",
}
_MESSAGE = re.compile(
    r"Finished (?P<stage>tracing|jaxpr to MLIR module conversion|XLA compilation of) \S+.* in "
    r"(?P<seconds>[0-9.e-]+) sec"
)
_STAGE_OF_MESSAGE = {"tracing": "tracing", "jaxpr to MLIR module conversion": "lowering",
                     "XLA compilation of": "compiling or loading"}


class _Recorder(logging.Handler):
    """Collects, per program, its name, a checksum of its argument signature and its stage times."""

    def __init__(self):
        super().__init__()
        self.stage_totals = collections.Counter()
        self.programs = []  # [name, signature checksum, {stage: seconds}]
        self._pending_trace = 0.0

    def duration(self, event, seconds, **_):
        if event in _STAGE_EVENTS:
            self.stage_totals[_STAGE_EVENTS[event]] += seconds

    def emit(self, record):
        message = record.getMessage()
        if message.startswith("Compiling "):
            name, _, signature = message[len("Compiling "):].partition(" with global shapes and types ")
            self.programs.append([name, zlib.crc32(signature.encode()), {"tracing": self._pending_trace}])
            self._pending_trace = 0.0
            return
        found = _MESSAGE.match(message)
        if found is None:
            return
        stage, seconds = _STAGE_OF_MESSAGE[found["stage"]], float(found["seconds"])
        if stage == "tracing":
            self._pending_trace = seconds  # logged before the program's "Compiling" line
        elif self.programs:
            self.programs[-1][2][stage] = seconds


def _attach(recorder):
    """Send JAX's compile messages to ``recorder`` alone (not to the test output); returns the
    function that undoes it."""
    import jax

    logger = logging.getLogger("jax")
    before = (logger.propagate, logger.level, jax.config.jax_log_compiles)
    jax.config.update("jax_log_compiles", True)
    logger.addHandler(recorder)
    logger.setLevel(logging.WARNING)
    logger.propagate = False

    def detach():
        logger.removeHandler(recorder)
        logger.propagate, level, log_compiles = before
        logger.setLevel(level)
        jax.config.update("jax_log_compiles", log_compiles)

    return detach


def _write(recorder, directory, worker):
    """Write ``recorder``'s record to ``directory/worker.json`` (atomically)."""
    os.makedirs(directory, exist_ok=True)
    record = {"stage_totals_s": dict(recorder.stage_totals), "programs": recorder.programs}
    path = os.path.join(directory, f"{worker}.json")
    with open(path + ".tmp", "w") as handle:
        json.dump(record, handle)
    os.replace(path + ".tmp", path)


_recorder = None


def pytest_configure(config):
    global _recorder
    from jax import monitoring

    _recorder = _Recorder()
    monitoring.register_event_duration_secs_listener(_recorder.duration)
    _attach(_recorder)


def pytest_sessionfinish(session):
    _write(_recorder, os.environ.get("JAXCAL_COMPILE_ACCOUNTING", "compile-accounting"),
           os.environ.get("PYTEST_XDIST_WORKER", "main"))


def _read(path):
    """``(stage totals, programs)`` of one process's file, or ``ValueError`` naming it."""
    try:
        with open(path) as handle:
            record = json.load(handle)
        stage_totals = {str(k): float(v) for k, v in record["stage_totals_s"].items()}
        programs = [(str(f), int(c), {str(k): float(v) for k, v in t.items()}) for f, c, t in record["programs"]]
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as error:
        raise ValueError(f"{path} is not a file this plugin wrote ({type(error).__name__}: {error})") from None
    return stage_totals, programs


def summarize(directory, top: int = 20) -> str:
    """The summary of the JSON files a run left in ``directory`` (see the module docstring);
    ``ValueError`` naming the problem where there are none or one is not such a file."""
    if not os.path.isdir(directory):
        raise ValueError(f"{directory} is not a directory")
    files = sorted(f for f in os.listdir(directory) if f.endswith(".json"))
    if not files:
        raise ValueError(f"no .json files in {directory}")
    stages, seen, built_in = collections.Counter(), set(), {}
    cost, built, repeated, repeated_cost = (collections.Counter() for _ in range(4))
    for name in files:
        stage_totals, programs = _read(os.path.join(directory, name))
        stages.update(stage_totals)
        built_in[name] = len(programs)
        for function, signature, times in programs:
            seconds = sum(times.values())
            cost[function] += seconds
            built[function] += 1
            if (function, signature) in seen:
                repeated[function] += 1
                repeated_cost[function] += seconds
            seen.add((function, signature))
    processes = sum(1 for name in files if built_in[name])
    lines = [f"{processes} process(es) that built programs; compile pipeline {sum(stages.values()):.1f} s: "
             + ", ".join(f"{stage} {seconds:.1f} s" for stage, seconds in stages.most_common())]
    lines.append(f"{sum(built.values())} programs built, {sum(repeated.values())} of them again "
                 f"({sum(repeated_cost.values()):.1f} s)")
    lines.append(f"{'function':40s} {'programs':>8s} {'again':>6s} {'seconds':>8s} {'again (s)':>9s}")
    for function, seconds in cost.most_common(top):
        lines.append(f"{function:40s} {built[function]:8d} {repeated[function]:6d} {seconds:8.1f} "
                     f"{repeated_cost[function]:9.1f}")
    return "\n".join(lines)


def main(argv) -> int:
    if len(argv) != 1:
        print("usage: python -m benchmarks.compile_accounting DIRECTORY", file=sys.stderr)
        return 2
    try:
        print(summarize(argv[0]))
    except ValueError as error:
        print(f"compile_accounting: error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
