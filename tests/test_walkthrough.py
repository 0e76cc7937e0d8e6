"""docs/your_own_manipulator.md runs as written: its model listing is docs/examples/my_robot.py,
its Python blocks print what the text blocks after them show, and its commands succeed with the
key results it states (ranks, the error cut by at least 90 %)."""

import contextlib
import io
import json
import pathlib
import re
import shlex
import shutil

import pytest

from jaxcal.cli import main

ROOT = pathlib.Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "your_own_manipulator.md"
FENCE = re.compile(
    r"(?:<!-- file: (?P<file>\S+) -->\n)?```(?P<lang>\w+)\n(?P<body>.*?)```", re.DOTALL
)


def _blocks():
    return [(m["lang"], m["body"], m["file"]) for m in FENCE.finditer(DOC.read_text())]


def _commands():
    """(argv, printed output) of every ``$ jaxcal ...`` line of the console blocks."""
    commands = []
    for lang, body, _ in _blocks():
        if lang != "console":
            continue
        for chunk in re.split(r"^\$ ", body, flags=re.MULTILINE)[1:]:
            line, _, output = chunk.partition("\n")
            argv = shlex.split(line)
            assert argv[0] == "jaxcal", f"the walk-through runs only jaxcal commands, not {line!r}"
            commands.append((argv[1:], output))
    return commands


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    """A scratch folder laid out like the repository root, for the relative --model paths."""
    directory = tmp_path_factory.mktemp("walkthrough")
    shutil.copytree(ROOT / "docs" / "examples", directory / "docs" / "examples")
    return directory


def test_the_listing_is_the_example_file():
    listings = [(body, file) for _, body, file in _blocks() if file]
    assert [file for _, file in listings] == ["docs/examples/my_robot.py"]
    assert listings[0][0] == (ROOT / listings[0][1]).read_text()


def test_the_python_blocks_print_what_the_text_blocks_show(workdir, monkeypatch):
    monkeypatch.chdir(workdir)
    blocks = _blocks()
    namespace = {"__name__": "walkthrough"}
    ran = 0
    for k, (lang, body, file) in enumerate(blocks):
        if lang != "python" or file:
            continue
        printed = io.StringIO()
        with contextlib.redirect_stdout(printed):
            code = compile(body, f"{DOC.name} block {k}", "exec")
            exec(code, namespace)  # noqa: S102 (the documentation's own code)
        ran += 1
        if k + 1 < len(blocks) and blocks[k + 1][0] == "text":
            assert printed.getvalue().strip() == blocks[k + 1][1].strip()
    assert ran == 2


def test_the_commands_succeed_with_the_stated_results(workdir, monkeypatch, capsys):
    monkeypatch.chdir(workdir)
    commands = _commands()
    assert [argv[0] for argv, _ in commands] == [
        "identifiability",
        "identifiability",
        "simulate",
        "calibrate",
        "evaluate",
    ]
    # Expected ranks from the geometry (section 4): all 15 parameters under 6-DOF measurement,
    # one fewer (the platform joints turned about the measured point) under 3-DOF.
    expected_rank = {"6": 15, "3": 14}
    for argv, shown in commands:
        command = argv[0]
        json_output = command in ("identifiability", "evaluate")
        code = main(argv + (["--json"] if json_output else []))
        out, err = capsys.readouterr()
        assert code == 0, f"{' '.join(argv)}: {err}"
        if command == "identifiability":
            payload = json.loads(out)
            stated = re.search(r"rank (\d+) of (\d+)", shown)
            assert (payload["rank"], payload["n_params"]) == (int(stated[1]), int(stated[2]))
            assert payload["rank"] == expected_rank[argv[argv.index("--dof") + 1]]
        elif command == "calibrate":
            result = json.loads((workdir / argv[argv.index("--out") + 1]).read_text())
            assert result["model"] == "planar-3rpr" and result["diagnostics"]["converged"]
        elif command == "evaluate":
            errors = json.loads(out)
            before, after = errors["before"], errors["after"]
            assert before["all_targets_ok"] and after["all_targets_ok"]
            assert after["max_position_error_m"] <= 0.1 * before["max_position_error_m"]
            # The numbers the text states: the error before is the simulated machine's (to 1 %),
            # the one after within a factor of 2 (it moves with the identification's details).
            stated_before, stated_after = (
                float(v) * 1e-6 for v in re.findall(r"position max\s+([\d.]+) um", shown)
            )
            assert stated_before == pytest.approx(before["max_position_error_m"], rel=0.01)
            assert 0.5 < stated_after / after["max_position_error_m"] < 2.0
    assert "# model: planar-3rpr" in (workdir / "meas.csv").read_text()
