"""What a run produces: the targets of issue 5, notes on where the time goes, the table
(stdout and ``RESULTS.md``), ``results.json`` and the scaling plot (PNG). Times in s."""

import io
import json
import math
import os

from jaxcal.io import write_atomic
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

MIB = 2.0**20

#: The targets of issue 5 (not timed tests: reported as met or not met).
W3_SPEEDUP_TARGET = 100.0
W3_FLOOR_TARGET = 3.0
W1_SPEEDUP_TARGET = 10.0
#: The targets of issue 12 (W5): plan optimisation's steady state, s; gradient / index.
W5_OPTIMISATION_TARGET_S = 30.0
W5_GRADIENT_RATIO_TARGET = 5.0


def targets(workloads: dict) -> list:
    """Each target of the workloads run with its measured value and whether it is met."""
    rows = _w1_w3_targets(workloads) if {"W1", "W3"} <= set(workloads) else []
    if "W5" in workloads:
        w5 = workloads["W5"]
        rows += [
            {
                "target": (
                    f"W5 plan optimisation ({plan['criterion']}, N={w5['n_poses']}, "
                    f"{w5['steps']} steps, "
                    f"{w5['starts']} starts) <= {W5_OPTIMISATION_TARGET_S:g} s steady state"
                ),
                "value": plan["jaxcal"]["median_s"],
                "threshold": W5_OPTIMISATION_TARGET_S,
                "met": plan["jaxcal"]["median_s"] <= W5_OPTIMISATION_TARGET_S,
            }
            for plan in w5["plans"]
        ]
        rows += [
            {
                "target": f"W5 gradient of {g['index']} <= {W5_GRADIENT_RATIO_TARGET:g}x the index",
                "value": g["ratio"],
                "threshold": W5_GRADIENT_RATIO_TARGET,
                "met": g["ratio"] <= W5_GRADIENT_RATIO_TARGET,
            }
            for g in w5["gradients"]
        ]
    return rows


def _w1_w3_targets(workloads: dict) -> list:
    rows = [
        {
            "target": (
                f"W1 jacfwd >= {W1_SPEEDUP_TARGET:g}x faster than finite differences "
                f"(N={case['n_poses']})"
            ),
            "value": case["speedup"],
            "threshold": W1_SPEEDUP_TARGET,
            "met": case["speedup"] >= W1_SPEEDUP_TARGET,
        }
        for case in workloads["W1"]["cases"]
    ]
    w3 = workloads["W3"]
    rows.append(
        {
            "target": f"W3 sweep >= {W3_SPEEDUP_TARGET:g}x faster than the baseline",
            "value": w3["speedup"],
            "threshold": W3_SPEEDUP_TARGET,
            "met": w3["speedup"] >= W3_SPEEDUP_TARGET,
        }
    )
    rows.append(
        {
            "target": f"W3 sweep within {W3_FLOOR_TARGET:g}x of the LAPACK SVD floor",
            "value": w3["over_floor"],
            "threshold": W3_FLOOR_TARGET,
            "met": w3["over_floor"] <= W3_FLOOR_TARGET,
        }
    )
    return rows


def _floor_note(w3, profile) -> str:
    sweep, floor, iterations = w3["jaxcal"]["median_s"], w3["floor"]["median_s"], w3["iterations"]
    jac, step = profile["pass_jacobian_s"], profile.get("pass_step_s", profile["batched_svd"]["median_s"])
    start = "warm-started" if "batched_jacobian_warm" in profile else "from the home pose"
    cold = profile["batched_jacobian"]["median_s"]
    per_svd = floor / w3["floor"]["svd_count"]
    room = W3_FLOOR_TARGET * floor - iterations * step
    needed = (
        f"the Jacobian would have to get {iterations * jac / room:.2g}x cheaper"
        if room > 0
        else "jaxcal's batched linear steps alone would have to get faster"
    )
    return (
        f"W3 floor: the sweep takes {sweep:.3g} s = {profile['equivalent_passes']:.3g} passes of "
        f"{profile['pass_s']:.3g} s, each the identification Jacobian of all {w3['grid']} grid "
        f"points x {w3['n_poses']} poses ({start}: {jac:.3g} s, {100 * jac / (jac + step):.0f} % "
        f"of a pass; {cold:.3g} s with Newton from the home pose) "
        f"and their {w3['grid']} linear steps' factorisations ({step:.3g} s; "
        f"{1e3 * step / w3['grid']:.3g} ms each, against {1e3 * per_svd:.3g} ms for a NumPy SVD and "
        f"{1e3 * profile['single_svd_jax']['median_s']:.3g} ms for one SVD called alone in JAX). "
        f"The floor counts the SVDs only; {iterations} passes "
        f"of jaxcal's Jacobians alone are {iterations * jac / floor:.3g}x the floor: to come "
        f"within {W3_FLOOR_TARGET:g}x of it, {needed} (or be recomputed less often than every "
        f"iteration)."
    )


