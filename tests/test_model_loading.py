"""get_model for models written outside jaxcal: path/to/robot.py:ClassName and
package.module:ClassName, and a one-line JaxcalInputError for every way that can go wrong."""

import json
import os
import sys
import textwrap

import pytest

import jaxcal
from jaxcal.cli import main
from jaxcal.models import Hexapod

# A small model of its own: the 3-PRS with a shorter link, under another name. Its helper
# module sits beside it and is imported from there.
ROBOT = """
from __future__ import annotations  # string annotations: the module must be registered to load

from typing import ClassVar

import jaxcal
from robot_helper import LINK

class ShortLinks(jaxcal.ThreePRS):
    name: ClassVar[str] = "short-links"
    link_length: float = LINK

class NotAManipulator:
    pass

class NeedsArguments(jaxcal.ThreePRS):
    name: ClassVar[str] = "needs-arguments"
    def __init__(self, size):
        raise RuntimeError("unreachable")

class FailingConstructor(jaxcal.ThreePRS):
    name: ClassVar[str] = "failing"
    def __check_init__(self):
        raise ValueError("link too short\\nsecond line")
"""


@pytest.fixture
def robot_file(tmp_path):
    (tmp_path / "robot_helper.py").write_text("LINK = 0.38\n")
    path = tmp_path / "robot.py"
    path.write_text(textwrap.dedent(ROBOT))
    return path


def test_a_model_from_a_file_anywhere(robot_file):
    path_before = list(sys.path)
    robot = jaxcal.get_model(f"{robot_file}:ShortLinks")
    assert sys.path == path_before  # its folder was on sys.path only while it ran
    assert isinstance(robot, jaxcal.AbstractManipulator) and robot.name == "short-links"
    assert robot.link_length == 0.38
    # The same file gives the same class again (one compiled program for both), an edited
    # file its new version.
    assert jaxcal.get_model(f"{robot_file}:ShortLinks") == robot
    robot_file.write_text(textwrap.dedent(ROBOT).replace('"short-links"', '"shorter-links"') + "\n")
    assert jaxcal.get_model(f"{robot_file}:ShortLinks").name == "shorter-links"


def test_a_relative_path_and_a_module(robot_file, monkeypatch):
    monkeypatch.chdir(robot_file.parent)
    assert jaxcal.get_model("robot.py:ShortLinks").name == "short-links"
    assert isinstance(jaxcal.get_model("jaxcal.models._hexapod:Hexapod"), Hexapod)


