"""``jaxcal design poses`` and ``jaxcal simulate --plan``: a plan through the calibrate / evaluate
path, and bad input refused with exit 2 and nothing written."""

import json

import pytest

from conftest import run_cli


@pytest.fixture(scope="module")
def plan(tmp_path_factory):
    """A small optimised plan of the 3-PRS (5-DOF, 8 poses) and what the command printed."""
    import io
    from contextlib import redirect_stdout

    from jaxcal.cli import main

    folder = tmp_path_factory.mktemp("plan")
    path = folder / "plan.csv"
    out = io.StringIO()
    with redirect_stdout(out):
        code = main(["design", "poses", "--model", "3prs", "--dof", "5", "--poses", "8", "--criterion", "o1",
                     "--steps", "15", "--starts", "2", "--out", str(path), "--json"])
    assert code == 0
    return path, json.loads(out.getvalue())


def test_design_poses_reports_and_writes_a_plan(plan):
    path, payload = plan
    for key in ("criterion", "higher_is_better", "initial", "random_best", "optimised"):
        assert key in payload
    assert payload["criterion"] == "o1" and payload["higher_is_better"] is True
    assert payload["optimised"] > payload["random_best"] >= payload["initial"]
    lines = [line for line in path.read_text().splitlines() if not line.startswith("#")]
    assert lines[0] == "z[m],alpha[rad],beta[rad],q0[m],q1[m],q2[m]" and len(lines) == 9
    assert "# model: 3prs" in path.read_text() and "# dof: 5" in path.read_text()


def test_plan_goes_through_simulate_calibrate_evaluate(plan, tmp_path, capsys):
    path, _ = plan
    meas, truth, result = tmp_path / "meas.csv", tmp_path / "truth.json", tmp_path / "result.json"
    code, out, err = run_cli(capsys, "simulate", "--model", "3prs", "--plan", path, "--seed", 1,
                             "--out", meas, "--truth", truth, "--json")
    assert code == 0, err
    assert json.loads(out)["poses"] == 8 and json.loads(out)["dof"] == 5
    header = [line for line in meas.read_text().splitlines() if not line.startswith("#")][0]
    assert header == "q0[m],q1[m],q2[m],x[m],y[m],z[m],alpha[rad],beta[rad]"
    code, out, err = run_cli(capsys, "calibrate", meas, "--model", "3prs", "--method", "tsvd", "--out", result)
    assert code == 0, err
    code, out, err = run_cli(capsys, "evaluate", "--model", "3prs", "--params", result, "--truth", truth, "--json")
    assert code == 0, err
    report = json.loads(out)
    assert report["after"]["max_position_error_m"] < 0.2 * report["before"]["max_position_error_m"]


def _refused(capsys, tmp_path, *argv, match):
    code, out, err = run_cli(capsys, *argv)
    assert code == 2, (out, err)
    assert match in err, err
    assert not any(p.name.startswith(("new", "meas", "truth")) for p in tmp_path.iterdir())


def test_bad_input(plan, tmp_path, capsys):
    path, _ = plan
    new = tmp_path / "new.csv"
    base = ("design", "poses", "--model", "3prs", "--dof", "5", "--out", new)
    _refused(capsys, tmp_path, *base, "--poses", 6, match="at least 7 poses")
    _refused(capsys, tmp_path, *base, "--poses", 8, "--criterion", "o9", match="unknown criterion 'o9'")
    _refused(capsys, tmp_path, *base, "--poses", 8, "--validate", 10, match="T >= 50")
    simulate = ("simulate", "--out", tmp_path / "meas.csv", "--truth", tmp_path / "truth.json")
    # Another model's plan.
    _refused(capsys, tmp_path, *simulate, "--model", "ru-pus-prs", "--plan", path, match="3prs")
    stripped = tmp_path / "columns.csv"
    stripped.write_text("\n".join(line for line in path.read_text().splitlines() if not line.startswith("#")))
    _refused(capsys, tmp_path, *simulate, "--model", "ru-pus-prs", "--plan", stripped, match="'3prs'")
    # A target outside the output range (z = -0.5 m).
    lines = path.read_text().splitlines()
    row = next(i for i, line in enumerate(lines) if line[:1] in "-0123456789")
    lines[row] = "-0.5" + lines[row][lines[row].index(","):]
    outside = tmp_path / "outside.csv"
    outside.write_text("\n".join(lines))
    _refused(capsys, tmp_path, *simulate, "--model", "3prs", "--plan", outside, match="outside the output range")
    _refused(capsys, tmp_path, *simulate, "--model", "3prs", "--plan", path, "--poses", 5, match="exclude")


