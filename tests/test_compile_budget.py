"""Compile budgets: how many XLA programs the canonical flows build, against stated budgets.

Every distinct (function, static options, shapes, dtypes, weak types) is a program that JAX
traces, lowers and compiles (or loads from the persistent cache): seconds each on a 2-core
machine. These tests count them (JAX's ``Compiling ...`` log record, written for every program
whether it is compiled or loaded) from a cleared in-memory cache, so that a change that adds
programs to a flow fails here rather than in a user's wait. The budgets are the counts measured
when they were set plus a little room; lower them when a flow gets cheaper.
"""

import contextlib
import io
import logging

import jax
import pytest

from conftest import run_cli

_COMPILER_LOGGER = logging.getLogger("jax._src.interpreters.pxla")


class _Programs(logging.Handler):
    def __init__(self):
        super().__init__(level=logging.DEBUG)
        self.names = []

    def emit(self, record):
        message = record.getMessage()
        # ``jit(stored_NAME)`` is NAME lowered for the program store (jaxcal/_programs.py),
        # which then compiles as ``jit(NAME)``: one program, not two.
        if message.startswith("Compiling ") and not message.startswith("Compiling jit(stored_"):
            self.names.append(message.split(" ")[1])


@contextlib.contextmanager
def programs_built():
    """The names of the programs built inside the block (a list, filled as they are)."""
    handler = _Programs()
    level = _COMPILER_LOGGER.level
    _COMPILER_LOGGER.addHandler(handler)
    _COMPILER_LOGGER.setLevel(logging.DEBUG)
    try:
        yield handler.names
    finally:
        _COMPILER_LOGGER.removeHandler(handler)
        _COMPILER_LOGGER.setLevel(level)


#: Programs of one ``jaxcal calibrate`` of a 6-DOF file by TSVD and GCV, from a cleared cache
#: (measured: 10 on the 3-PRS and the hexapod, 12 on the tracker with its two stages, and in a
#: fresh process one more, the compiler options' one-line check). One of them is the Jacobian,
#: the only large one; the others are small (the start's scaling, the identification's start,
#: update and end, the rank, the rule's curves).
CALIBRATE_BUDGET = {"3prs": 11, "hexapod": 11, "ru-pus-prs": 13}

#: The one program that holds the identification Jacobian (forward kinematics, its implicit
#: derivative): compiled once per calibration, for its start, every update and both stages.
JACOBIAN_PROGRAM = "jit(_weighted_rows)"


SEEDS = {40: 1, 47: 2}


@pytest.fixture(scope="module")
def measurement_files(tmp_path_factory):
    """Two 6-DOF files per model, of 40 and 47 rows (one pose bucket, 48), from seeds whose
    calibration converges (seed 40 on the 3-PRS ends at max_iterations: k = 32 by GCV, between
    nearly equal singular values)."""
    folder = tmp_path_factory.mktemp("budget")
    files = {}
    for model in CALIBRATE_BUDGET:
        for poses in (40, 47):
            out = folder / f"{model}-{poses}.csv"
            code = _quiet(run_cli_plain, "simulate", "--model", model, "--dof", "6", "--poses", poses, "--seed", SEEDS[poses],
                          "--out", out, "--truth", folder / f"{model}-{poses}-truth.json")
            assert code == 0
            files[model, poses] = out
    return folder, files


def run_cli_plain(*argv):
    from jaxcal.cli import main

    return main([str(a) for a in argv])


def _quiet(fn, *argv):
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        return fn(*argv)


@pytest.mark.parametrize("model", list(CALIBRATE_BUDGET))
def test_a_calibration_builds_few_programs_and_a_file_in_the_same_bucket_none(model, measurement_files, capsys):
    folder, files = measurement_files
    jax.clear_caches()
    with programs_built() as first:
        code, _, _ = run_cli(capsys, "calibrate", files[model, 40], "--model", model, "--out", folder / f"{model}-40.json")
    assert code == 0
    assert 0 < len(first) <= CALIBRATE_BUDGET[model], first
    assert first.count(JACOBIAN_PROGRAM) == 1, first
    # Programs run op by op would show up as one primitive each (jit(multiply), jit(stage), ...).
    assert not [name for name in first if name in ("jit(multiply)", "jit(add)", "jit(stage)", "jit(concatenate)")], first
    with programs_built() as second:
        code, _, _ = run_cli(capsys, "calibrate", files[model, 47], "--model", model, "--out", folder / f"{model}-47.json")
    assert code == 0
    assert second == [], second