def _speedup_note(workloads) -> str:
    w3 = workloads["W3"]
    per_run = w3["baseline"]["per_grid_point_median_s"]
    per_point = w3["jaxcal"]["median_s"] / w3["grid"]
    speedups = [case["speedup"] for case in workloads["W1"]["cases"]]
    low, high = min(speedups), max(speedups)
    return (
        f"W3 speed-up: one baseline identification takes {per_run:.3g} s "
        f"({per_run / w3['iterations']:.3g} s per finite-difference Jacobian of 2 x "
        f"{w3['n_base']} perturbed parameter sets, batched), jaxcal's sweep {per_point:.3g} s per "
        f"grid point, while one jaxcal identification alone (W2) takes "
        f"{workloads['W2']['jaxcal']['median_s']:.3g} s: vmapping the grid buys nothing over "
        f"{w3['grid']} separate runs (each is already vectorised over the poses), so the speed-up "
        f"is about the Jacobian's (W1: {low:.3g}x to {high:.3g}x)."
    )


def _grid_note(grid) -> str:
    small, large = grid[0], grid[-1]
    per_small, per_large = small["jaxcal_s"] / small["grid"], large["jaxcal_s"] / large["grid"]
    return (
        f"W4 grid: jaxcal's sweep costs {per_small:.3g} s per grid point at G={small['grid']} and "
        f"{per_large:.3g} s at G={large['grid']} ({per_large / per_small:.2g}x): the vmapped "
        f"program gets slower per point as the grid grows (probably its working set outgrowing "
        f"the caches), so a large grid run in batches would be faster than one vmap over it all."
    )


def where_the_time_goes(workloads: dict) -> list:
    """Notes, from the run's own numbers, on the targets that are not met."""
    notes = []
    if not {"W1", "W3", "W4"} <= set(workloads):
        return notes
    w3 = workloads["W3"]
    profile = w3.get("profile")
    if w3["over_floor"] > W3_FLOOR_TARGET and profile:
        notes.append(_floor_note(w3, profile))
    if w3["speedup"] < W3_SPEEDUP_TARGET:
        notes.append(_speedup_note(workloads))
    grid = workloads["W4"]["grid"]
    if len(grid) >= 2 and (grid[-1]["jaxcal_s"] / grid[-1]["grid"]) > 1.2 * (
        grid[0]["jaxcal_s"] / grid[0]["grid"]
    ):
        notes.append(_grid_note(grid))
    if profile and profile["equivalent_passes"] > w3["iterations"] + 0.5:
        notes.append(
            f"W3 passes: the sweep's time is {profile['equivalent_passes']:.3g} passes (Jacobian + "
            f"SVD of every grid point) for {w3['iterations']} updates: the identification also "
            f"evaluates the Jacobian at the start and/or to check the last iterate."
        )
    for case in workloads["W1"]["cases"]:
        fk = case.get("forward_kinematics")
        if case["speedup"] < W1_SPEEDUP_TARGET and fk:
            jacobian, ours = case["jaxcal"]["median_s"], fk["jaxcal"]["median_s"]
            notes.append(
                f"W1 N={case['n_poses']}: jacfwd takes {jacobian:.3g} s, of which forward "
                f"kinematics alone (Newton from the home pose) {ours:.3g} s "
                f"({100 * ours / jacobian:.0f} %); the baseline's FK takes "
                f"{fk['baseline']['median_s']:.3g} s and its finite differences warm-start the "
                f"{2 * case['n_params']} perturbed solves."
            )
    return notes


# The table.


def _s(value):
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:.3g}"


def _mib(value):
    return "-" if value is None else f"{value / MIB:.3g}"


def _jax_mib(timing):
    """XLA's planned peak / the RSS increment measured, MiB."""
    planned = timing.get("xla_memory", {}).get("peak_bytes")
    return f"{_mib(planned)} / {_mib(timing['peak_memory_bytes'])}"