def test_design_poses_under_a_campaigns_constraints(tmp_path, capsys):
    import os

    import numpy as np

    import jaxcal
    from jaxcal import design

    sight = os.path.join(os.path.dirname(__file__), "..", "docs", "examples", "laser_tracker_sight.py")
    home = tmp_path / "home.csv"
    home.write_text("z[m],alpha[rad],beta[rad]\n-0.33,0.0,0.0\n")
    out = tmp_path / "plan.csv"
    code, stdout, err = run_cli(capsys, "design", "poses", "--model", "3prs", "--dof", "5", "--poses", 8,
                                "--include", home, "--stroke-margin", 0.01, "--min-separation", 0.2,
                                "--visible", f"{sight}:visible", "--starts", 2, "--out", out, "--json")
    assert code == 0, err
    robot = jaxcal.get_model("3prs")
    tasks, metadata = jaxcal.io.read_plan(str(out), robot)
    assert metadata["min_separation"] == "0.2" and metadata["include"] == str(home)
    np.testing.assert_allclose(tasks[0], [-0.33, 0.0, 0.0], atol=1e-15)
    problem = design.design_problem(robot, dof=5)
    rows = design.pose_rows(problem, tasks)
    lower, upper = (np.asarray(b) for b in robot.stroke_bounds)
    assert np.all(rows.actuators[1:] >= lower + 0.01) and np.all(rows.actuators[1:] <= upper - 0.01)
    import importlib.util

    spec = importlib.util.spec_from_file_location("laser_tracker_sight", sight)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert np.all(module.visible(rows.poses[1:]))
    low, high = (np.asarray(b) for b in robot.output_range_bounds)
    fractions = (np.asarray(tasks) - low) / (high - low)
    assert np.all(np.max(np.abs(fractions[:, None] - fractions[None]), axis=-1) + np.eye(8) >= 0.2 - 1e-12)
    # Held-out poses beside the plan, in a file of their own.
    held = tmp_path / "held.csv"
    code, _, err = run_cli(capsys, "design", "poses", "--model", "3prs", "--dof", "5", "--poses", 8, "--starts", 2,
                           "--holdout", 3, "--holdout-out", held, "--out", tmp_path / "plan2.csv")
    assert code == 0, err
    held_tasks, held_metadata = jaxcal.io.read_plan(str(held), robot)
    assert held_tasks.shape == (3, 3) and "held-out" in held_metadata["role"]
    code, _, err = run_cli(capsys, "design", "poses", "--model", "3prs", "--dof", "5", "--poses", 8, "--holdout", 3,
                           "--out", tmp_path / "plan3.csv")
    assert code == 2 and "--holdout-out" in err and not (tmp_path / "plan3.csv").exists()
    # The gradient steps cannot keep these constraints; a missing function is named.
    for extra, message in ((["--steps", 3, "--min-separation", 0.2], "steps=0"),
                           (["--visible", f"{tmp_path}/none.py:visible"], "not found"),
                           (["--visible", f"{sight}:seen"], "no function 'seen'")):
        code, _, err = run_cli(capsys, "design", "poses", "--model", "3prs", "--dof", "5", "--poses", 8,
                               *extra, "--out", tmp_path / "other.csv")
        assert code == 2 and message in err, err
        assert not (tmp_path / "other.csv").exists()


def test_design_next_plans_the_following_poses(tmp_path, capsys):
    import numpy as np

    import jaxcal
    from jaxcal import design

    measured, truth = tmp_path / "m.csv", tmp_path / "t.json"
    code, _, err = run_cli(capsys, "simulate", "--model", "3prs", "--dof", "5", "--poses", 6, "--seed", 3,
                           "--out", measured, "--truth", truth)
    assert code == 0, err
    out = tmp_path / "next.csv"
    code, stdout, err = run_cli(capsys, "design", "next", measured, "--model", "3prs", "--poses", 4,
                                "--min-separation", 0.1, "--out", out, "--json")
    assert code == 0, err
    payload = json.loads(stdout)
    assert payload["measured_poses"] == 6 and payload["poses"] == 4
    assert payload["predicted_max_position_m"]["with_next"] < payload["predicted_max_position_m"]["measured"]
    tasks, metadata = jaxcal.io.read_plan(str(out), jaxcal.get_model("3prs"))
    assert tasks.shape == (4, 3) and metadata["after"] == str(measured) and metadata["dof"] == "5"
    # The plan goes on to simulate --plan; the input is never overwritten.
    code, _, err = run_cli(capsys, "simulate", "--model", "3prs", "--plan", out, "--seed", 4,
                           "--out", tmp_path / "m2.csv", "--truth", tmp_path / "t2.json")
    assert code == 0, err
    before = measured.read_bytes()
    code, _, err = run_cli(capsys, "design", "next", measured, "--model", "3prs", "--poses", 4, "--out", measured,
                           "--force")
    assert code == 2 and "it is the input" in err and measured.read_bytes() == before
    code, _, err = run_cli(capsys, "design", "next", measured, "--model", "3prs", "--poses", 0, "--out",
                           tmp_path / "n0.csv")
    assert code == 2 and "--poses" in err and not (tmp_path / "n0.csv").exists()


