"""A laser-tracker campaign, end to end through the CLI (issue 16, item 6), over T realisations.

Each realisation: ``jaxcal simulate`` a 3-PRS measured in a tracker's own frame (turned and
shifted: 1.8, -0.9, 0.4 m; 0.05, -0.08, 0.7 rad), at a reflector 5.4 mm from where the model
expects it (header ``measurement_point_m: unknown``), with two 1 mm blunders, and its clean
twin (same machine, commands and noise, in the base frame at the true point, no blunders);
``jaxcal calibrate`` both (TSVD with GCV; the campaign with ``--robust huber``, and once
without); ``jaxcal evaluate --align`` against the truth.

    python docs/examples/instrument_frame_campaign.py [--trials 10] [--poses 60] [--dof 6]

Prints a Markdown table of the max position error after calibration (um) per realisation and
their medians. The campaign's result is judged after the best rigid alignment (``after_aligned``):
instrument-frame data fix the base frame only through the datum (see jaxcal/_identification/frames.py); the
clean twin's is its error in the base frame (``after``), as the clean base-frame calibration
gives it, with its aligned value beside it.
"""

import argparse
import contextlib
import io
import json
import os
import statistics
import sys
import tempfile

from jaxcal.cli import main


def _run(*argv):
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        code = main([str(a) for a in argv])
    return code, out.getvalue()


def _evaluated(folder, result):
    code, out = _run("evaluate", "--model", "3prs", "--params", result, "--truth", os.path.join(folder, "truth.json"),
                     "--align", "--json")
    if code != 0:
        return None
    payload = json.loads(out)
    return payload["after"]["max_position_error_m"] * 1e6, payload["after_aligned"]["max_position_error_m"] * 1e6


def realisation(seed: int, poses: int, dof: int, folder: str) -> dict:
    path = lambda name: os.path.join(folder, name)  # noqa: E731
    code, _ = _run("simulate", "--model", "3prs", "--dof", dof, "--poses", poses, "--seed", seed, "--frame", "instrument",
                   "--target-offset", "0.003,-0.002,0.004", "--blunders", "2", "--out", path("meas.csv"),
                   "--truth", path("truth.json"), "--clean-out", path("clean.csv"), "--force")
    assert code == 0, "simulate failed"
    row = {"seed": seed}
    for name, measurements, options in (
        ("clean", "clean.csv", ()),
        ("robust", "meas.csv", ("--robust", "huber")),
        ("plain", "meas.csv", ()),
    ):
        code, _ = _run("calibrate", path(measurements), "--model", "3prs", *options, "--out", path(f"{name}.json"), "--force")
        row[name] = _evaluated(folder, path(f"{name}.json")) if code == 0 else None
    return row


def _cell(value, which):
    return "failed" if value is None else f"{value[which]:.2f}"


def main_(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--poses", type=int, default=60)
    parser.add_argument("--dof", type=int, choices=(6, 5), default=6)
    args = parser.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for seed in range(args.trials):
            rows.append(realisation(seed, args.poses, args.dof, folder))
            print(f"seed {seed} done", file=sys.stderr, flush=True)
    print(f"3-PRS, {args.dof}-DOF, {args.poses} poses, TSVD (GCV); max position error after calibration, um\n")
    print("| seed | clean twin, base frame | clean twin, aligned | campaign robust, aligned | campaign robust, base frame "
          "| campaign plain, aligned | within 20 % |")
    print("|---|---|---|---|---|---|---|")
    within = 0
    for row in rows:
        ok = row["robust"] is not None and row["clean"] is not None and row["robust"][1] <= 1.2 * row["clean"][0]
        within += ok
        print(f"| {row['seed']} | {_cell(row['clean'], 0)} | {_cell(row['clean'], 1)} | {_cell(row['robust'], 1)} | "
              f"{_cell(row['robust'], 0)} | {_cell(row['plain'], 1)} | {'yes' if ok else 'no'} |")

    def median(name, which):
        values = [r[name][which] for r in rows if r[name] is not None]
        failed = len(rows) - len(values)
        return (f"{statistics.median(values):.2f}" if values else "-") + (f" ({failed} failed)" if failed else "")

    print(f"| median | {median('clean', 0)} | {median('clean', 1)} | {median('robust', 1)} | {median('robust', 0)} | "
          f"{median('plain', 1)} | {within} of {len(rows)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main_())
