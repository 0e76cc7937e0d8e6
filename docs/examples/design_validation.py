"""Proof by calibration (issue 12, item 3): plans optimised for each criterion, the discrete
exchange plan and random plans, each calibrated over the same T simulated machines (TSVD with
GCV, and LS), for both models under 5- and 6-DOF measurement.

    python docs/examples/design_validation.py [--trials 50] [--poses 20] [--cases 3prs:5,...]
        [--out docs/design_validation.json] [--merge]

Prints a Markdown table per case and writes every figure to the JSON file and the tables to
the Markdown file beside it (the same name, ``.md``). With ``--merge``, the cases already in
the JSON file that this run does not redo are kept (so that cases can be run separately, with
their own ``--poses``). Which index predicts
the accuracy after calibration: Spearman's rank correlation, over the plans of one case, between
the index (signed so that higher is better) and minus the median max position error.
"""

import argparse
import json
import os
import sys
import time

import jax
import numpy as np

import jaxcal
from jaxcal import design

INDEX_NAMES = ("o1", "o2", "o3", "o4", "o5", "d", "a", "error")
RANDOM_MULTIPLES = (1, 1.5, 2, 3, 4)


def _spearman(x, y):
    rank = lambda v: np.argsort(np.argsort(v)).astype(float)
    rx, ry = rank(np.asarray(x)), rank(np.asarray(y))
    return float(np.corrcoef(rx, ry)[0, 1])


def _indices_row(problem, tasks):
    indices = design.plan_indices(problem, tasks)
    return {name: float(indices.value(name)) for name in INDEX_NAMES}


def case(model, dof, n_poses, trials, steps, starts, seed):
    robot = jaxcal.get_model(model)
    problem = design.design_problem(robot, dof=dof)
    n_poses = max(n_poses, problem.minimum_poses)
    key = jax.random.PRNGKey(seed)
    optimisation_key, machines_key, poses_key = jax.random.split(key, 3)
    plans, timings = {}, {}
    for criterion in INDEX_NAMES:
        start = time.perf_counter()
        result = design.optimise_plan(problem, n_poses, criterion, steps, starts, optimisation_key)
        timings[criterion] = time.perf_counter() - start
        plans[f"optimised_{criterion}"] = result.tasks
        # Each criterion's optimiser is a program of its own, used once: dropped, so that the
        # process does not run out of memory mappings (XLA's "LLVM compilation error: Cannot
        # allocate memory", which ended a first run of the tracker's cases).
        jax.clear_caches()
    plans["exchange_d"] = design.exchange_plan(problem, n_poses, "d").tasks
    rows = {}
    for name, tasks in plans.items():
        run = design.validate_plan(problem, tasks, machines_key, trials)
        rows[name] = {"poses": n_poses, "indices": _indices_row(problem, tasks),
                      **{m: design.error_distribution(run, m).as_dict() for m in ("before", "ls", "tsvd")}}
        print(f"  {model} {dof}-DOF {name}: done", file=sys.stderr, flush=True)
    sizes = sorted({int(round(m * n_poses)) for m in RANDOM_MULTIPLES})
    for size in sizes:
        random = design.random_plans(robot, jax.random.fold_in(poses_key, size), trials, size)
        run = design.validate_plan(problem, random, machines_key)
        # The indices of a random plan: their median over the T plans.
        per_plan = [_indices_row(problem, t) for t in random[: min(trials, 20)]]
        rows[f"random_{size}"] = {"poses": size,
                                  "indices": {k: float(np.median([r[k] for r in per_plan])) for k in INDEX_NAMES},
                                  **{m: design.error_distribution(run, m).as_dict() for m in ("before", "ls", "tsvd")}}
        print(f"  {model} {dof}-DOF random {size}: done", file=sys.stderr, flush=True)
        jax.clear_caches()  # each size compiled its own pipeline
    same_size = [k for k, r in rows.items() if r["poses"] == n_poses]
    prediction = {}
    for method in ("ls", "tsvd"):
        error = [rows[k][method]["median_position_m"] for k in same_size]
        prediction[method] = {
            name: _spearman([(1 if design.CRITERIA[name].higher_is_better else -1) * rows[k]["indices"][name]
                             for k in same_size], [-e for e in error])
            for name in INDEX_NAMES
        }
    match = {}
    for method in ("ls", "tsvd"):
        medians = [rows[f"random_{s}"][method]["median_position_m"] for s in sizes]
        best = min(rows[k][method]["median_position_m"] for k in plans)
        match[method] = {"best_plan_median_position_m": best,
                         "random_poses_to_match": design.poses_to_match(sizes, medians, best)}
    return {"model": model, "dof": dof, "poses": n_poses, "trials": trials, "identified": problem.n_identified,
            "steps": steps, "starts": starts, "optimisation_seconds": timings, "plans": rows,
            "rank_correlation_with_accuracy": prediction, "random_poses_to_match": match}