def test_a_model_from_a_file_works_on_the_command_line(robot_file, capsys):
    assert main(["params", "--model", f"{robot_file}:ShortLinks", "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["model"] == "short-links"
    assert {p["name"]: p["value"] for p in payload["parameters"]}["link_length[2]"] == 0.38


@pytest.mark.parametrize(
    "spec, message",
    [
        ("{dir}/missing.py:ShortLinks", "model file '{dir}/missing.py' not found"),
        ("{dir}:ShortLinks", "model file '{dir}' is a folder, not a Python file"),
        ("{dir}/broken.py:X", "model file '{dir}/broken.py' failed to run: SyntaxError"),
        ("{dir}/robot.py:Missing", "{dir}/robot.py has no class 'Missing' (manipulators there: "),
        (
            "{dir}/robot.py:NotAManipulator",
            "NotAManipulator is not a subclass of jaxcal.AbstractManipulator",
        ),
        ("{dir}/robot.py:NeedsArguments", "NeedsArguments() failed: TypeError"),
        (
            "{dir}/robot.py:FailingConstructor",
            "FailingConstructor() failed: ValueError: link too short",
        ),
        ("{dir}/robot.py:", "expected path/to/robot.py:ClassName or package.module:ClassName"),
        ("no_such_package.robots:Robot", "module 'no_such_package.robots' cannot be imported"),
        ("jaxcal.models._hexapod:HexapodParameters", "HexapodParameters is not a subclass"),
        ("hexapods", "unknown model 'hexapods'; known models: 3prs, hexapod, ru-pus-prs"),
    ],
)
def test_every_problem_is_a_one_line_input_error(robot_file, spec, message):
    directory = str(robot_file.parent)
    (robot_file.parent / "broken.py").write_text("class (:\n")
    with pytest.raises(jaxcal.JaxcalInputError) as error:
        jaxcal.get_model(spec.format(dir=directory))
    text = str(error.value)
    assert message.format(dir=directory) in text
    assert "\n" not in text


def test_the_command_line_reports_a_bad_model_path_with_exit_status_2(tmp_path, capsys):
    code = main(["params", "--model", f"{tmp_path}{os.sep}nothing.py:Robot"])
    _, err = capsys.readouterr()
    assert code == 2 and "not found" in err and "Traceback" not in err


def test_every_help_names_both_forms_of_a_model_of_ones_own():
    # Every command that takes --model says, in its --help, how to name a model of one's own.
    import argparse

    from jaxcal.cli import build_parser

    def commands(parser, prefix=()):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    yield from commands(sub, (*prefix, name))
        yield prefix, parser

    checked = 0
    for name, parser in commands(build_parser()):
        model = [a for a in parser._actions if "--model" in a.option_strings]
        if not model:
            continue
        text = " ".join(parser.format_help().split())
        assert "path/to/robot.py:ClassName" in text and "package.module:ClassName" in text, name
        checked += 1
    assert checked >= 10, checked


BROKEN_METHODS = """
from typing import ClassVar

import jaxcal

class Branches(jaxcal.ThreePRS):
    name: ClassVar[str] = "branches"
    def constraint(self, configuration, actuators, params):
        residual = jaxcal.ThreePRS.constraint(self, configuration, actuators, params)
        if residual[0] > 0.0:
            return residual
        return residual

class Raises(jaxcal.ThreePRS):
    name: ClassVar[str] = "raises"
    def platform_pose(self, configuration, params):
        return configuration[:6] / 0 if configuration.shape[0] > 6 else undefined_name

class WrongShape(jaxcal.ThreePRS):
    name: ClassVar[str] = "wrong-shape"
    def constraint(self, configuration, actuators, params):
        return jaxcal.ThreePRS.constraint(self, configuration, actuators, params)[:4]
"""


@pytest.mark.parametrize(
    "cls, message",
    [
        ("Branches", "constraint (broken_methods.py, line 10) asks a traced array for its value "
                     "(TracerBoolConversionError): jaxcal runs a model's methods under jax.jit"),
        ("Raises", "platform_pose (broken_methods.py, line 17) raised NameError: name 'undefined_name' is not defined"),
        # Raised inside jaxcal, by JAX: the quick contract check names what is wrong.
        ("WrongShape", "constraint returned 4 equations (shape (4,)), expected 6"),
    ],
)
def test_an_error_in_a_models_own_code_is_named_as_the_models(tmp_path, capsys, cls, message):
    path = tmp_path / "broken_methods.py"
    path.write_text(textwrap.dedent(BROKEN_METHODS))
    code = main(["fk", "--model", f"{path}:{cls}", "--q", "0.1,0.1,0.1"])
    _, err = capsys.readouterr()
    assert code == 2, err
    *frames, last = err.strip().splitlines()
    assert last.startswith(f"jaxcal fk: error: model '{path}:{cls}': {message}")
    assert "bug in jaxcal" not in err
    # Before it, the traceback of the user's own code where it raised there, and nothing else.
    if cls == "WrongShape":  # raised inside jaxcal: no frame of theirs to show
        assert frames == []
    else:
        assert frames[0] == "Traceback of your code (most recent call last):"
        files = [line for line in frames[1:] if line.startswith("  File ")]
        assert files and all(line.startswith(f'  File "{path}", line ') for line in files), frames
        assert all(line.startswith("    ") for line in frames[1:] if line not in files)  # their source lines


def test_a_model_file_that_exits_at_import_is_refused(tmp_path, capsys):
    path = tmp_path / "exits.py"
    path.write_text("import sys\nsys.exit(0)\n")
    code = main(["params", "--model", f"{path}:Robot"])
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    assert f"model file {str(path)!r} failed to run: it exits while it is imported (SystemExit(0))" in err, err
    assert err.count("\n") == 1


def test_what_a_model_file_prints_at_import_leaves_json_output_intact(tmp_path, capsys):
    path = tmp_path / "chatty.py"
    path.write_text("import jaxcal\nprint('loading my robot')\n\nclass Chatty(jaxcal.ThreePRS):\n    pass\n")
    code = main(["params", "--model", f"{path}:Chatty", "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "link_length" in json.dumps(json.loads(out))  # stdout is jaxcal's JSON alone
    assert "loading my robot" in err


def test_a_model_class_without_its_constants_cannot_be_built():
    # The class constants are equinox abstract class variables: checked by equinox, not by hand.
    class Unnamed(jaxcal.AbstractManipulator):
        stroke: tuple = ((0.0, 1.0),)
        output_range: tuple = ((0.0, 1.0),)

    with pytest.raises(TypeError, match="abstract class attributes") as error:
        Unnamed()
    for constant in ("name", "description", "actuator_names", "configuration_names", "task_components"):
        assert constant in str(error.value)