def _timed_row(workload: str, case: str, entry: dict, check: str, star: str = "") -> tuple:
    """A table row for a workload timed on both sides (``entry`` has ``jaxcal``, ``baseline``
    and ``speedup``)."""
    return (
        workload,
        case,
        _s(entry["jaxcal"]["median_s"]),
        _s(entry["jaxcal"]["compile_s"]),
        _s(entry["baseline"]["median_s"]) + star,
        f"{entry['speedup']:.3g}x{star}",
        _jax_mib(entry["jaxcal"]),
        _mib(entry["baseline"]["peak_memory_bytes"]),
        check,
    )


def table_rows(results: dict) -> list:
    """Rows of the results table: (workload, case, jaxcal s, compile s, baseline s, speed-up,
    jaxcal MiB, baseline MiB, check)."""
    w = results["workloads"]
    rows = _w1_to_w4_rows(w) if {"W1", "W2", "W3", "W4"} <= set(w) else []
    if "W5" in w:
        rows += _design_rows(w["W5"])
    return rows


def _design_rows(w5: dict) -> list:
    """W5's rows: jaxcal alone (no baseline); the check column has what the row shows."""
    better = {True: "higher", False: "lower"}
    rows = [
        (
            "W5 plan",
            (
                f"optimise {p['criterion']}, N={w5['n_poses']}, {w5['steps']} Adam steps, "
                f"{w5['starts']} starts, 5-DOF"
            ),
            _s(p["jaxcal"]["median_s"]),
            _s(p["jaxcal"]["compile_s"]),
            "-",
            "-",
            "-",
            "-",
            (
                f"{p['criterion']} best random {p['random_best']:.4g} -> {p['optimised']:.4g} "
                f"({better[p['higher_is_better']]} is better)"
            ),
        )
        for p in w5["plans"]
    ]
    rows += [
        (
            "W5 gradient",
            f"grad of {g['index']}",
            _s(g["gradient_timing"]["median_s"]),
            _s(g["gradient_timing"]["compile_s"]),
            "-",
            "-",
            "-",
            "-",
            (
                f"index {_s(g['index_timing']['median_s'])} s "
                f"(compile {_s(g['index_timing']['compile_s'])} s); "
                f"gradient {g['ratio']:.3g}x the index"
            ),
        )
        for g in w5["gradients"]
    ]
    return rows


def _w1_to_w4_rows(w: dict) -> list:
    rows = [
        _timed_row("W1 Jacobian", f"N={case['n_poses']}, {case['n_params']} params", case,
                   f"FD dev {case['fd_deviation_relative']:.2g} of max|J|")
        for case in w["W1"]["cases"]
    ]
    w2 = w["W2"]
    rows.append(_timed_row(
        "W2 identify", f"TSVD k={w2['truncation_rank']}, {w2['iterations']} it, N={w2['n_poses']}, 5-DOF",
        w2, f"max |dp| {w2['max_parameter_difference']:.2g}"))
    ls = w2["least_squares"]
    rows.append(_timed_row(
        "W2 LS",
        f"LS {ls['jaxcal_iterations']} it vs scipy LM ({ls['scipy_residual_evaluations']} FK solves), "
        f"N={ls['n_poses']}, 6-DOF",
        ls, f"max |d output| {ls['max_output_difference_m']:.2g} m"))
    w3 = w["W3"]
    rows.append(_timed_row(
        "W3 sweep", f"{w3['grid']} mu x {w3['iterations']} it, N={w3['n_poses']}, 5-DOF", w3,
        f"max |dp| {_s(w3['max_parameter_difference_mu_from_1e-6'])} (mu >= 1e-6), "
        f"{w3['max_parameter_difference']:.2g} (all mu)",
        star="*" if w3["baseline"]["extrapolated"] else ""))
    floor = w3["floor"]
    floor_rows = [("W3 SVD floor", f"{floor['svd_count']} NumPy SVDs {floor['shape'][0]}x{floor['shape'][1]}",
                   floor, w3["over_floor"], "")]
    if "qr_floor" in w3:
        qr, n = w3["qr_floor"], w3["qr_floor"]["shape"][1] - 1
        floor_rows.append(("W3 QR floor", f"{qr['count']} NumPy QRs {qr['shape'][0]}x{qr['shape'][1]} (mode r) + SVDs {n}x{n}",
                           qr, w3["over_qr_floor"], "the linear step's LAPACK work as jaxcal does it"))
    for workload, case, timing, ratio, check in floor_rows:
        rows.append((workload, case, "-", "-", _s(timing["median_s"]), f"jaxcal {ratio:.3g}x floor", "-",
                     _mib(timing["peak_memory_bytes"]), check))
    scaling = [("W4 vs N", f"Jacobian N={p['n_poses']}", p, "", "") for p in w["W4"]["poses"]]
    scaling += [("W4 vs grid", f"sweep G={p['grid']}", p, "+", f"floor {_s(p['floor_s'])} s") for p in w["W4"]["grid"]]
    for workload, case, point, mark, check in scaling:
        speedup = point["baseline_s"] / point["jaxcal_s"] if mark else point["speedup"]
        rows.append((workload, case, _s(point["jaxcal_s"]), _s(point["jaxcal_compile_s"]),
                     _s(point["baseline_s"]) + mark, f"{speedup:.3g}x", "-", "-", check))
    return rows