def test_design_poses_predicts_the_estimators_error(tmp_path, capsys):
    code, stdout, err = run_cli(capsys, "design", "poses", "--model", "3prs", "--dof", "5", "--poses", 8,
                                "--starts", 2, "--predict", "tsvd", "--out", tmp_path / "p.csv", "--json")
    assert code == 0, err
    prediction = json.loads(stdout)["estimator_prediction"]
    assert prediction["method"] == "tsvd" and isinstance(prediction["parameter"], int)
    assert 0 < prediction["median_max_position_m"] <= prediction["p90_max_position_m"]


def test_design_size_reports_the_poses_that_reach_a_target(tmp_path, capsys):
    plot = tmp_path / "size.png"
    code, stdout, err = run_cli(capsys, "design", "size", "--model", "3prs", "--dof", "5", "--target-error", 1e-5,
                                "--max-poses", 12, "--random", 2, "--plot", plot, "--json")
    assert code == 0, err
    payload = json.loads(stdout)
    assert payload["sizes"][0] == 7 and payload["sizes"][-1] <= 12
    first = next((n for n, e in zip(payload["sizes"], payload["exchange_median_m"]) if e <= 1e-5), None)
    assert payload["exchange_poses"] == first
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for extra, message in ((["--target-error=-1e-6"], "--target-error"), (["--target-error", 1e-5, "--max-poses", 3],
                                                                           "--max-poses")):
        code, _, err = run_cli(capsys, "design", "size", "--model", "3prs", "--dof", "5", *extra)
        assert code == 2 and message in err, err


def test_a_plan_whose_commands_disagree_with_its_poses_is_refused(plan, tmp_path, capsys):
    path, _ = plan
    lines = path.read_text().splitlines()
    row = [i for i, line in enumerate(lines) if not line.startswith("#")][2]  # the second pose
    values = lines[row].split(",")
    values[3] = repr(float(values[3]) + 1e-4)  # q0 moved by 0.1 mm: no longer that pose's command
    lines[row] = ",".join(values)
    edited = tmp_path / "edited.csv"
    edited.write_text("\n".join(lines) + "\n")
    code, out, err = run_cli(capsys, "simulate", "--model", "3prs", "--plan", edited, "--out", tmp_path / "m.csv",
                             "--truth", tmp_path / "t.json")
    assert code == 2, err
    assert "the commands of row 2 differ by 0.0001 (m or rad) from the nominal inverse kinematics" in err
    assert not (tmp_path / "m.csv").exists()
    # Without the command columns the same poses are accepted.
    table = [line.split(",") for line in lines if not line.startswith("#")]
    bare = tmp_path / "bare.csv"
    bare.write_text("\n".join(",".join(r[:3]) for r in table) + "\n")
    code, _, err = run_cli(capsys, "simulate", "--model", "3prs", "--plan", bare, "--out", tmp_path / "m.csv",
                           "--truth", tmp_path / "t.json")
    assert code == 0, err


def test_long_design_work_says_so_on_stderr(plan, tmp_path, capsys):
    # The fixture's run again (the same programs): the gradient stage is announced on stderr,
    # stdout keeps the JSON alone.
    code, out, err = run_cli(capsys, "design", "poses", "--model", "3prs", "--dof", "5", "--poses", "8",
                             "--criterion", "o1", "--steps", "15", "--starts", "2", "--out", tmp_path / "p.csv",
                             "--json")
    assert code == 0, err
    assert "jaxcal design poses: 15 gradient steps from 3 starting plans of 8 poses" in err
    assert json.loads(out)["optimised"] == plan[1]["optimised"]
