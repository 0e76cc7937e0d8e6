"""The reference study reproduced end to end: ``jaxcal reproduce`` (see :func:`reproduce`)."""

import json
import os
import time
from typing import NamedTuple

import jax

from .._io import write_atomic
from .._kinematics import task_grid
from ..models import get_model
from . import _figures, _report
from ._cases import StudyCase, acceptable_range, run_case
from ._comparison import MethodComparison, compare_methods
from ._monte_carlo import MonteCarloSamples, monte_carlo, summarise
from ._settings import StudySettings

MODELS = ("3prs", "ru-pus-prs")
DOFS = (6, 5)


def _chain_filter(model):
    if model == "3prs":
        return lambda name: "[0]" in name
    return lambda name: name.startswith("prs_")


class Finding(NamedTuple):
    """One of the reference study's claims, as this run judges it."""

    claim: str
    verdict: str
    evidence: str


class Reproduction(NamedTuple):
    """Result of :func:`reproduce`: the cases, the findings, the Monte Carlo summaries
    (``{"model/dof": (MethodSummary, ...)}``), the run time (s) and ``summary`` (what
    ``summary.json`` holds)."""

    cases: list
    findings: list
    monte_carlo: dict
    seconds: float
    summary: dict


def reproduce(directory: str, settings: StudySettings = StudySettings(), progress=print) -> Reproduction:
    """Run the whole study and write its tables, figures, ``report.md`` and ``summary.json``
    into ``directory``."""
    os.makedirs(directory, exist_ok=True)
    start = time.perf_counter()
    cases = []
    sections = []
    for model in MODELS:
        manipulator = get_model(model)
        for dof in DOFS:
            t0 = time.perf_counter()
            cases.append(run_case(manipulator, dof, settings, progress))
            progress(f"{model}, {dof}-DOF: done in {time.perf_counter() - t0:.1f} s")

    progress("writing tables")
    for model in MODELS:
        manipulator = get_model(model)
        sections.append(f"### Nominal structure parameters of {model} (Tables 1-2)\n\n"
                        + _report.write_table(directory, f"table1_{model}_nominal_parameters",
                                              ["parameter", "value", "unit"], _report.parameter_table(manipulator)))
        sections.append(f"### Output range of {model} (Tables 3-4)\n\n"
                        + _report.write_table(directory, f"table3_{model}_output_range",
                                              ["coordinate", "lower", "upper", "unit"], _report.output_range_table(manipulator)))
    for case in cases:
        chain = "chain 0" if case.model == "3prs" else "the PRS chain"
        name = f"table5_{case.model}_{case.dof}dof_identified_parameters"
        sections.append(
            f"### Identified against true errors, {case.model}, {chain}, {case.dof}-DOF (Tables 5-6)\n\n"
            "Deviations from nominal, SI units. *true combined*: the true error plus the errors of "
            "the eliminated parameters this one absorbs: what identification can recover.\n\n"
            + _report.write_table(directory, name,
                                  ["parameter", "unit", "true", "true combined", "LS", "RE", "TSVD"],
                                  _report.identified_table(case, _chain_filter(case.model))))
    output_table = _report.write_table(directory, "table7_output_errors", _report.OUTPUT_ERROR_HEADER,
                                       _report.output_error_rows(cases))
    rules_table = _report.write_table(directory, "rules", _report.RULE_HEADER, _report.rule_rows(cases))

    progress("drawing figures")
    for model in MODELS:
        model_cases = [c for c in cases if c.model == model]
        _figures.error_against_parameter(model_cases, "re", os.path.join(directory, f"fig_{model}_error_vs_mu.png"))
        _figures.error_against_parameter(model_cases, "tsvd", os.path.join(directory, f"fig_{model}_error_vs_k.png"))
        _figures.iteration_histories(model_cases, os.path.join(directory, f"fig_{model}_iterations.png"))
        _figures.singular_spectra(model_cases, os.path.join(directory, f"fig_{model}_singular_values.png"))

    monte_carlo_summary = {}
    if settings.trials > 0:
        rows = []
        for model in MODELS:
            manipulator = get_model(model)
            targets = task_grid(manipulator, settings.points_for(model))
            for dof in DOFS:
                progress(f"{model}, {dof}-DOF: Monte Carlo over {settings.trials} trials "
                         f"({jax.device_count()} device(s)), one vmapped call")
                key = jax.random.fold_in(jax.random.PRNGKey(settings.seed + 1), dof * 1000 + len(model))
                samples = monte_carlo(manipulator, dof, settings, settings.trials, key, targets)
                summary = summarise(samples)
                monte_carlo_summary[f"{model}/{dof}"] = summary
                for values in summary:
                    method = values.name
                    rows.append([model, dof, method.upper() if method != "before" else "before",
                                 f"{values.median_m * 1e6:.4g}", f"{values.p90_m * 1e6:.4g}",
                                 values.failed_trials])
        mc_table = _report.write_table(directory, "monte_carlo",
                                       ["model", "dof", "method", "median max pos (um)", "p90 max pos (um)",
                                        "failed trials"], rows)
    elapsed = time.perf_counter() - start

    progress("writing report.md")
    findings = [Finding(*f) for f in _report.findings(cases)]
    lines = [
        "# jaxcal reproduction of the reference study",
        "",
        "Parameter identification of a 3-PRS machine-tool module and a 2-DOF RU-PUS-PRS solar "
        "tracker by LS, RE (ridge) and TSVD, under 6-DOF and 5-DOF measurement, on simulated "
        "machines. All quantities in SI units unless a column says um or urad.",
        "",
        "## Settings",
        "",
        f"- identification poses per case: {settings.n_poses}, sampled uniformly over the output range",
        f"- geometric errors: Gaussian, std {settings.length_error * 1e3:g} mm on lengths, "
        f"{settings.angle_error * 1e3:g} mrad on angles, on every complete parameter",
        f"- measurement noise: std {settings.position_std * 1e6:g} um, {settings.orientation_std:g} rad",
        f"- evaluation targets: a grid of {', '.join(f'{n} per axis ({m})' for m, n in settings.evaluation_points)} over the output range",
        f"- RE grid: {settings.ridge_grid_size} log-spaced mu in [1e-14, 1e2] (dimensionless); TSVD grid: every k",
        f"- seed {settings.seed}; run time {elapsed:.0f} s",
        "",
        "## Findings of the reference study, checked",
        "",
        "| claim | here | evidence |",
        "|---|---|---|",
        *[f"| {claim} | **{verdict}** | {evidence} |" for claim, verdict, evidence in findings],
        "",
        "## Output errors before and after calibration (Tables 7-8)",
        "",
        "RE and TSVD with the parameter chosen by GCV; *grid optimum*: the grid value with the "
        "smallest true maximum position error (known only in simulation).",
        "",
        output_table,
        "",
        "## Automatic choice of mu and k against the grid optimum",
        "",
        rules_table,
        "",
    ]
    if settings.trials > 0:
        lines += ["## Monte Carlo (beyond the paper)", "",
                  f"{settings.trials} realisations of errors and noise per case, in one vmapped call; "
                  "maximum position error after calibration (RE and TSVD by GCV).", "", mc_table, ""]
    lines += ["## Figures", ""]
    for model in MODELS:
        lines += [f"### {model}", "",
                  f"![error against mu](fig_{model}_error_vs_mu.png)",
                  f"![error against k](fig_{model}_error_vs_k.png)",
                  f"![iteration histories](fig_{model}_iterations.png)",
                  f"![singular values](fig_{model}_singular_values.png)", ""]
    lines += ["## Tables", "", *sections, ""]
    write_atomic(os.path.join(directory, "report.md"), "\n".join(lines), force=True)

    summary = {
        "seconds": elapsed,
        "settings": {k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(settings).items()},
        "cases": [
            {
                "model": c.model, "dof": c.dof, "before": c.before.as_dict(),
                "status": {m: c.status(m) for m in ("ls", "re", "tsvd")},
                "after": {m: c.results[m].errors.as_dict() for m in ("ls", "re", "tsvd")},
                "parameters": {m: c.results[m].parameter for m in ("re", "tsvd")},
                "rules": {m: {r: outcome._asdict() for r, outcome in c.comparison.grids[m].rules.items()}
                          for m in ("re", "tsvd")},
                "acceptable_range": {m: acceptable_range(c, m)._asdict() for m in ("re", "tsvd")},
            }
            for c in cases
        ],
        "findings": [f._asdict() for f in findings],
        "monte_carlo": {k: [s._asdict() for s in v] for k, v in monte_carlo_summary.items()},
    }
    write_atomic(os.path.join(directory, "summary.json"), json.dumps(summary, indent=2, default=float) + "\n", force=True)
    return Reproduction(cases, findings, monte_carlo_summary, elapsed, summary)


__all__ = [
    "Finding",
    "MethodComparison",
    "MonteCarloSamples",
    "Reproduction",
    "StudyCase",
    "StudySettings",
    "compare_methods",
    "monte_carlo",
    "reproduce",
    "run_case",
    "summarise",
]
