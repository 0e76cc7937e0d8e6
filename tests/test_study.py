"""jaxcal reproduce --quick, the Monte Carlo (sharded against unsharded), and the notebook."""

import csv
import json
import os
import shutil
import subprocess
import sys
import textwrap

import nbformat
import numpy as np
import pytest

from conftest import TEST_CACHE, executed_notebook_outputs

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def reproduction(tmp_path_factory):
    # The installed command, in a process of its own (the study compiles many programs).
    directory = tmp_path_factory.mktemp("reproduction")
    # Four realisations: the pipeline and its report, not the verdicts (which need the default's 24).
    # It shares the test run's persistent compilation cache (JAXCAL_CACHE_DIR, which the CLI
    # reads): a later run on the same machine loads the study's programs instead of compiling.
    result = subprocess.run([shutil.which("jaxcal"), "reproduce", "--quick", "--trials", "4", "--out", str(directory),
                             "--json"], capture_output=True, text=True, timeout=1200,
                            env=dict(os.environ, JAXCAL_CACHE_DIR=TEST_CACHE))
    assert result.returncode == 0, result.stderr[-3000:]
    assert "writing report.md" in result.stderr  # the stages report their progress
    return directory


def test_reproduce_writes_tables_figures_and_report(reproduction):
    names = set(os.listdir(reproduction))
    for model in ("3prs", "ru-pus-prs"):
        for stem in ("error_vs_mu", "error_vs_k", "iterations", "singular_values"):
            path = reproduction / f"fig_{model}_{stem}.png"
            assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"table1_{model}_nominal_parameters.csv" in names
        assert f"table3_{model}_output_range.csv" in names
        for dof in (6, 5):
            assert f"table5_{model}_{dof}dof_identified_parameters.csv" in names
    with open(reproduction / "table7_output_errors.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 2 * 2 * 3  # models x DOF x methods
    report = (reproduction / "report.md").read_text()
    assert "## Findings of the reference study, checked" in report
    assert "fig_3prs_error_vs_mu.png" in report


def test_reproduce_summary_agrees_with_its_tables(reproduction):
    summary = json.loads((reproduction / "summary.json").read_text())
    with open(reproduction / "table7_output_errors.csv") as handle:
        rows = {(r["model"], int(r["dof"]), r["method"]): r for r in csv.DictReader(handle)}
    for case in summary["cases"]:
        for method in ("ls", "re", "tsvd"):
            row = rows[(case["model"], case["dof"], method.upper())]
            if case["after"][method] is None:  # failed: no number in either
                assert case["status"][method] != "converged" or "targets missed" in row["status"]
                assert row["max pos after (um)"] == "-" and row["max spin after (urad)"] == "-"
                continue
            after = case["after"][method]["max_position_error_m"] * 1e6
            assert float(row["max pos after (um)"]) == pytest.approx(after, rel=1e-3)
    # Over the realisations (not one): RE and TSVD cut the median max position error by 90 %
    # in every case, and every finding is counted over the run's realisations.
    trials = summary["settings"]["trials"]
    for key, methods in summary["monte_carlo"].items():
        by_name = {m["name"]: m for m in methods}
        for method in ("re", "tsvd"):
            assert by_name[method]["converged_trials"] + by_name[method]["failed_trials"] == trials
            assert by_name[method]["median_m"] < 0.1 * by_name["before"]["median_m"], key
    for finding in summary["findings"]:
        assert 0 <= finding["count"] <= finding["of"] and finding["verdict"] in ("holds", "does not hold", "mixed")
        assert str(finding["count"]) in finding["evidence"]


_MONTE_CARLO = textwrap.dedent(
    """
    import json, sys
    import jax, numpy as np
    import jaxcal
    from jaxcal.study import StudySettings, monte_carlo, trial_keys
    jaxcal.configure(compilation_cache=sys.argv[1])  # the test run's cache
    settings = StudySettings(n_poses=16, ridge_grid_size=6, max_iterations=8)
    robot = jaxcal.get_model("3prs")
    out = monte_carlo(robot, 6, settings, trial_keys(3, robot.name, 5), jaxcal.task_grid(robot, 2),
                      methods=("tsvd",))
    json.dump({"devices": jax.device_count(),
               "before": np.asarray(out.before.max_position_error).tolist(),
               "tsvd": np.asarray(out.errors["tsvd"].max_position_error).tolist(),
               "tsvd_tilt": np.asarray(out.errors["tsvd"].max_tilt_error).tolist(),
               "tsvd_converged": out.converged("tsvd").tolist(),
               "tsvd_k": np.asarray(out.parameter["tsvd"], float).tolist()}, sys.stdout)
    """
)


def _start_monte_carlo(devices):
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}")
    return subprocess.Popen([sys.executable, "-c", _MONTE_CARLO, TEST_CACHE], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)


def _result(process):
    out, err = process.communicate(timeout=900)
    assert process.returncode == 0, err
    return json.loads(out)


def test_monte_carlo_sharded_over_four_devices_equals_one_device():
    # Every stage (simulation, pilot identification, GCV choice, identification, evaluation)
    # goes through the same per-device split; TSVD alone keeps the compile time of the test
    # down. 6-DOF, where the problem is well posed: under 5-DOF, least squares amplifies
    # rounding along its null space and would differ between any two batchings.
    runs = [_start_monte_carlo(1), _start_monte_carlo(4)]
    one, four = (_result(p) for p in runs)
    assert (one["devices"], four["devices"]) == (1, 4)
    for name in ("before", "tsvd", "tsvd_converged", "tsvd_tilt", "tsvd_k"):
        assert len(one[name]) == 5
        np.testing.assert_allclose(four[name], one[name], rtol=1e-9, atol=1e-15)


def test_notebook_runs(tmp_path, monkeypatch):
    notebook = nbformat.read(os.path.join(ROOT, "notebooks", "reproduce.ipynb"), as_version=4)
    monkeypatch.setenv("JAXCAL_NOTEBOOK_QUICK", "1")  # for this test only, not the rest of the worker
    outputs = executed_notebook_outputs(notebook, tmp_path)
    # The summary cells print their results, and the two figure cells show their plots.
    assert any(o.output_type == "stream" and "max position error" in o.get("text", "") for o in outputs)
    images = [o for o in outputs if o.output_type == "display_data" and "image/png" in o.get("data", {})]
    assert len(images) >= 2


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("chunk_size", 0, "chunk_size must be an integer >= 1"),
        ("trials", -1, "trials must be an integer >= 0"),
        ("n_poses", 2.5, "n_poses must be an integer >= 1"),
        ("max_iterations", True, "max_iterations must be an integer >= 1"),
        ("position_std", 0.0, r"position_std must be a finite number > 0 \(SI units\)"),
        ("angle_error", float("nan"), "angle_error must be a finite number >= 0"),
        ("models", (), "models must be a non-empty tuple of model names"),
        ("evaluation_points", (("3prs", 1),), r"evaluation_points must be a tuple of \(model name, points per axis >= 2\)"),
        ("seed", "2016", "seed must be an integer"),
        ("seed", -1, "seed must be an integer >= 0"),
    ],
)
def test_study_settings_refuse_a_bad_field_by_name(field, value, message):
    from jaxcal import JaxcalInputError
    from jaxcal.study import StudySettings

    with pytest.raises(JaxcalInputError, match="StudySettings." + message):
        StudySettings(**{field: value})
    # Integers of NumPy's kinds are integers; the quick settings and zero trials are valid.
    StudySettings(n_poses=np.int64(30), trials=0)
    StudySettings.quick(trials=0)
