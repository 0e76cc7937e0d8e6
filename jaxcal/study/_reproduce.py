"""The reference study end to end: :func:`reproduce` runs every case, the Monte Carlo, the
findings, and writes the tables, the figures and the report (see :mod:`jaxcal.study`)."""

import os
import time
from typing import NamedTuple

import jax

from ..io.files import write_atomic
from .._kinematics.kinematics import task_grid
from ..models import get_model
from . import _figures, _report
from ._cases import acceptable_range, run_case, trial_keys
from ._findings import Evidence, judge
from ._monte_carlo import check_monte_carlo_size, monte_carlo, summarise
from ._settings import StudySettings

DOFS = (6, 5)


#: The paper's Table 5 shows one chain of each of its two models: its label and which identified
#: parameters (by name) belong to it; another model's table shows every identified parameter.
TABLE5_CHAINS = {
    "3prs": ("chain 0", lambda name: "[0]" in name),
    "ru-pus-prs": ("the PRS chain", lambda name: name.startswith("prs_")),
}
_EVERY_PARAMETER = ("all identified parameters", lambda name: True)


class Reproduction(NamedTuple):
    """Result of :func:`reproduce`: the tables' cases, the findings, the Monte Carlo
    summaries (``{"model/dof": (MethodSummary, ...)}``), the run time (s) and ``summary``
    (what ``summary.json`` holds)."""

    cases: list
    findings: list
    monte_carlo: dict
    seconds: float
    summary: dict


def _samples_rows(model, dof, samples) -> list:
    rows = []
    for method in samples.methods:
        errors = samples.errors[method]
        for t in range(samples.simulation_ok.size):
            rows.append([
                model, dof, t, method.upper(), samples.status[method][t], int(samples.iterations[method][t]),
                "-" if method == "ls" else f"{samples.parameter[method][t]:.4g}",
                f"{float(errors.max_position_error[t]) * 1e6:.4g}", f"{float(errors.max_tilt_error[t]) * 1e6:.4g}",
                f"{float(errors.max_spin_error[t]) * 1e6:.4g}",
            ])
    return rows


MONTE_CARLO_HEADER = ["model", "dof", "realisation", "method", "status", "iterations", "parameter",
                      "max pos (um)", "max tilt (urad)", "max spin (urad)"]


