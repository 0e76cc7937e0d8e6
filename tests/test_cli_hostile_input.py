"""Issue 11: every hostile input answered cleanly: the documented exit status, a one-line
message, no traceback, nothing written and nothing changed, checks before computing."""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time

import pytest
from conftest import run_cli as run

import jaxcal
import jaxcal.cli
import jaxcal.study

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A 6-DOF measurement file of the 3-PRS, its truth, a targets file the nominal machine
    reaches, and a directory of their own (nothing else is written there)."""
    directory = tmp_path_factory.mktemp("inputs")
    meas, truth = directory / "meas.csv", directory / "truth.json"
    assert jaxcal.cli.main(["simulate", "--model", "3prs", "--dof", "6", "--poses", "40", "--seed", "1",
                            "--out", str(meas), "--truth", str(truth)]) == 0
    targets = directory / "targets.csv"
    targets.write_text("z[mm],alpha[deg],beta[deg]\n-230,0,0\n-240,5,-5\n")
    return {"meas": meas, "truth": truth, "targets": targets}


def _tree(directory):
    return sorted(str(p.relative_to(directory)) for p in directory.rglob("*"))


def _clean_failure(code, out, err, status, message):
    assert code == status, err
    assert message in err, err
    assert "Traceback" not in err and "Warning" not in err
    assert len(err.strip().splitlines()) == 1, err


def _with_truth(files, tmp_path, name, value, raw=None):
    payload = json.loads(files["truth"].read_text())
    payload["parameters"]["actuator_offset[0]"] = value
    path = tmp_path / name
    path.write_text(raw(json.dumps(payload)) if raw else json.dumps(payload))
    return path


# 1. One exit-code contract.


def test_the_exit_codes_are_documented_in_one_place_and_match_the_cli():
    # The contract's table is on the site's command-line page, docs/cli.md, and nowhere else.
    with open(os.path.join(ROOT, "docs", "cli.md")) as handle:
        page = handle.read()
    assert re.findall(r"^#+ Exit status$", page, re.MULTILINE) == ["## Exit status"] and "Exit status:" not in page
    section = page.split("\n## Exit status\n", 1)[1].split("\n#", 1)[0]
    documented = {int(m) for m in re.findall(r"^\| (\d+) \|", section, re.MULTILINE)}
    cli = jaxcal.cli
    assert documented == {cli.EXIT_OK, cli.EXIT_FAILED, cli.EXIT_BAD_INPUT, cli.EXIT_INTERRUPTED,
                          cli.EXIT_BROKEN_PIPE, cli.EXIT_INTERNAL} == {0, 1, 2, 130, 141, 70}
    with open(os.path.join(ROOT, "README.md")) as handle:
        assert not re.search(r"^\| (0|1|2|70|130|141) \|", handle.read(), re.MULTILINE)
    for code in documented:
        assert f"- {code}:" in cli.__doc__


def test_an_internal_error_shows_its_traceback_and_asks_to_report_it(capsys, monkeypatch):
    def broken(args):
        raise ZeroDivisionError("a bug")

    monkeypatch.setitem(jaxcal.cli._COMMANDS, "models", broken)
    code, _, err = run(capsys, "models")
    assert code == 70
    assert "Traceback" in err and "ZeroDivisionError: a bug" in err
    assert err.strip().splitlines()[-1] == (
        "jaxcal models: internal error (a bug in jaxcal); please report it with the command line "
        "and the traceback above")


def test_ctrl_c_exits_130_with_one_line_and_no_output(capsys, monkeypatch, files, tmp_path):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(jaxcal, "calibrate", interrupted)
    out = tmp_path / "result.json"
    code, stdout, err = run(capsys, "calibrate", files["meas"], "--model", "3prs", "--out", out)
    assert (code, stdout, err) == (130, "", "jaxcal calibrate: interrupted; nothing was written\n")
    assert _tree(tmp_path) == []


def test_ctrl_c_while_jaxcal_imports_is_one_line_and_130(capsys, monkeypatch):
    # The command's first seconds import JAX, before jaxcal.cli can handle anything: the
    # installed command's entry point lies outside the package, around that import.
    import builtins
    import importlib.metadata

    import jaxcal_command

    (entry,) = importlib.metadata.entry_points(group="console_scripts", name="jaxcal")
    assert entry.value == "jaxcal_command:command"
    real_import = builtins.__import__

    def interrupted(name, *args, **kwargs):
        if name == "jaxcal.cli":
            raise KeyboardInterrupt
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", interrupted)
    assert jaxcal_command.main(["models"]) == jaxcal.cli.EXIT_INTERRUPTED == 130
    out, err = capsys.readouterr()
    assert out == "" and err == "jaxcal: interrupted; nothing was written\n"


def test_a_real_sigint_while_jax_imports():
    # 0.3 s into the process: JAX takes over a second to import. A KeyboardInterrupt there
    # could be swallowed by JAX's garbage-collection callback, and the command would succeed.
    # The installed command's two lines, with SIGINT as a terminal's process gets it (a test
    # runner started in the background ignores it).
    script = ("import signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); "
              "sys.argv[1:] = ['models']; from jaxcal_command import command; sys.exit(command())")
    process = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(0.3)
    process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=60)
    assert (process.returncode, out, err) == (130, "", "jaxcal: interrupted; nothing was written\n")


def test_ctrl_c_while_a_file_is_written_leaves_no_partial_file(capsys, monkeypatch, files, tmp_path):
    def interrupted(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(jaxcal.io.files.os, "replace", interrupted)
    out = tmp_path / "commands.csv"
    code, _, err = run(capsys, "compensate", "--model", "3prs", "--params", files["truth"],
                       "--targets", files["targets"], "--out", out)
    assert code == 130 and err == "jaxcal compensate: interrupted; nothing was written\n"
    assert _tree(tmp_path) == []  # neither commands.csv nor its temporary file


def test_a_real_sigint_during_the_computation(files, tmp_path):
    """SIGINT, as Ctrl-C sends it, to a process computing: JAX's garbage-collection callback
    swallowed the KeyboardInterrupt (the run went on and wrote its file, exit 0), and an
    interrupted compilation crashed the interpreter at exit (SIGSEGV)."""
    out = tmp_path / "result.json"
    # SIGINT as a terminal's process gets it (a test runner started in the background ignores it).
    script = ("import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
              "from jaxcal.cli import main; print('ready', flush=True); sys.exit(main(sys.argv[1:]))")
    # Without the caches, so that the signal comes during the computation: from warm caches
    # (compiled programs and traced ones) the whole calibration takes under a second.
    process = subprocess.Popen(
        [sys.executable, "-c", script, "calibrate", str(files["meas"]), "--model", "3prs", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path,
        env=dict(os.environ, JAXCAL_CACHE_DIR="off"),
    )
    assert process.stdout.readline() == "ready\n"
    time.sleep(1.0)  # into the computation (compiling takes several seconds)
    process.send_signal(signal.SIGINT)
    stdout, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr
    assert stdout == "" and stderr == "jaxcal calibrate: interrupted; nothing was written\n"
    assert _tree(tmp_path) == []


def test_a_closed_stdout_ends_the_command_quietly():
    process = subprocess.Popen([sys.executable, "-m", "jaxcal", "params", "--model", "hexapod"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    process.stdout.close()  # as `| head` does once it has read enough
    stderr = process.stderr.read()
    assert process.wait(timeout=120) == 141 and stderr == b""


def test_evaluate_with_unreachable_targets_fails_with_the_count_and_no_numbers(capsys, files, tmp_path):
    broken = _with_truth(files, tmp_path, "broken.json", 1e10)
    code, out, err = run(capsys, "evaluate", "--model", "3prs", "--params", broken, "--truth", files["truth"],
                         "--points-per-axis", 2)
    _clean_failure(code, out, err, 1, "8 of 8 targets not reached after calibration")
    assert "after  8 of 8 targets not reached: no statistics" in out
    assert "nan" not in out.lower()
    code, out, err = run(capsys, "evaluate", "--model", "3prs", "--params", files["truth"], "--truth", broken,
                         "--points-per-axis", 2, "--json")
    _clean_failure(code, out, err, 1, "8 of 8 targets not reached before calibration")
    payload = json.loads(out, parse_constant=lambda token: pytest.fail(f"{token} in strict JSON"))
    assert payload["before"]["failed_targets"] == 8 and payload["before"]["max_position_error_m"] is None
    assert "before.max_position_error_m" in payload["non_finite_values"]


def test_compensate_with_no_reachable_target_fails_and_writes_nothing(capsys, files, tmp_path):
    far = tmp_path / "far.csv"
    far.write_text("z[mm],alpha[deg],beta[deg]\n2500,0,0\n2600,1,1\n")
    out = tmp_path / "commands.csv"
    code, stdout, err = run(capsys, "compensate", "--model", "3prs", "--params", files["truth"],
                            "--targets", far, "--out", out)
    _clean_failure(code, stdout, err, 1, "none of the 2 targets")
    assert stdout == "" and not out.exists()


# 2. Every output path checked before any computation.


def _simulate_out(files, out, tmp):
    return ["simulate", "--model", "3prs", "--poses", "5", "--out", out, "--truth", tmp / "t.json"]


def _simulate_truth(files, out, tmp):
    return ["simulate", "--model", "3prs", "--poses", "5", "--out", tmp / "m.csv", "--truth", out]


def _calibrate(files, out, tmp):
    return ["calibrate", files["meas"], "--model", "3prs", "--out", out]


def _compensate(files, out, tmp):
    return ["compensate", "--model", "3prs", "--params", files["truth"], "--targets", files["targets"], "--out", out]


def _reproduce(files, out, tmp):
    return ["reproduce", "--quick", "--out", out]


COMMANDS = {"simulate --out": _simulate_out, "simulate --truth": _simulate_truth, "calibrate": _calibrate,
            "compensate": _compensate, "reproduce": _reproduce}
# (where the output goes, extra arguments, message); reproduce writes a directory.
FILE_CASES = {
    "missing directory": ("nodir/out", [], "no directory"),
    "unwritable directory": ("readonly/out", [], "is not writable"),
    "a directory with --force": ("adir", ["--force"], "it is a directory"),
    "an existing file": ("afile", [], "exists; pass --force"),
}
DIRECTORY_CASES = {
    "missing directory": ("nodir/out", [], "no directory"),
    "unwritable directory": ("readonly/out", [], "is not writable"),
    "a file": ("afile", [], "it is a file"),
    "a non-empty directory": ("adir", [], "adir is not empty; pass --force"),
}


@pytest.fixture
def no_computation(monkeypatch):
    """Any computation fails the test: the checks must come first."""
    for name in ("simulate_measurements", "calibrate", "inverse_kinematics"):
        monkeypatch.setattr(jaxcal, name, lambda *a, **k: pytest.fail("computed before checking the output"))
    monkeypatch.setattr(jaxcal.io, "read_measurements", lambda *a, **k: pytest.fail("read before checking the output"))
    monkeypatch.setattr(jaxcal.study, "reproduce", lambda *a, **k: pytest.fail("computed before checking"))


@pytest.mark.parametrize("command, case", [(c, case) for c in sorted(COMMANDS)
                                           for case in sorted(DIRECTORY_CASES if c == "reproduce" else FILE_CASES)])
def test_every_output_path_is_checked_before_computing(capsys, monkeypatch, no_computation, files, tmp_path,
                                                       command, case):
    where, extra, message = (DIRECTORY_CASES if command == "reproduce" else FILE_CASES)[case]
    (tmp_path / "adir").mkdir()
    (tmp_path / "adir" / "old.csv").write_text("an earlier run")
    (tmp_path / "afile").write_text("keep me")
    (tmp_path / "readonly").mkdir()
    real_access = os.access
    readonly = str(tmp_path / "readonly")
    # Tests may run as root, who may write anywhere: the directory says it is read-only.
    monkeypatch.setattr(os, "access", lambda p, mode: False if os.path.abspath(p) == readonly else real_access(p, mode))
    before = {p: (tmp_path / p).read_bytes() for p in _tree(tmp_path) if (tmp_path / p).is_file()}
    code, out, err = run(capsys, *COMMANDS[command](files, tmp_path / where, tmp_path), *extra)
    _clean_failure(code, out, err, 2, message)
    assert out == ""
    assert {p: (tmp_path / p).read_bytes() for p in _tree(tmp_path) if (tmp_path / p).is_file()} == before
    assert _tree(tmp_path) == ["adir", "adir/old.csv", "afile", "readonly"]


def _inputs_as_outputs(files, tmp_path):
    """(argv, the input file it names as output) for every command with an input and an output."""
    plan = tmp_path / "plan.csv"
    plan.write_text("z[m],alpha[rad],beta[rad]\n-0.23,0,0\n")
    model = tmp_path / "my_model.py"
    model.write_text("raise SystemExit('imported: the refusal must come first')\n")
    link = tmp_path / "link.csv"
    link.symlink_to(files["meas"])
    meas, truth, targets = files["meas"], files["truth"], files["targets"]
    return [
        (["calibrate", meas, "--model", "3prs", "--out", meas], meas),
        (["calibrate", meas, "--model", "3prs", "--out", link], meas),  # the same file through a link
        (["compensate", "--model", "3prs", "--params", truth, "--targets", targets, "--out", targets], targets),
        (["compensate", "--model", "3prs", "--params", truth, "--targets", targets, "--out", truth], truth),
        (["export", "--model", "3prs", "--params", truth, "--grid", "3", "--out", truth], truth),
        (["simulate", "--model", "3prs", "--plan", plan, "--out", plan, "--truth", tmp_path / "t.json"], plan),
        (["calibrate", meas, "--model", f"{model}:Robot", "--out", model], model),
        (["design", "next", meas, "--model", "3prs", "--poses", "2", "--out", meas], meas),
    ]


def test_no_command_writes_over_one_of_its_inputs(capsys, monkeypatch, no_computation, files, tmp_path):
    for argv, given in _inputs_as_outputs(files, tmp_path):
        before = {p: p.read_bytes() for p in (files["meas"], files["truth"], files["targets"], given)}
        code, out, err = run(capsys, *argv, "--force")
        _clean_failure(code, out, err, 2, "it is the input given as")
        assert os.fspath(given) in err, err
        assert {p: p.read_bytes() for p in before} == before, argv


@pytest.mark.parametrize("option, value, message", [
    ("--position-std", "-1e-6", "--position-std must be a positive number (m), got -1e-06"),
    ("--position-std", "0", "--position-std must be a positive number (m), got 0.0"),
    ("--orientation-std", "-2.5E-5", "--orientation-std must be a positive number (rad), got -2.5e-05"),
    ("--length-error", "-1e-4", "--length-error must be >= 0 (m), got -0.0001"),
])
def test_noise_and_error_sizes_are_read_as_numbers_and_refused_by_option(capsys, no_computation, tmp_path, option,
                                                                          value, message):
    # A negative number in scientific notation is a number, not an option (argparse alone
    # says "expected one argument").
    code, out, err = run(capsys, "simulate", "--model", "3prs", option, value, "--out", tmp_path / "m.csv",
                         "--truth", tmp_path / "t.json")
    _clean_failure(code, out, err, 2, message)
    assert list(tmp_path.iterdir()) == []


def test_calibrate_refuses_a_zero_noise_std_by_its_option(capsys, no_computation, files, tmp_path):
    code, out, err = run(capsys, "calibrate", files["meas"], "--model", "3prs", "--position-std", "0",
                         "--out", tmp_path / "r.json")
    _clean_failure(code, out, err, 2, "--position-std must be a positive number (m), got 0.0")


@pytest.mark.parametrize("options, message", [
    (["--method", "tsvd", "--param", "25", "--rule", "lcurve"], "--rule chooses --param auto; with --param 25"),
    (["--robust-scale", "stated"], "--robust-scale sets the scale of a robust loss: give --robust too"),
    (["--method", "ls", "--param", "3"], "--param does not apply to --method ls"),
])
def test_an_option_that_would_mean_nothing_is_refused(capsys, no_computation, files, tmp_path, options, message):
    code, out, err = run(capsys, "calibrate", files["meas"], "--model", "3prs", *options, "--out", tmp_path / "r.json")
    _clean_failure(code, out, err, 2, message)
    assert list(tmp_path.iterdir()) == []


def _fake_study(written):
    def fake(directory, settings, progress):
        for name, text in written.items():
            with open(os.path.join(directory, name), "w") as handle:
                handle.write(text)
        return jaxcal.study.Reproduction([], [], {}, 0.0, {"fake": True})

    return fake


def test_reproduce_with_force_replaces_the_earlier_run_as_a_whole(capsys, monkeypatch, tmp_path):
    run_dir = tmp_path / "reproduction"
    run_dir.mkdir()
    (run_dir / "report.md").write_text("the earlier report")
    (run_dir / "monte_carlo.csv").write_text("of another run")
    monkeypatch.setattr(jaxcal.study, "reproduce", _fake_study({"report.md": "the new report"}))
    code, _, err = run(capsys, "reproduce", "--quick", "--out", run_dir)
    _clean_failure(code, "", err, 2, "is not empty; pass --force")
    assert sorted(os.listdir(run_dir)) == ["monte_carlo.csv", "report.md"]
    code, _, err = run(capsys, "reproduce", "--quick", "--out", run_dir, "--force")
    assert code == 0, err
    assert os.listdir(run_dir) == ["report.md"] and (run_dir / "report.md").read_text() == "the new report"
    assert os.listdir(tmp_path) == ["reproduction"]  # no staging directory left beside it


def test_an_interrupted_reproduce_leaves_the_earlier_run_and_nothing_else(capsys, monkeypatch, tmp_path):
    run_dir = tmp_path / "reproduction"
    run_dir.mkdir()
    (run_dir / "report.md").write_text("the earlier report")

    def interrupted(directory, settings, progress):
        with open(os.path.join(directory, "table7_output_errors.csv"), "w") as handle:
            handle.write("half a run")
        raise KeyboardInterrupt

    monkeypatch.setattr(jaxcal.study, "reproduce", interrupted)
    code, out, err = run(capsys, "reproduce", "--quick", "--out", run_dir, "--force")
    assert (code, out, err) == (130, "", "jaxcal reproduce: interrupted; nothing was written\n")
    assert os.listdir(tmp_path) == ["reproduction"] and os.listdir(run_dir) == ["report.md"]
    assert (run_dir / "report.md").read_text() == "the earlier report"


# 3. Encodings.


def test_a_byte_order_mark_is_accepted(capsys, files, tmp_path):
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + files["meas"].read_bytes())
    plain = jaxcal.io.read_measurements(str(files["meas"]), jaxcal.ThreePRS())
    marked = jaxcal.io.read_measurements(str(bom), jaxcal.ThreePRS())
    assert (marked.data.measured == plain.data.measured).all() and marked.metadata == plain.metadata
    code, _, err = run(capsys, "calibrate", bom, "--model", "3prs", "--out", tmp_path / "result.json")
    assert code == 0, err


@pytest.mark.parametrize(
    "name, content, message",
    [
        ("latin-1 comment", lambda t: ("# operator: M\u00fcller\n" + t).encode("latin-1"),
         "line 1 is not UTF-8 (byte 0xfc); save the file as UTF-8"),
        ("latin-1 late", lambda t: (t + "# checked by J\u00fcrgen\n").encode("latin-1"), "is not UTF-8 (byte 0xfc)"),
        ("utf-16", lambda t: t.encode("utf-16"), "the file is UTF-16"),
        ("binary", lambda t: bytes(range(256)) * 4, "is not UTF-8"),
        ("NUL bytes", lambda t: t.replace("\n0.", "\n\x000.", 1).encode(), "holds a NUL byte"),
    ],
)
def test_files_not_in_utf8_are_refused_naming_the_encoding_and_line(capsys, files, tmp_path, name, content, message):
    path = tmp_path / "meas.csv"
    path.write_bytes(content(files["meas"].read_text()))
    before = path.read_bytes()
    code, out, err = run(capsys, "calibrate", path, "--model", "3prs", "--out", tmp_path / "result.json")
    _clean_failure(code, out, err, 2, message)
    assert path.read_bytes() == before and _tree(tmp_path) == ["meas.csv"]


def test_a_parameter_file_not_in_utf8_is_refused(capsys, files, tmp_path):
    path = tmp_path / "truth.json"
    path.write_bytes(files["truth"].read_text().replace('"model"', '"operator": "M\u00fcller", "model"').encode("latin-1"))
    code, out, err = run(capsys, "evaluate", "--model", "3prs", "--params", path, "--truth", files["truth"])
    _clean_failure(code, out, err, 2, "is not UTF-8 (byte 0xfc)")


# 4. No silent coercion.


@pytest.mark.parametrize(
    "method, param, message",
    [
        ("tsvd", "2.5", "the truncation rank k must be a whole number, got 2.5"),
        ("tsvd", "20,30", "--param takes 'auto' or one number, got '20,30'"),
        ("tsvd", "true", "--param: entry 1 ('true') is not a number"),
        ("re", "-1", "the ridge parameter mu must be a finite number >= 0"),
        ("re", "nan", "is nan, not a finite number"),
        ("ls", "3", "--param does not apply to --method ls"),
    ],
)
def test_calibrate_refuses_a_parameter_it_would_have_to_coerce(capsys, files, tmp_path, method, param, message):
    out = tmp_path / "result.json"
    code, stdout, err = run(capsys, "calibrate", files["meas"], "--model", "3prs", "--method", method,
                            "--param", param, "--out", out)
    _clean_failure(code, stdout, err, 2, message)
    assert not out.exists()


@pytest.mark.parametrize(
    "value, raw, message",
    [
        (True, None, "parameter 'actuator_offset[0]' = true is not a finite number"),
        ("0.1", None, "parameter 'actuator_offset[0]' = '0.1' is not a finite number"),
        (None, None, "parameter 'actuator_offset[0]' = null is not a finite number"),
        (0.0, lambda t: t.replace('"actuator_offset[0]": 0.0', '"actuator_offset[0]": 1' + "0" * 400),
         "parameter 'actuator_offset[0]' = 1000000000"),
        (0.0, lambda t: t.replace('"actuator_offset[0]": 0.0', '"actuator_offset[0]": NaN'),
         "is not a finite number"),
        (0.0, lambda t: "[" * 100000 + "]" * 100000, "is not a JSON file jaxcal reads"),
        (0.0, lambda t: '{"n": 1' + "0" * 5000 + "}", "is not a JSON file jaxcal reads"),
    ],
)
def test_parameter_files_with_no_number_where_one_belongs_are_refused(capsys, files, tmp_path, value, raw, message):
    path = _with_truth(files, tmp_path, "params.json", value, raw)
    code, out, err = run(capsys, "evaluate", "--model", "3prs", "--params", path, "--truth", files["truth"])
    _clean_failure(code, out, err, 2, message)


def test_a_diverged_run_writes_strict_json_and_no_warnings(capsys, files, tmp_path):
    """An extreme weight made the identification diverge: result.json held NaN and Infinity,
    and NumPy's RuntimeWarnings reached the screen."""
    lines = files["meas"].read_text().splitlines()
    header = next(i for i, line in enumerate(lines) if not line.startswith("#"))
    rows = [line + (",1e300" if i == 0 else ",1") for i, line in enumerate(lines[header + 1:])]
    path = tmp_path / "meas.csv"
    path.write_text("\n".join(lines[:header] + [lines[header] + ",weight"] + rows) + "\n")
    out = tmp_path / "result.json"
    code, stdout, err = run(capsys, "calibrate", path, "--model", "3prs", "--method", "tsvd", "--out", out)
    _clean_failure(code, stdout, err, 1, "identification diverged")
    assert "RuntimeWarning" not in stdout
    payload = json.loads(out.read_text(), parse_constant=lambda token: pytest.fail(f"{token} in result.json"))
    assert "diagnostics.residual_norm_before" in payload["non_finite_values"]
    assert payload["diagnostics"]["residual_norm_before"] is None