HEADER = (
    "workload",
    "case",
    "jaxcal (s)",
    "jaxcal compile (s)",
    "baseline (s)",
    "speed-up",
    "jaxcal peak (MiB): XLA / RSS",
    "baseline peak (MiB)",
    "check",
)


def _probe_line(probe) -> list:
    """The OpenBLAS thread-count probe, in a line, where it ran."""
    if not probe or any("error" in side for side in probe.values()):
        return []
    default, one = probe["default"], probe["1"]
    line = (
        "OpenBLAS threads (why 1): one (1000, 33) SVD takes "
        f"{1e3 * default['numpy_svd_s']:.3g} ms in NumPy and {1e3 * default['jax_svd_s']:.3g} ms "
        f"in a jitted JAX program with the default thread count, {1e3 * one['numpy_svd_s']:.3g} "
        f"and {1e3 * one['jax_svd_s']:.3g} ms with one thread (fresh processes, this run)."
    )
    return [line]


def _footnotes(results: dict) -> list:
    w = results["workloads"]
    lines = [
        "Times: steady-state median (after a first, compiling call); compile = first - median."
    ]
    if {"W1", "W3", "W4"} <= set(w):
        lines += _w1_to_w4_footnotes(w, results)
    if "W5" in w:
        lines.append(
            "W5: jaxcal alone (the baseline has no design studies); the plan rows time "
            "jaxcal.design.optimise_plan (the exchange plan, random starts, the compiled Adam loop, the values), the "
            f"gradient rows jax.grad of the jitted index ({w['W5']['n_targets']} targets)."
        )
    return lines


def _w1_to_w4_footnotes(w: dict, results: dict) -> list:
    ours, theirs = (w["W1"]["cases"][0][side]["memory_method"] for side in ("jaxcal", "baseline"))
    extrapolated = " (*)" if w["W3"]["baseline"]["extrapolated"] else ""
    lines = [
        (
            "Memory: jaxcal = XLA's planned peak (arguments + outputs + temporaries of the "
            f"compiled program; '-' where not computed) / {ours} during one call; "
            f"baseline = {theirs}."
        ),
        f"W3 baseline: {w['W3']['baseline']['how']}{extrapolated}.",
        *_probe_line(results.get("blas_probe")),
        "(+) W4 grid baseline: " + w["W4"]["grid_baseline_note"] + ".",
        (
            "Check: W1 the largest |FD - jacfwd| relative to max|J|; W2/W3 the largest difference "
            "of identified parameters (m or rad) between jaxcal and the baseline; W2 LS the "
            "largest difference of the measurements the two identified parameter sets predict."
        ),
    ]
    return lines


def text_table(results: dict) -> str:
    """The table as aligned plain text, with the targets and notes."""
    rows = [HEADER] + table_rows(results)
    widths = [max(len(str(row[i])) for row in rows) for i in range(len(HEADER))]
    lines = [
        "  ".join(str(cell).ljust(width) for cell, width in zip(row, widths)).rstrip()
        for row in rows
    ]
    lines.insert(1, "  ".join("-" * width for width in widths))
    lines += [""] + _footnotes(results) + ["", "Targets:"]
    lines += [
        f"  [{'met' if t['met'] else 'NOT met'}] {t['target']}: {t['value']:.3g}"
        for t in results["targets"]
    ]
    if results["notes"]:
        lines += ["", "Where the time goes:"] + [f"  - {note}" for note in results["notes"]]
    return "\n".join(lines)