def reproduce(directory: str, settings: StudySettings = StudySettings(), progress=print) -> Reproduction:
    """Run the whole study and write its tables, figures, ``report.md`` and ``summary.json``
    into ``directory`` (created if missing; its files of the same names are replaced)."""
    for model in settings.models:  # every size checked before anything runs or is written
        manipulator = get_model(model)
        for dof in DOFS:
            check_monte_carlo_size(manipulator, dof, settings, settings.trials,
                                   settings.points_for(manipulator) ** len(manipulator.output_range))
    os.makedirs(directory, exist_ok=True)
    start = time.perf_counter()
    cases, evidence, monte_carlo_summary, mc_rows = [], [], {}, []
    for model in settings.models:
        manipulator = get_model(model)
        keys = trial_keys(settings.seed, manipulator.name, max(settings.trials, settings.range_trials, 1))
        targets = task_grid(manipulator, settings.points_for(manipulator))
        samples, ranges, headline = {}, {}, {}
        for dof in DOFS:
            t0 = time.perf_counter()
            case = run_case(manipulator, dof, settings, progress, keys[0])
            cases.append(case)
            headline[dof] = case
            ranges[dof] = [case.comparison.grids]
            for t in range(1, settings.range_trials):
                progress(f"{manipulator.name}, {dof}-DOF: the grids again for realisation {t}")
                other = run_case(manipulator, dof, settings, None, keys[t], spectra=False)
                ranges[dof].append(other.comparison.grids)
            if settings.trials > 0:
                progress(f"{manipulator.name}, {dof}-DOF: Monte Carlo over {settings.trials} realisations "
                         f"({jax.device_count()} device(s))")
                samples[dof] = monte_carlo(manipulator, dof, settings, keys[: settings.trials], targets)
                monte_carlo_summary[f"{manipulator.name}/{dof}"] = summarise(samples[dof])
                mc_rows += _samples_rows(manipulator.name, dof, samples[dof])
            progress(f"{manipulator.name}, {dof}-DOF: done in {time.perf_counter() - t0:.1f} s")
        evidence.append(Evidence(manipulator.name, samples, ranges, headline))

    progress("writing tables")
    sections = []
    for model in settings.models:
        manipulator = get_model(model)
        sections.append(f"### Nominal structure parameters of {manipulator.name} (Tables 1-2)\n\n"
                        + _report.write_table(directory, f"table1_{manipulator.name}_nominal_parameters",
                                              ["parameter", "value", "unit"], _report.parameter_table(manipulator)))
        sections.append(f"### Output range of {manipulator.name} (Tables 3-4)\n\n"
                        + _report.write_table(directory, f"table3_{manipulator.name}_output_range",
                                              ["coordinate", "lower", "upper", "unit"], _report.output_range_table(manipulator)))
    for case in cases:
        chain, shown = TABLE5_CHAINS.get(case.model, _EVERY_PARAMETER)
        name = f"table5_{case.model}_{case.dof}dof_identified_parameters"
        sections.append(
            f"### Identified against true errors, {case.model}, {chain}, {case.dof}-DOF (Tables 5-6)\n\n"
            "Deviations from nominal, SI units. *true combined*: the true error plus the errors of "
            "the eliminated parameters this one absorbs (at the nominal geometry): what identification "
            "can recover.\n\n"
            + _report.write_table(directory, name,
                                  ["parameter", "unit", "true", "true combined", "LS", "RE", "TSVD"],
                                  _report.identified_table(case, shown)))
    output_table = _report.write_table(directory, "table7_output_errors", _report.OUTPUT_ERROR_HEADER,
                                       _report.output_error_rows(cases))
    rules_table = _report.write_table(directory, "rules", _report.RULE_HEADER, _report.rule_rows(cases))
    mc_table = ""
    if mc_rows:
        _report.write_table(directory, "monte_carlo", MONTE_CARLO_HEADER, mc_rows)
        micro = lambda v: "-" if v is None else f"{v * 1e6:.4g}"  # noqa: E731  (None: no run converged)
        summary_rows = [[key.split("/")[0], key.split("/")[1], s.name.upper() if s.name != "before" else "before",
                         micro(s.median_m), micro(s.p90_m), micro(s.median_tilt_rad), micro(s.p90_tilt_rad),
                         s.converged_trials, s.failed_trials]
                        for key, summary in monte_carlo_summary.items() for s in summary]
        mc_table = _report.write_table(directory, "monte_carlo_summary",
                                       ["model", "dof", "method", "median max pos (um)", "p90 max pos (um)",
                                        "median max tilt (urad)", "p90 max tilt (urad)", "converged", "failed"],
                                       summary_rows)

    progress("drawing figures")
    figures = []
    for model in settings.models:
        name = get_model(model).name
        model_cases = [c for c in cases if c.model == name]
        figures += _figures.study_figures(model_cases, [e for e in evidence if e.model == name][0], directory, settings)

    findings = judge(evidence) if settings.trials > 0 else []
    elapsed = time.perf_counter() - start
    progress("writing report.md")
    report = _report.report_text(settings, findings, output_table, rules_table, mc_table, figures, sections, elapsed)
    write_atomic(os.path.join(directory, "report.md"), report, force=True)

    summary = {
        "seconds": elapsed,
        "settings": {k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(settings).items()},
        "cases": [
            {
                "model": c.model, "dof": c.dof, "before": c.before.as_dict(),
                "identified": c.problem.identified_names,
                "status": {m: c.status(m) for m in ("ls", "re", "tsvd")},
                # None where the method failed: its errors are no result.
                "after": {m: c.results[m].errors.as_dict() if c.has_result(m) else None for m in ("ls", "re", "tsvd")},
                "parameters": {m: c.results[m].parameter for m in ("re", "tsvd")},
                "rules": {m: {r: outcome._asdict() for r, outcome in c.comparison.grids[m].rules.items()}
                          for m in ("re", "tsvd")},
                "acceptable_range": {m: acceptable_range(c, m)._asdict() for m in ("re", "tsvd")},
            }
            for c in cases
        ],
        "findings": [dict(f._asdict(), share=f.share) for f in findings],
        "monte_carlo": {k: [s._asdict() for s in v] for k, v in monte_carlo_summary.items()},
    }
    from ..io.files import json_text

    write_atomic(os.path.join(directory, "summary.json"), json_text(summary), force=True)
    return Reproduction(cases, findings, monte_carlo_summary, elapsed, summary)
