"""Sizes checked before allocating: the machine's limit, estimates above XLA's own analysis,
refusals in one line (exit 2, nothing written), and the evaluation of a large grid in chunks."""

import json
import resource

import numpy as np
import pytest

import jaxcal
from jaxcal._evaluation.output_errors import grid_output_error_statistics
from jaxcal._core.sizes import format_bytes, memory_limit, parse_bytes

from conftest import perturbed_parameters, run_cli


def test_the_limit_follows_the_machine_and_its_address_space_limit(monkeypatch):
    monkeypatch.delenv("JAXCAL_MEMORY_LIMIT", raising=False)
    with open("/proc/meminfo") as handle:
        available = next(int(line.split()[1]) * 1024 for line in handle if line.startswith("MemAvailable:"))
    assert abs(memory_limit() - available // 2) < 0.2 * available  # what is free moves a little meanwhile
    monkeypatch.setattr(resource, "getrlimit", lambda which: (2 * 10**9, resource.RLIM_INFINITY))
    assert memory_limit() == 10**9  # half of a 2 GB address space
    monkeypatch.setenv("JAXCAL_MEMORY_LIMIT", "512MiB")
    assert memory_limit() == 512 * 2**20


def test_memory_sizes_read_and_print():
    assert parse_bytes("8GB") == 8 * 10**9 and parse_bytes(" 1.5 kib ") == 1536 and parse_bytes("1e6") == 10**6
    for bad in ("-1GB", "0", "lots", "8 furlongs", "inf"):
        with pytest.raises(jaxcal.JaxcalInputError, match="a memory size is a positive number of bytes"):
            parse_bytes(bad)
    assert format_bytes(93.696e9) == "93.7 GB" and format_bytes(512) == "512 B"


def test_the_estimates_are_above_what_xla_allocates():
    from benchmarks.sizes import per_pose

    row = per_pose("3prs")
    assert max(row["evaluate"], row["simulate"]) < row["estimate_kinematics"] < 8 * max(row["evaluate"], row["simulate"])
    assert row["jacobian"] < row["estimate_jacobian"] < 8 * row["jacobian"]


@pytest.mark.parametrize("argv, estimate", [
    (["simulate", "--model", "3prs", "--poses", "20000000", "--out", "{tmp}/m.csv", "--truth", "{tmp}/t.json"],
     "simulating 20000000 poses of 3prs would need about"),
    (["identifiability", "--model", "3prs", "--dof", "6", "--poses", "10000000"],
     "the identifiability of 3prs from 10000000 poses would need about"),
    (["export", "--model", "hexapod", "--params", "{truth}", "--grid", "30", "--out", "{tmp}/table.csv"],
     "729000000 nodes"),
    (["export", "--model", "3prs", "--params", "{truth}", "--grid", "400", "--out", "{tmp}/table.csv"],
     "64000000 nodes"),
    (["design", "poses", "--model", "3prs", "--dof", "6", "--poses", "200000", "--out", "{tmp}/plan.csv"],
     "plans of 200000 poses of 3prs would need about"),
])
def test_what_does_not_fit_is_refused_in_one_line(capsys, monkeypatch, tmp_path, argv, estimate):
    monkeypatch.setenv("JAXCAL_MEMORY_LIMIT", "8GB")  # the same verdict on any machine
    truth = tmp_path / "truth.json"
    model = argv[argv.index("--model") + 1]
    robot = jaxcal.get_model(model)
    jaxcal.io.write_parameters(str(truth), robot, robot.nominal_parameters())
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    argv = [a.format(tmp=out_dir, truth=truth) for a in argv]
    code, out, err = run_cli(capsys, *argv)
    assert code == 2 and out == "", err
    assert estimate in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert "more than" in err and ("--poses" in err or "--grid" in err), err
    assert list(out_dir.iterdir()) == []


def test_a_grid_in_chunks_gives_the_statistics_of_the_whole_grid():
    robot = jaxcal.get_model("3prs")
    nominal = robot.nominal_parameters()
    import jax

    true = perturbed_parameters(nominal, jax.random.PRNGKey(4))
    whole = jaxcal.output_errors(robot, nominal, true, jaxcal.task_grid(robot, 5)).statistics()
    done = []
    chunked = grid_output_error_statistics(robot, nominal, true, 5, chunk=32, progress=lambda d, t: done.append((d, t)))
    assert done == [(32, 125), (64, 125), (96, 125), (125, 125)]  # 125 targets: the last chunk padded
    for name in ("max_position_error", "mean_position_error", "max_tilt_error", "mean_spin_error", "max_task_error"):
        np.testing.assert_allclose(getattr(chunked, name), getattr(whole, name), rtol=1e-12, err_msg=name)
    assert int(chunked.n_targets) == 125 and int(chunked.n_failed) == int(whole.n_failed) == 0


def test_evaluate_over_a_grid_larger_than_a_chunk_says_how_far_it_is(capsys, monkeypatch, tmp_path):
    import jaxcal.cli._calibration_commands as commands

    meas, truth, result = tmp_path / "m.csv", tmp_path / "t.json", tmp_path / "r.json"
    assert run_cli(capsys, "simulate", "--model", "3prs", "--dof", 6, "--poses", 40, "--seed", 1, "--out", meas,
                   "--truth", truth)[0] == 0
    assert run_cli(capsys, "calibrate", meas, "--model", "3prs", "--out", result)[0] == 0
    code, out, _ = run_cli(capsys, "evaluate", "--model", "3prs", "--params", result, "--truth", truth,
                           "--points-per-axis", 7, "--json")
    assert code == 0
    whole = json.loads(out)
    monkeypatch.setattr(commands, "GRID_CHUNK", 100)  # 343 targets: four chunks, the last padded
    code, out, err = run_cli(capsys, "evaluate", "--model", "3prs", "--params", result, "--truth", truth,
                             "--points-per-axis", 7, "--json")
    assert code == 0, err
    chunked = json.loads(out)
    assert "343 targets, before and after calibration, in chunks of 100" in err
    assert "targets after calibration: 343 of 343 (100 %)" in err
    for when in ("before", "after"):
        for key in ("max_position_error_m", "mean_position_error_m", "max_tilt_error_rad", "targets"):
            assert chunked[when][key] == pytest.approx(whole[when][key], rel=1e-12), (when, key)


def test_a_table_in_chunks_equals_the_table_in_one_call(monkeypatch):
    import jax

    import jaxcal._evaluation.compensation_table as tables

    robot = jaxcal.get_model("3prs")
    params = perturbed_parameters(robot.nominal_parameters(), jax.random.PRNGKey(6))
    whole = jaxcal.compensation_table(robot, params, 4)
    whole_error = jaxcal.internal.interpolation_error(robot, params, whole)
    monkeypatch.setattr(tables, "TABLE_CHUNK", 10)  # 64 nodes and 27 midpoints: 7 and 3 chunks
    chunked = jaxcal.compensation_table(robot, params, 4)
    for name in ("tasks", "actuators", "corrections", "reachable"):
        np.testing.assert_allclose(np.asarray(getattr(chunked, name), float), np.asarray(getattr(whole, name), float),
                                   rtol=1e-13, atol=0, err_msg=name)
    chunked_error = jaxcal.internal.interpolation_error(robot, params, chunked)
    assert chunked_error.as_dict() == pytest.approx(whole_error.as_dict(), rel=1e-12)


def test_a_monte_carlo_too_large_is_refused_before_it_starts(monkeypatch):
    from jaxcal.study import StudySettings, monte_carlo, trial_keys

    monkeypatch.setenv("JAXCAL_MEMORY_LIMIT", "1GB")
    robot = jaxcal.get_model("3prs")
    settings = StudySettings(n_poses=5000, trials=64)
    with pytest.raises(jaxcal.JaxcalInputError, match=r"a Monte Carlo of 64 realisations of 3prs \(6-DOF, 5000 poses\) "
                                                      r"would need about .* more than the 1 GB"):
        monte_carlo(robot, 6, settings, trial_keys(settings.seed, robot.name, 64), jaxcal.task_grid(robot, 3))


def test_the_gradient_steps_count_in_a_plans_estimate(monkeypatch):
    from jaxcal import design

    monkeypatch.setenv("JAXCAL_MEMORY_LIMIT", "100MB")
    problem = design.design_problem(jaxcal.get_model("3prs"), dof=6, points_per_axis=3)
    with pytest.raises(jaxcal.JaxcalInputError, match="plans of 300 poses of 3prs and their gradient would need"):
        design.optimise_plan(problem, 300, steps=10, starts=2, key=__import__("jax").random.PRNGKey(0))


@pytest.mark.parametrize("argv", [
    ["reproduce", "--trials", "100000000000000000000"],
    ["design", "poses", "--model", "3prs", "--poses", "22", "--steps", "100000000000000000000", "--out", "p.csv"],
    ["calibrate", "m.csv", "--model", "3prs", "--max-iterations", "100000000000000000000", "--out", "r.json"],
    ["evaluate", "--model", "3prs", "--params", "r.json", "--truth", "t.json", "--points-per-axis", "-99999999999"],
])
def test_a_count_beyond_32_bits_is_refused_by_argparse(capsys, argv):
    from jaxcal.cli import main

    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert "must be a whole number of at most 2147483647, got" in last and "Traceback" not in last


def test_counts_that_would_run_for_days_are_refused(capsys, monkeypatch, tmp_path):
    from jaxcal import design

    problem = design.design_problem(jaxcal.get_model("3prs"), dof=6, points_per_axis=3)
    with pytest.raises(jaxcal.JaxcalInputError, match="steps must be at most 100000"):
        design.optimise_plan(problem, 22, steps=100001, starts=0)
    truth = tmp_path / "t.json"
    robot = jaxcal.get_model("3prs")
    jaxcal.io.write_parameters(str(truth), robot, robot.nominal_parameters())
    code, out, err = run_cli(capsys, "evaluate", "--model", "3prs", "--params", truth, "--truth", truth,
                             "--points-per-axis", 100000)
    assert code == 2 and "--points-per-axis 100000 gives 1e+15 targets, more than the 1e+09" in err
    monkeypatch.setenv("JAXCAL_MEMORY_LIMIT", "8GB")
    code, out, err = run_cli(capsys, "reproduce", "--trials", 2000000000, "--out", tmp_path / "study")
    assert code == 2 and "a Monte Carlo of 2000000000 realisations of 3prs (6-DOF, 50 poses) would need" in err
    assert not (tmp_path / "study").exists()


def test_an_exchange_plan_over_too_many_candidates_is_refused_before_allocating(monkeypatch):
    # The (C, C) closeness of C candidate poses is checked against the memory limit first; the
    # blocked construction equals the whole-matrix one.
    from jaxcal import design
    from jaxcal.design import _selection

    robot = jaxcal.ThreePRS()
    problem = design.design_problem(robot, dof=6, points_per_axis=3)
    monkeypatch.setenv("JAXCAL_MEMORY_LIMIT", "1MB")
    candidates = jaxcal.task_grid(robot, 9)  # 729 candidates: 2.7 MB of pairs
    with pytest.raises(jaxcal.JaxcalInputError, match="an exchange plan over 729 candidate poses would need about"):
        design.exchange_plan(problem, 12, candidates=candidates)
    monkeypatch.delenv("JAXCAL_MEMORY_LIMIT")
    fractions = np.random.default_rng(0).uniform(size=(2500, 3))
    monkeypatch.setattr(_selection, "_NEAR_ROWS", 700)
    whole = np.max(np.abs(fractions[:, None] - fractions[None]), axis=-1) < 0.1
    np.fill_diagonal(whole, False)
    np.testing.assert_array_equal(_selection._near_pairs(fractions, 0.1), whole)
