"""Tables (CSV and markdown) and ``report.md`` of the study."""

import csv
import io
import os

import numpy as np

from ..io.files import write_atomic
from .._kinematics.manipulator import nominal_parameters_of
from .._calibration.methods import METHODS, RULES
from .._kinematics.parameters import flatten_parameters, parameter_names, parameter_units


def write_table(directory: str, name: str, header: list, rows: list) -> str:
    """Write ``name``.csv atomically; return the table as markdown."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    write_atomic(os.path.join(directory, f"{name}.csv"), out.getvalue(), force=True)
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _g(value, digits=4):
    if value is None:
        return "-"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return f"{value:.{digits}g}"


def parameter_table(manipulator):
    params = nominal_parameters_of(manipulator)
    flat, _ = flatten_parameters(params)
    return [[n, repr(float(v)), u] for n, v, u in zip(parameter_names(params), np.asarray(flat), parameter_units(params))]


def output_range_table(manipulator):
    rows = [[n, lo, hi, u] for n, u, (lo, hi) in zip(manipulator.task_names, manipulator.task_units, manipulator.output_range)]
    rows += [[f"stroke {n}", lo, hi, "m"] for n, (lo, hi) in zip(manipulator.actuator_names, manipulator.stroke)]
    return rows


def identified_table(case, chain_filter):
    """Rows ``name, unit, true error, true combined error, LS, RE, TSVD errors`` of one chain.

    Errors are deviations from nominal. "True combined" adds, to a base parameter's own true
    error, the true errors of the eliminated parameters it absorbs (with their coefficients):
    that is what an identification can recover.
    """
    manipulator = case.problem.manipulator
    nominal = np.asarray(flatten_parameters(nominal_parameters_of(manipulator))[0])
    true = np.asarray(flatten_parameters(case.true)[0])
    names = parameter_names(case.true)
    units = parameter_units(case.true)
    combined = (true - nominal).copy()
    six_dof_report = case.six_dof_identifiability
    for j, terms in zip(six_dof_report.eliminated_indices, six_dof_report.absorbed_by):
        for k, c in terms:
            combined[k] += c * (true[j] - nominal[j])
    identified = {
        m: np.asarray(flatten_parameters(case.results[m].identification.params)[0]) - nominal for m in METHODS
    }
    rows = []
    for i in case.identified:
        if not chain_filter(names[i]):
            continue
        rows.append([names[i], units[i], _g(true[i] - nominal[i]), _g(combined[i])]
                    + [_g(identified[m][i]) for m in METHODS])
    return rows


def output_error_rows(cases):
    rows = []
    for case in cases:
        before = case.before
        for method in METHODS:
            result = case.results[method]
            errors = result.errors
            grid = case.comparison.grids.get(method)
            missed = int(errors.n_failed)
            status = result.status + (f" ({missed} of {int(errors.n_targets)} targets missed)" if missed else "")
            usable = case.has_result(method)
            after = lambda value: _g(float(value) * 1e6) if usable else "-"  # noqa: E731
            rows.append([
                case.model, case.dof, method.upper(), status,
                _g(result.parameter), "-" if method == "ls" else "gcv",
                _g(float(before.max_position_error) * 1e6), after(errors.max_position_error),
                _g(float(before.mean_position_error) * 1e6), after(errors.mean_position_error),
                _g(float(before.max_tilt_error) * 1e6), after(errors.max_tilt_error),
                _g(float(before.max_spin_error) * 1e6), after(errors.max_spin_error),
                "-" if grid is None else _g(grid.optimum_value),
                "-" if grid is None else _g(grid.optimum_error * 1e6),
            ])
    return rows


OUTPUT_ERROR_HEADER = [
    "model", "dof", "method", "status", "parameter", "rule",
    "max pos before (um)", "max pos after (um)", "mean pos before (um)", "mean pos after (um)",
    "max tilt before (urad)", "max tilt after (urad)", "max spin before (urad)", "max spin after (urad)",
    "grid optimum", "optimum max pos (um)",
]


def rule_rows(cases):
    rows = []
    for case in cases:
        for method in ("re", "tsvd"):
            grid = case.comparison.grids[method]
            for rule in RULES:
                choice = grid.rules[rule]
                # The chosen value's identification did not converge, or its model missed targets.
                failed = not np.isfinite(choice.error)
                rows.append([case.model, case.dof, method.upper(), rule, _g(choice.value),
                             "failed" if failed else _g(choice.error * 1e6),
                             _g(grid.optimum_value), _g(grid.optimum_error * 1e6),
                             "-" if failed else _g(choice.ratio, 3)])
    return rows


RULE_HEADER = ["model", "dof", "method", "rule", "chosen", "max pos (um)", "grid optimum",
               "optimum max pos (um)", "ratio to optimum"]


def _cell(text: str) -> str:
    return text.replace("|", "/").replace("\n", " ")


def report_text(settings, findings, output_table, rules_table, mc_table, figures, sections, elapsed) -> str:
    """The text of ``report.md``."""
    models = ", ".join(settings.models)
    lines = [
        "# jaxcal reproduction of the reference study",
        "",
        f"Parameter identification of {models} by LS, RE (ridge) and TSVD, under 6-DOF and 5-DOF "
        "measurement, on simulated machines. All quantities in SI units unless a column says um or urad. "
        "Errors are reported as users see them: position (of the measured point), tilt (the angle between "
        "the achieved and the commanded tool axis, the platform normal) and spin (the rotation about it, "
        "which 5-DOF measurement does not see and which neither a spindle nor a solar panel needs).",
        "",
        "## Settings",
        "",
        f"- identification poses per case: {settings.n_poses}, sampled uniformly over the output range",
        f"- geometric errors: Gaussian, std {settings.length_error * 1e3:g} mm on lengths, "
        f"{settings.angle_error * 1e3:g} mrad on angles, on every complete parameter",
        f"- measurement noise: std {settings.position_std * 1e6:g} um, {settings.orientation_std:g} rad",
        f"- evaluation targets: a regular grid over the output range ({', '.join(f'{n} per axis for {m}' for m, n in settings.evaluation_points)})",
        f"- RE grid: {settings.ridge_grid_size} log-spaced mu in [1e-14, 1e2] (dimensionless); TSVD grid: every k",
        f"- findings judged over {settings.trials} realisations of errors and noise per case (the Monte Carlo; "
        f"the first is the tables' realisation); the acceptable ranges over the whole grids of "
        f"{settings.range_trials} of them",
        f"- seed {settings.seed}; run time {elapsed:.0f} s",
        "",
        "## Findings of the reference study, checked",
        "",
        "Each claim is checked in every realisation; the verdict comes from the 95 % Wilson interval of the "
        "share of realisations in which it held (holds: the interval lies above one half; does not hold: below; "
        "mixed: it straddles it). Failed identifications are counted, never averaged.",
        "",
        "| claim | verdict | held in | judged on | evidence | caveat |",
        "|---|---|---|---|---|---|",
        *[f"| {_cell(f.claim)} | **{f.verdict}** | {f.share} | {_cell(f.judged_on)} | {_cell(f.evidence)} | "
          f"{_cell(f.caveat) or '-'} |" for f in findings],
        "",
    ]
    if mc_table:
        lines += ["## Monte Carlo", "",
                  f"{settings.trials} realisations per case; maximum position and tilt errors after calibration over "
                  "the output range, median and 90th percentile over the runs that converged (RE and TSVD by GCV; "
                  "'-' where none did); "
                  "every run is in `monte_carlo.csv` (status, iterations, parameter, position, tilt and spin).",
                  "", mc_table, ""]
    lines += [
        "## Output errors before and after calibration (Tables 7-8), the tables' realisation",
        "",
        "RE and TSVD with the parameter chosen by GCV; *grid optimum*: the grid value with the smallest true "
        "maximum position error (known only in simulation). Where a model's nominal geometry hides parameters "
        "that a real machine shows (the tracker: its RU axes meet exactly), the identification runs in two "
        "stages (jaxcal.second_stage): the methods' numbers are those of the second.",
        "",
        output_table,
        "",
        "## Automatic choice of mu and k against the grid optimum",
        "",
        rules_table,
        "",
        "## Figures",
        "",
    ]
    for number, (name, caption) in enumerate(figures, start=1):
        lines += [f"![{name}]({name})", "", f"*Figure {number}.* {caption}", ""]
    lines += ["## Tables", "", *sections, ""]
    return "\n".join(lines)
