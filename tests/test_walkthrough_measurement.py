"""docs/your_own_measurement.md runs as written: its instrument listing is
docs/examples/my_inclinometer.py, and its Python blocks print what the text blocks after them
show (the contract check passes, the ranks, the tool's errors before and after)."""

import contextlib
import io
import pathlib
import re
import shutil

ROOT = pathlib.Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "your_own_measurement.md"
FENCE = re.compile(r"(?:<!-- file: (?P<file>\S+) -->\n)?```(?P<lang>\w+)\n(?P<body>.*?)```", re.DOTALL)


def _blocks():
    return [(m["lang"], m["body"], m["file"]) for m in FENCE.finditer(DOC.read_text())]


def test_the_listing_is_the_example_file():
    listings = [(body, file) for _, body, file in _blocks() if file]
    assert [file for _, file in listings] == ["docs/examples/my_inclinometer.py"]
    assert listings[0][0] == (ROOT / listings[0][1]).read_text()


def test_the_python_blocks_print_what_the_text_blocks_show(tmp_path, monkeypatch):
    shutil.copytree(ROOT / "docs" / "examples", tmp_path / "docs" / "examples")
    monkeypatch.chdir(tmp_path)
    blocks = _blocks()
    namespace = {"__name__": "walkthrough"}
    compared = 0
    for k, (lang, body, file) in enumerate(blocks):
        if lang != "python" or file:
            continue
        printed = io.StringIO()
        with contextlib.redirect_stdout(printed):
            exec(compile(body, f"{DOC.name} block {k}", "exec"), namespace)  # noqa: S102 (the documentation's own code)
        assert k + 1 < len(blocks) and blocks[k + 1][0] == "text", f"block {k} has no output shown after it"
        assert printed.getvalue().strip() == blocks[k + 1][1].strip()
        compared += 1
    assert compared == 3
