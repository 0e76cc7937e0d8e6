"""``python -m benchmarks.cli_flows``: what a user waits for, command by command, cold and warm.

Each flow runs as the user runs it, a fresh ``jaxcal`` process, under ``/usr/bin/time`` (user +
system CPU-seconds and wall seconds) and ``JAX_LOG_COMPILES=1`` (programs built: JAX's
``Compiling`` records, a program lowered for jaxcal's program store counted once; those the
persistent cache served: its ``cache hit`` records). Cold is an
empty compilation cache, warm the same command again. The baseline, in the same run, is
``python -c "import jax"``: a warm command's CPU time is reported as a ratio to it.

Flows (``--flows``): ``calibrate``, simulate then calibrate (TSVD, GCV) of a 40-row 6-DOF file of
each built-in model, and a 47-row file of the same pose bucket after it; ``design``, ``jaxcal
design poses --dof 6`` of each built-in model: N = 22 cold and warm, N = 30 after it, and N = 22
with ``--steps 200`` (the gradient program) from an empty cache again.

Writes ``cli_flows.json`` and prints a Markdown table (``--out DIR``, this folder by default).
Exit status 0, 1 when a command failed, 2 for bad arguments.
"""

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile

MODELS = ("3prs", "hexapod", "ru-pus-prs")
#: The simulation seed of each file (seeds whose calibration converges on every model; as in
#: tests/test_compile_budget.py).
SEEDS = {40: 1, 47: 2}
DEFAULT_OUT = os.path.dirname(os.path.abspath(__file__))
_TIME = re.compile(r"^CPU (?P<user>[\d.]+) (?P<system>[\d.]+) (?P<wall>[\d.]+)$", re.MULTILINE)


def measure(argv, cache: str, cwd: str) -> dict:
    """CPU-seconds, wall seconds and program counts of one command in a fresh process."""
    environment = dict(os.environ, JAX_LOG_COMPILES="1", JAXCAL_CACHE_DIR=cache)
    done = subprocess.run(
        ["/usr/bin/time", "-f", "CPU %U %S %e", *argv], cwd=cwd, env=environment,
        capture_output=True, text=True,
    )
    times = _TIME.findall(done.stderr)
    if done.returncode != 0 or not times:
        raise RuntimeError(f"{' '.join(argv)} failed ({done.returncode}): {done.stderr[-2000:]}")
    user, system, wall = (float(v) for v in times[-1])
    return {
        "cpu_s": round(user + system, 2),
        "wall_s": wall,
        # ``jit(stored_NAME)`` is NAME lowered for jaxcal's program store, compiled as jit(NAME).
        "programs": len([line for line in done.stderr.splitlines()
                         if line.startswith("Compiling ") and not line.startswith("Compiling jit(stored_")]),
        "loaded_from_cache": done.stderr.count("Persistent compilation cache hit"),
    }


def _design_flows(jaxcal, model, cache, work, rows) -> None:
    poses = [jaxcal, "design", "poses", "--model", model, "--dof", "6", "--poses", "22", "--out", "plan.csv", "--force"]
    shutil.rmtree(cache, ignore_errors=True)
    rows[f"design poses {model} cold"] = measure(poses, cache, work)
    rows[f"design poses {model} warm"] = measure(poses, cache, work)
    rows[f"design poses {model} N = 30 after it"] = measure([*poses[:8], "30", *poses[9:]], cache, work)
    shutil.rmtree(cache, ignore_errors=True)
    rows[f"design poses {model} --steps 200 cold"] = measure([*poses, "--steps", "200"], cache, work)


def run(out: str, flows=("calibrate", "design")) -> dict:
    jaxcal = shutil.which("jaxcal")
    if jaxcal is None:
        raise RuntimeError("the jaxcal command is not installed (pip install -e .)")
    work = tempfile.mkdtemp(prefix="jaxcal-cli-flows-")
    cache = os.path.join(work, "cache")
    rows = {"import_jax": measure([sys.executable, "-c", "import jax"], "off", work)}
    for model in MODELS if "design" in flows else ():
        _design_flows(jaxcal, model, cache, work, rows)
    for model in MODELS if "calibrate" in flows else ():
        for poses in (40, 47):
            subprocess.run(
                [jaxcal, "simulate", "--model", model, "--dof", "6", "--poses", str(poses), "--seed", str(SEEDS[poses]),
                 "--out", f"{model}-{poses}.csv", "--truth", f"{model}-{poses}-truth.json"],
                cwd=work, check=True, capture_output=True, env=dict(os.environ, JAXCAL_CACHE_DIR="off"),
            )
        shutil.rmtree(cache, ignore_errors=True)
        calibrate = [jaxcal, "calibrate", f"{model}-40.csv", "--model", model, "--out", "r.json", "--force"]
        rows[f"calibrate {model} cold"] = measure(calibrate, cache, work)
        rows[f"calibrate {model} warm"] = measure(calibrate, cache, work)
        calibrate[2] = f"{model}-47.csv"
        rows[f"calibrate {model} 47 rows, same bucket"] = measure(calibrate, cache, work)
    shutil.rmtree(work, ignore_errors=True)
    baseline = rows["import_jax"]["cpu_s"]
    for name, row in rows.items():
        row["cpu_over_import_jax"] = round(row["cpu_s"] / baseline, 2)
    path = os.path.join(out, "cli_flows.json")
    with open(path + ".partial", "w") as handle:
        json.dump(rows, handle, indent=1)
    os.replace(path + ".partial", path)
    return rows


def table(rows: dict) -> str:
    lines = ["| flow | CPU-s | wall s | / import jax | programs | of them loaded |", "|---|---|---|---|---|---|"]
    for name, row in rows.items():
        lines.append(
            f"| {name} | {row['cpu_s']} | {row['wall_s']} | {row['cpu_over_import_jax']} | {row['programs']} "
            f"| {row['loaded_from_cache']} |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.cli_flows", description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=DEFAULT_OUT, help="folder for cli_flows.json (default: benchmarks/)")
    parser.add_argument("--flows", default="calibrate,design", help="calibrate, design or both (the default)")
    args = parser.parse_args(argv)
    flows = tuple(args.flows.split(","))
    if not flows or set(flows) - {"calibrate", "design"}:
        print(f"python -m benchmarks.cli_flows: error: --flows takes calibrate and/or design, got {args.flows!r}",
              file=sys.stderr)
        return 2
    if not os.path.isdir(args.out):
        print(f"python -m benchmarks.cli_flows: error: --out {args.out!r} is no folder", file=sys.stderr)
        return 2
    try:
        rows = run(args.out, flows)
    except RuntimeError as error:
        print(f"python -m benchmarks.cli_flows: failed: {error}", file=sys.stderr)
        return 1
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
