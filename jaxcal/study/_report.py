"""Tables (CSV and markdown) and ``report.md`` of the study."""

import csv
import io
import os

import numpy as np

from .._io import write_atomic
from .._methods import METHODS, RULES
from .._parameters import flatten_parameters, parameter_names, parameter_units
from ._cases import acceptable_range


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
    params = manipulator.nominal_parameters()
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
    nominal = np.asarray(flatten_parameters(manipulator.nominal_parameters())[0])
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
            rows.append([
                case.model, case.dof, method.upper(), result.status,
                _g(result.parameter), "-" if method == "ls" else "gcv",
                _g(float(before.max_position_error) * 1e6), _g(float(errors.max_position_error) * 1e6),
                _g(float(before.mean_position_error) * 1e6), _g(float(errors.mean_position_error) * 1e6),
                _g(float(before.max_orientation_error) * 1e6), _g(float(errors.max_orientation_error) * 1e6),
                "-" if grid is None else _g(grid.optimum_value),
                "-" if grid is None else _g(grid.optimum_error * 1e6),
            ])
    return rows


OUTPUT_ERROR_HEADER = [
    "model", "dof", "method", "status", "parameter", "rule",
    "max pos before (um)", "max pos after (um)", "mean pos before (um)", "mean pos after (um)",
    "max ori before (urad)", "max ori after (urad)", "grid optimum", "optimum max pos (um)",
]


def rule_rows(cases):
    rows = []
    for case in cases:
        for method in ("re", "tsvd"):
            grid = case.comparison.grids[method]
            for rule in RULES:
                choice = grid.rules[rule]
                rows.append([case.model, case.dof, method.upper(), rule, _g(choice.value),
                             _g(choice.error * 1e6), _g(grid.optimum_value), _g(grid.optimum_error * 1e6),
                             _g(choice.ratio, 3)])
    return rows


RULE_HEADER = ["model", "dof", "method", "rule", "chosen", "max pos (um)", "grid optimum",
               "optimum max pos (um)", "ratio to optimum"]


def findings(cases) -> list:
    """The reference study's findings, each checked against this run: (claim, verdict, evidence)."""
    by = {(c.model, c.dof): c for c in cases}
    out = []

    def error(case, method):
        return float(case.results[method].errors.max_position_error)

    def cut(case, method):
        return 1.0 - error(case, method) / float(case.before.max_position_error)

    for model in sorted({c.model for c in cases}):
        six, five = by.get((model, 6)), by.get((model, 5))
        if six:
            ok = six.status("ls") == "converged" and cut(six, "ls") >= 0.9
            out.append((f"{model}: LS works with 6-DOF measurement", "holds" if ok else "does not hold",
                        f"LS {six.status('ls')}, max position error cut by {cut(six, 'ls') * 100:.1f} %"))
        if five:
            ls = five.results["ls"].errors
            best = min(error(five, m) for m in ("re", "tsvd"))
            worse_orientation = float(ls.max_orientation_error) > float(five.before.max_orientation_error)
            failed = five.status("ls") != "converged" or worse_orientation or error(five, "ls") > 2.0 * best
            out.append((f"{model}: LS fails (diverges) with 5-DOF measurement",
                        "holds" if failed else "does not hold",
                        f"LS {five.status('ls')} (condition number at the start "
                        f"{float(five.results['ls'].identification.initial.condition_number):.2g}); "
                        f"max orientation error {float(five.before.max_orientation_error) * 1e3:.3g} mrad "
                        f"before, {float(ls.max_orientation_error) * 1e3:.3g} mrad after; max position error "
                        f"{error(five, 'ls') * 1e6:.3g} um against {best * 1e6:.3g} um for the "
                        "better of RE and TSVD"))
        both = [c for c in (six, five) if c]
        ok = all(c.status(m) == "converged" and cut(c, m) >= 0.9 for c in both for m in ("re", "tsvd"))
        evidence = "; ".join(f"{c.dof}-DOF: RE {cut(c, 're') * 100:.1f} %, TSVD {cut(c, 'tsvd') * 100:.1f} %" for c in both)
        out.append((f"{model}: RE and TSVD work with 6- and 5-DOF measurement", "holds" if ok else "does not hold",
                    "max position error cut by " + evidence))
    tsvd_best = [c for c in cases if error(c, "tsvd")
                 <= min(error(c, m) for m in ("ls", "re") if c.status(m) == "converged" or m == "re")]
    out.append(("TSVD gives the smallest output error in many cases",
                "holds" if len(tsvd_best) >= len(cases) / 2 else "does not hold",
                f"TSVD smallest (with GCV choosing k and mu) in {len(tsvd_best)} of {len(cases)} cases: "
                + ", ".join(f"{c.model} {c.dof}-DOF" for c in tsvd_best)))
    widths = []
    for c in cases:
        re_range, tsvd_range = acceptable_range(c, "re"), acceptable_range(c, "tsvd")
        widths.append(f"{c.model} {c.dof}-DOF: mu over {re_range.decades:.1f} decades "
                      f"({re_range.count}/{re_range.of} grid values), k in [{tsvd_range.lowest}, "
                      f"{tsvd_range.highest}] ({tsvd_range.count}/{tsvd_range.of})")
    out.append(("TSVD's parameter has a wide acceptable range; RE's must be found by trial and error",
                "see evidence", "values within 1.5x of the grid optimum: " + "; ".join(widths)
                + ". GCV, which needs no trial and error, is within "
                + ", ".join(f"{c.comparison.grids['re'].rules['gcv'].ratio:.2f}x" for c in cases)
                + " of the RE optimum"))
    return out