def markdown(results: dict) -> str:
    """``RESULTS.md``: the table, the targets and the notes, ready to paste."""
    m = results["machine"]
    source = m.get("jaxcal_source") or {}
    version = (
        f"jaxcal at {source['commit'][:7]}"
        + (
            f" with uncommitted changes (diff sha1 {source['jaxcal_diff_sha1'][:12]})"
            if source["jaxcal_modified"]
            else ""
        )
        if source
        else "jaxcal (git state unknown)"
    )
    lines = [
        "# Benchmark results",
        "",
        (
            f"`{results['command']}` on {m['cpu_count']} x {m['cpu_model']}, jax {m['jax']}, "
            f"NumPy {m['numpy']}, SciPy {m['scipy']}; OpenBLAS threads "
            f"{results['settings']['blas_threads']} (both sides); load average at start "
            f"{', '.join(f'{x:.2f}' for x in m['load_average_at_start'])}, at the end "
            f"{', '.join(f'{x:.2f}' for x in m.get('load_average_at_end', ()))}; "
            f"{results['run_time_s']:.0f} s in all. The machine was shared with other jobs: "
            f"times are noisy. {version}."
        ),
        "",
        "| " + " | ".join(HEADER) + " |",
        "|" + "---|" * len(HEADER),
    ]
    lines += [
        "| " + " | ".join(str(cell).replace("|", "\\|") for cell in row) + " |"
        for row in table_rows(results)
    ]
    lines += [""] + _footnotes(results) + ["", "| target | value | met |", "|---|---|---|"]
    lines += [
        f"| {t['target']} | {t['value']:.3g} | {'yes' if t['met'] else '**no**'} |"
        for t in results["targets"]
    ]
    if results["notes"]:
        lines += ["", "Where the time goes:", ""] + [f"- {note}" for note in results["notes"]]
    return "\n".join(lines) + "\n"


# Files.


def _write_text(path: str, text: str) -> None:
    write_atomic(path, text, force=True)


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):
        return _jsonable(value.item())
    return value


def scaling_figure(results: dict, path: str) -> None:
    """The scaling plot: the Jacobian against N, the sweep against the grid size (log-log)."""
    w4 = results["workloads"]["W4"]
    figure = Figure(figsize=(10.5, 4.2))
    FigureCanvasAgg(figure)
    left, right = figure.subplots(1, 2)
    n = [p["n_poses"] for p in w4["poses"]]
    left.plot(n, [p["jaxcal_s"] for p in w4["poses"]], "o-", label="jaxcal (jacfwd, jit)")
    left.plot(n, [p["baseline_s"] for p in w4["poses"]], "s-", label="NumPy (central FD)")
    left.set(
        xscale="log",
        yscale="log",
        xlabel="poses N",
        ylabel="time (s)",
        title="W1/W4: identification Jacobian (36 params, 6-DOF)",
    )
    g = [p["grid"] for p in w4["grid"]]
    right.plot(g, [p["jaxcal_s"] for p in w4["grid"]], "o-", label="jaxcal sweep (vmap)")
    right.plot(g, [p["baseline_s"] for p in w4["grid"]], "s--", label="NumPy loop (G x one run)")
    right.plot(
        g, [p["floor_s"] for p in w4["grid"]], "^:", label="floor: G x iterations NumPy SVDs"
    )
    w3 = results["workloads"]["W3"]
    right.set(
        xscale="log",
        yscale="log",
        xlabel="ridge grid size G",
        ylabel="time (s)",
        title=f"W3/W4: ridge sweep, {w3['iterations']} iterations, N={w3['n_poses']}, 5-DOF",
    )
    for axis in (left, right):
        axis.grid(True, which="both", alpha=0.3)
        axis.legend(fontsize=8)
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, dpi=110, format="png")
    write_atomic(path, buffer.getvalue(), force=True)


def write_outputs(results: dict, directory: str) -> dict:
    """Write ``results.json``, ``RESULTS.md`` and ``scaling.png`` (where W4 ran) into
    ``directory``; returns their paths."""
    os.makedirs(directory, exist_ok=True)
    paths = {
        "json": os.path.join(directory, "results.json"),
        "markdown": os.path.join(directory, "RESULTS.md"),
        "plot": os.path.join(directory, "scaling.png"),
    }
    _write_text(paths["json"], json.dumps(_jsonable(results), indent=2) + "\n")
    _write_text(paths["markdown"], markdown(results))
    if {"W3", "W4"} <= set(results["workloads"]):
        scaling_figure(results, paths["plot"])
    else:
        del paths["plot"]
    return paths
