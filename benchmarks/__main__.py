"""``python -m benchmarks``: run the workloads, print the table, write the results.

Writes ``results.json``, ``RESULTS.md`` and ``scaling.png`` into ``--out`` (this folder,
``benchmarks/``, by default), replacing earlier ones. Exit status 0, or 2 for bad arguments.
NumPy and JAX are imported only after the arguments are read, so that the OpenBLAS thread
count (``--blas-threads``) applies to both.
"""

import argparse
import dataclasses
import os
import sys
import time

from . import blas_threads

DEFAULT_OUT = os.path.dirname(os.path.abspath(__file__))


def _positive_int(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}")
    return value


def _positive_float(text):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a positive number of seconds, got {text!r}"
        ) from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a positive number of seconds, got {text!r}")
    return value


def _threads(text):
    return None if text == "default" else _positive_int(text)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m benchmarks",
        description=(
            "Benchmarks of jaxcal against a NumPy/SciPy baseline (issue 5): W1 identification "
            "Jacobian, W2 one identification, W3 a vmapped ridge sweep with its LAPACK floor, "
            "W4 scaling; W5 design studies (issue 12: plan optimisation, gradient of an index "
            "against the index)."
        ),
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="a small run (under a minute, mostly compiling; used by the tests)",
    )
    p.add_argument(
        "--out",
        default=DEFAULT_OUT,
        metavar="DIR",
        help="folder for results.json, RESULTS.md and scaling.png (default: %(default)s)",
    )
    p.add_argument(
        "--repeats",
        type=_positive_int,
        metavar="R",
        help="at least R timed calls after the first, per measurement (default 5, quick 2)",
    )
    p.add_argument(
        "--baseline-budget",
        type=_positive_float,
        metavar="S",
        help="seconds W3's baseline may take before it times a subset of the grid and "
        "extrapolates (default 120, quick 2)",
    )
    p.add_argument(
        "--blas-threads",
        type=_threads,
        default=1,
        metavar="T",
        help="OpenBLAS threads for NumPy, SciPy and jaxlib's LAPACK calls, or 'default' "
        "(default: 1; see benchmarks/blas_threads.py)",
    )
    p.add_argument(
        "--only",
        type=_workloads,
        metavar="W[,W...]",
        help="run only these workloads, e.g. W5 (default: all; W4 needs W1 and W3)",
    )
    return p


WORKLOADS = ("W1", "W2", "W3", "W4", "W5")


def _workloads(text):
    names = tuple(dict.fromkeys(name.strip().upper() for name in text.split(",")))
    unknown = [name for name in names if name not in WORKLOADS]
    if unknown or not names:
        raise argparse.ArgumentTypeError(
            f"expected workloads among {', '.join(WORKLOADS)}, got {text!r}"
        )
    if "W4" in names and not {"W1", "W3"} <= set(names):
        raise argparse.ArgumentTypeError("W4 reuses W1 and W3: name them too")
    return names


def run(settings, out: str, command: str, blas: object, only: tuple = WORKLOADS) -> dict:
    """Run the workloads ``only`` (all by default) with ``settings``, write the outputs into
    ``out``, return the results."""
    from . import report, workloads

    start = time.perf_counter()
    machine = workloads.machine()
    results = {"command": command, "machine": machine, "workloads": {}}
    for name, workload in (
        ("W1", lambda: workloads.jacobian_workload(settings)),
        ("W2", lambda: workloads.identification_workload(settings)),
        ("W3", lambda: workloads.sweep_workload(settings)),
        ("W4", lambda: workloads.scaling_workload(
            settings, results["workloads"]["W1"], results["workloads"]["W3"]
        )),
        ("W5", lambda: workloads.design_workload(settings)),
    ):
        if name in only:
            print(f"running {name} ...", file=sys.stderr, flush=True)
            results["workloads"][name] = workload()
    if settings.profile and "W3" in only:
        print("probing the OpenBLAS thread count ...", file=sys.stderr, flush=True)
        results["blas_probe"] = blas_threads.probe()
    results["settings"] = {
        **dataclasses.asdict(settings),
        "blas_threads": "default" if blas is None else blas,
    }
    results["machine"]["openblas_threads"] = blas_threads.report()
    results["targets"] = report.targets(results["workloads"])
    results["notes"] = report.where_the_time_goes(results["workloads"])
    results["run_time_s"] = time.perf_counter() - start
    results["machine"]["load_average_at_end"] = os.getloadavg()
    paths = report.write_outputs(results, out)
    print(report.text_table(results))
    print("\nwrote " + ", ".join(paths.values()))
    return results


def main(argv=None) -> int:
    p = parser()
    args = p.parse_args(argv)
    out = os.path.abspath(args.out)
    if os.path.exists(out) and not os.path.isdir(out):
        p.error(f"--out {args.out!r} exists and is not a folder")
    parent = os.path.dirname(out)
    if not os.path.isdir(parent):
        p.error(f"--out {args.out!r}: its parent folder {parent!r} does not exist")
    blas_threads.configure(args.blas_threads)

    from . import workloads

    settings = workloads.QUICK if args.quick else workloads.Settings()
    changes = {}
    if args.repeats is not None:
        changes.update(repeats=args.repeats, sweep_repeats=args.repeats)
    if args.baseline_budget is not None:
        changes["baseline_budget_s"] = args.baseline_budget
    settings = dataclasses.replace(settings, **changes)
    command = " ".join(["python -m benchmarks", *(sys.argv[1:] if argv is None else argv)])
    run(settings, out, command, args.blas_threads, args.only or WORKLOADS)
    return 0


if __name__ == "__main__":
    sys.exit(main())