def test_every_method_shares_the_identification_program(measurement_files, capsys):
    # LS, RE and TSVD run one identification loop program (the method is data): after a TSVD
    # calibration, RE adds only its own rule curves, LS nothing at all.
    folder, files = measurement_files
    jax.clear_caches()
    path = files["3prs", 40]
    code, _, _ = run_cli(capsys, "calibrate", path, "--model", "3prs", "--method", "tsvd", "--out", folder / "tsvd.json")
    assert code == 0
    with programs_built() as ridge:
        code, _, _ = run_cli(capsys, "calibrate", path, "--model", "3prs", "--method", "re", "--out", folder / "re.json")
    assert code == 0
    assert ridge == ["jit(rule_curves)"], ridge
    with programs_built() as least_squares:
        code, _, _ = run_cli(capsys, "calibrate", path, "--model", "3prs", "--method", "ls", "--out", folder / "ls.json")
    assert code == 0
    assert least_squares == [], least_squares


#: Programs of the other commands on the 3-PRS, from a cleared cache (measured when set:
#: simulate 7, evaluate 3, compensate 4, export 4, design poses 7 (the exchange plan) and 8 with
#: gradient steps).
COMMAND_BUDGET = {"simulate": 8, "evaluate": 4, "compensate": 5, "export": 5, "design poses": 8,
                  "design poses --steps": 9}


def test_the_other_commands_build_few_programs(measurement_files, capsys):
    folder, files = measurement_files
    jax.clear_caches()
    truth = folder / "3prs-40-truth.json"
    calibrated = folder / "3prs-40.json"
    if not calibrated.exists():
        code, _, _ = run_cli(capsys, "calibrate", files["3prs", 40], "--model", "3prs", "--out", calibrated)
        assert code == 0
    targets = folder / "targets.csv"
    targets.write_text("z[m],alpha[rad],beta[rad]\n-0.33,0.01,0.02\n-0.32,-0.05,0.1\n-0.35,0.2,-0.1\n")
    flows = {
        "simulate": ["simulate", "--model", "3prs", "--dof", "5", "--poses", 30, "--seed", 3,
                     "--out", folder / "s.csv", "--truth", folder / "s.json"],
        "evaluate": ["evaluate", "--model", "3prs", "--params", calibrated, "--truth", truth],
        "compensate": ["compensate", "--model", "3prs", "--params", calibrated, "--targets", targets,
                       "--out", folder / "commands.csv"],
        "export": ["export", "--model", "3prs", "--params", calibrated, "--grid", 4, "--out", folder / "table.csv"],
        "design poses": ["design", "poses", "--model", "3prs", "--dof", "6", "--poses", 11, "--starts", 2,
                         "--out", folder / "plan.csv"],
        "design poses --steps": ["design", "poses", "--model", "3prs", "--dof", "6", "--poses", 12, "--steps", 3,
                                 "--starts", 2, "--out", folder / "plan-steps.csv"],
    }
    counts = {}
    for name, argv in flows.items():
        with programs_built() as built:
            code, _, err = run_cli(capsys, *argv)
        assert code == 0, (name, err)
        counts[name] = list(built)
    over = {name: names for name, names in counts.items() if not 0 < len(names) <= COMMAND_BUDGET[name]}
    assert not over, over
    # Nothing op by op: every program is a function of jaxcal's, not a single primitive.
    primitives = {name: [n for n in names if n in ("jit(multiply)", "jit(add)", "jit(stage)", "jit(concatenate)",
                                                   "jit(reshape)", "jit(broadcast_in_dim)")]
                  for name, names in counts.items()}
    assert not any(primitives.values()), primitives