def test_json_text_writes_null_for_non_finite_numbers_and_lists_them():
    text = jaxcal.io.files.json_text({"a": float("nan"), "b": [1.0, float("inf")], "c": {"d": -float("inf")}, "e": 2})
    payload = json.loads(text, parse_constant=lambda token: pytest.fail(token))
    assert payload == {"a": None, "b": [1.0, None], "c": {"d": None}, "e": 2,
                       "non_finite_values": ["a", "b[1]", "c.d"]}


# 5. Messages that say what is wrong.


@pytest.mark.parametrize("delimiter, name", [(";", "semicolons"), ("\t", "tabs")])
def test_a_file_with_another_delimiter_is_named_as_such(capsys, files, tmp_path, delimiter, name):
    path = tmp_path / "meas.csv"
    path.write_text(files["meas"].read_text().replace(",", delimiter))
    code, out, err = run(capsys, "calibrate", path, "--model", "3prs", "--out", tmp_path / "result.json")
    _clean_failure(code, out, err, 2, f"is separated by {name}; jaxcal reads comma-separated files")


@pytest.mark.parametrize("command", ["compensate", "evaluate"])
def test_a_result_that_did_not_converge_says_so(capsys, files, tmp_path, command):
    result = tmp_path / "result.json"
    result.write_text(json.dumps({"model": "3prs", "diagnostics": {"converged": False, "status": "diverged"}}))
    argv = (["compensate", "--model", "3prs", "--params", result, "--targets", files["targets"],
             "--out", tmp_path / "commands.csv"] if command == "compensate"
            else ["evaluate", "--model", "3prs", "--params", result, "--truth", files["truth"]])
    code, out, err = run(capsys, *argv)
    _clean_failure(code, out, err, 2, "the identification did not converge (diverged)")
    assert not (tmp_path / "commands.csv").exists()