def markdown(result) -> str:
    lines = [f"### {result['model']}, {result['dof']}-DOF, N = {result['poses']} "
             f"({result['identified']} identified parameters), T = {result['trials']}", "",
             "| plan | N | predicted max position (um) | LS median / p90 position (um) | LS median / p90 tilt (urad) "
             "| TSVD median / p90 position (um) | TSVD median / p90 tilt (urad) |",
             "|---|---|---|---|---|---|---|"]
    for name, row in result["plans"].items():
        ls, tsvd = row["ls"], row["tsvd"]
        lines.append(
            f"| {name} | {row['poses']} | {row['indices']['error'] * 1e6:.2f} | "
            f"{ls['median_position_m'] * 1e6:.2f} / {ls['p90_position_m'] * 1e6:.2f} | "
            f"{ls['median_tilt_rad'] * 1e6:.1f} / {ls['p90_tilt_rad'] * 1e6:.1f} | "
            f"{tsvd['median_position_m'] * 1e6:.2f} / {tsvd['p90_position_m'] * 1e6:.2f} | "
            f"{tsvd['median_tilt_rad'] * 1e6:.1f} / {tsvd['p90_tilt_rad'] * 1e6:.1f} |"
        )
    lines += ["", "Spearman rank correlation (plans of N poses) of each index with the accuracy (median max position):", ""]
    for method, table in result["rank_correlation_with_accuracy"].items():
        lines.append(f"- {method}: " + ", ".join(f"{k} {v:+.2f}" for k, v in table.items()))
    for method, m in result["random_poses_to_match"].items():
        lines.append(f"- random poses to match the best plan's median ({m['best_plan_median_position_m'] * 1e6:.2f} um, "
                     f"{method}): {m['random_poses_to_match']:.1f}")
    return "\n".join(lines) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser()
    parser.add_argument("--trials", type=int, default=50)
    parser.add_argument("--poses", type=int, default=20)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--starts", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cases", default="3prs:5,3prs:6,ru-pus-prs:5,ru-pus-prs:6")
    parser.add_argument("--out", default="docs/design_validation.json")
    parser.add_argument("--merge", action="store_true", help="keep the other cases already in --out")
    args = parser.parse_args(argv)
    jaxcal.internal.limit_threads()  # jaxlib 0.10's deadlock; a no-op elsewhere
    jaxcal.configure()
    results = []
    if args.merge and os.path.exists(args.out):
        with open(args.out, encoding="utf-8") as handle:
            results = json.load(handle)
    for item in args.cases.split(","):
        model, dof = item.split(":")
        start = time.perf_counter()
        result = case(model, int(dof), args.poses, args.trials, args.steps, args.starts, args.seed)
        result["seconds"] = time.perf_counter() - start
        same = [i for i, r in enumerate(results) if (r["model"], r["dof"]) == (model, int(dof))]
        if same:
            results[same[0]] = result
        else:
            results.append(result)
        print(markdown(result), flush=True)
        with open(args.out, "w", encoding="utf-8") as handle:
            json.dump(results, handle, indent=1, default=float)
        with open(os.path.splitext(args.out)[0] + ".md", "w", encoding="utf-8") as handle:
            handle.write("\n".join(markdown(r) for r in results))


if __name__ == "__main__":
    main()