def test_identifiability_with_fewer_rows_than_parameters_names_the_row_cap(capsys):
    code, out, _ = run(capsys, "identifiability", "--model", "3prs", "--poses", 3)
    assert code == 0
    assert "rank 18 of 36 parameters" in out
    assert "3 poses x 6 components = 18 rows, fewer than the 36 parameters: the rows cap the rank at 18" in out


# 6. Text output agrees with the docs (docs/cli.md); CSV columns are unique; no Sphinx markup in --help.


def test_params_prints_the_stroke_and_the_output_range(capsys):
    code, out, _ = run(capsys, "params", "--model", "3prs")
    assert code == 0
    assert "stroke (m):" in out and re.search(r"^  q2 +\[0, 0\.3\]$", out, re.MULTILINE)
    assert "output range:" in out and re.search(r"^  z +\[-0\.36, -0\.3\] m$", out, re.MULTILINE)


def test_identifiability_prints_the_singular_values(capsys):
    code, out, _ = run(capsys, "identifiability", "--model", "3prs")
    assert code == 0
    line = next(line for line in out.splitlines() if line.startswith("  singular values: "))
    assert len(line.split(":", 1)[1].split()) == 36


def test_the_docs_say_what_the_text_output_shows():
    with open(os.path.join(ROOT, "docs", "cli.md")) as handle:
        page = handle.read()
    assert "| `jaxcal params --model M` | the nominal geometric parameters, names and units, stroke and output range |" in page
    assert "singular values, condition number; the set `calibrate` identifies" in page


def test_commands_csv_has_unique_columns(capsys, files, tmp_path):
    out = tmp_path / "commands.csv"
    code, _, err = run(capsys, "compensate", "--model", "3prs", "--params", files["truth"],
                       "--targets", files["targets"], "--out", out)
    assert code == 0, err
    header = next(line for line in out.read_text().splitlines() if not line.startswith("#")).split(",")
    assert len(header) == len(set(header))
    assert "predicted_z[m]" in header and "z[m]" in header


@pytest.mark.parametrize("command", [None, "models", "params", "fk", "identifiability", "simulate", "calibrate",
                                     "evaluate", "compensate", "reproduce"])
def test_help_has_no_sphinx_markup(capsys, command):
    with pytest.raises(SystemExit) as exit_:
        jaxcal.cli.main([command, "--help"] if command else ["--help"])
    assert exit_.value.code == 0
    text = capsys.readouterr().out
    assert text and not re.search(r":(class|func|meth|attr|mod):|``", text)


def test_ctrl_c_after_the_first_of_two_outputs_names_the_one_written(capsys, monkeypatch, tmp_path):
    # simulate writes the measurements, then the truth: interrupted between the two, it says
    # which file is complete instead of "nothing was written".
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(jaxcal.io.parameter_files, "write_json", interrupted)
    out, truth = tmp_path / "m.csv", tmp_path / "t.json"
    code, _, err = run(capsys, "simulate", "--model", "3prs", "--poses", "6", "--out", out, "--truth", truth)
    assert code == 130
    assert err == f"jaxcal simulate: interrupted; wrote {out} before it; nothing else was written\n"
    assert _tree(tmp_path) == ["m.csv"]
