"""Figures of the study (PNG; errors in um, parameters as given), each with its caption.

Figures are built as ``matplotlib.figure.Figure`` objects, not through ``pyplot``, so that
importing jaxcal never changes the user's matplotlib backend (a notebook keeps its inline one).
"""

import io
import os

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from ..io.files import write_atomic
from .._calibration.identify import status_names
from .._calibration.methods import RULES

#: A converged run whose weighted residual ends above this multiple of its start is drawn as
#: over-regularised (on the tracker: TSVD with k of 19-21 against 29-32, 3-4x).
OVER_REGULARISED = 2.0
_MARKERS = {"gcv": "o", "lcurve": "s", "discrepancy": "^", "holdout": "D"}
#: Each method its own colour, marker and line style, so that curves lying on top of each
#: other stay distinguishable.
_STYLE = {"ls": ("C3", "o", "-"), "re": ("C0", "s", "--"), "tsvd": ("C2", "^", ":")}


def _subplots(ncols, figsize):
    figure = Figure(figsize=figsize)
    return figure, figure.subplots(1, ncols, squeeze=False)


def _save(figure, path):
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, dpi=110, format="png")
    write_atomic(path, buffer.getvalue(), force=True)


def error_against_parameter(cases, method: str, path: str, settings) -> str:
    """Max position error after calibration against mu (RE) or k (TSVD), per DOF, with the
    rules' choices marked (the reference study's Figs. 6, 8, 10 and 11). Returns the caption."""
    figure, axes = _subplots(len(cases), (5.4 * len(cases), 5.6))
    notes = []
    for axis, case in zip(axes[0], cases):
        comparison = case.comparison.grids[method]
        grid, errors = comparison.grid, comparison.max_position_error * 1e6
        finite = np.isfinite(errors)
        # A run that converged to more than OVER_REGULARISED times the residual it started from
        # (a truncation or ridge too strong for the problem): its error is a result, but it
        # explains the data worse than its start; drawn apart, at its error.
        sweep = comparison.sweep
        ratio = np.asarray(sweep.final_residual_norm) / np.asarray(sweep.initial_residual_norm)
        rose = finite & (ratio > OVER_REGULARISED)
        shown = np.where(finite & ~rose, errors, np.nan)  # gaps where a run failed
        axis.plot(grid, shown, "-", color="C0", label="after calibration (converged)")
        if rose.any():
            axis.plot(grid[rose], errors[rose], "v", color="C1", ms=6, mfc="none",
                      label=f"converged, residual > {OVER_REGULARISED:g}x its start (over-regularised)")
            notes.append(f"{case.dof}-DOF: {int(rose.sum())} grid values converged to more than "
                         f"{OVER_REGULARISED:g} times the weighted residual they started from, over-regularised "
                         "(drawn apart, at their error)")
        level = 2.0 * np.max(errors[finite]) if finite.any() else 1.0  # failures: above every error
        status = status_names(comparison.sweep.status)
        missed = np.asarray(comparison.errors.n_failed)
        for mask, marker, label in (
            ((status == "diverged") | (status == "kinematics_failed"), "x", "diverged / kinematics failed"),
            (status == "max_iterations", "+", "did not converge (max iterations)"),
            ((status == "converged") & ~finite, "1",
             f"converged, but its model misses targets (up to {int(missed.max())} of {case.targets.shape[0]})"),
        ):
            if mask.any():
                axis.plot(grid[mask], np.full(mask.sum(), level), marker, color="C3", ms=8, label=label)
                notes.append(f"{case.dof}-DOF: {int(mask.sum())} grid values {label} (marked at the top, no error shown)")
        if method == "tsvd":
            rank = int(comparison.curves.numerical_rank)
            if rank < grid.max():
                axis.axvspan(rank + 0.5, grid.max() + 0.5, color="0.85", label=f"k > numerical rank {rank}")
                notes.append(f"{case.dof}-DOF: k above the numerical rank at the start ({rank}) keeps rounding "
                             "noise; no rule may choose it (shaded)")
        for rule in RULES:
            index = comparison.rules[rule].index
            if finite[index]:
                axis.plot(grid[index], errors[index], _MARKERS[rule], mfc="none", ms=9, label=rule)
            else:  # its choice has no error to show: marked with the failures, at the top
                axis.plot(grid[index], level, _MARKERS[rule], mfc="none", ms=9, color="C3",
                          label=f"{rule} (its choice failed)")
        best = comparison.optimum
        axis.plot(grid[best], errors[best], "*", color="k", ms=10, label="grid optimum")
        if method == "re":
            axis.set_xscale("log")
        else:
            axis.xaxis.set_major_locator(MaxNLocator(integer=True))
        axis.set_yscale("log")
        axis.set_xlabel("ridge parameter mu (dimensionless)" if method == "re" else "truncation rank k")
        axis.set_ylabel("max position error after (um)")
        axis.set_title(f"{case.model}, {case.dof}-DOF: max position error against "
                       f"{'mu' if method == 're' else 'k'}\n(before: {float(case.before.max_position_error) * 1e6:.0f} um; "
                       f"{case.problem.n_identified} parameters)", fontsize=9)
        axis.grid(True, which="both", alpha=0.3)
        axis.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2)  # below: no data hidden
    _save(figure, path)
    what = "ridge parameter mu" if method == "re" else "truncation rank k"
    return (f"Maximum position error over the output range ({cases[0].targets.shape[0]} targets) after "
            f"calibration, against the {what}, for the realisation of the tables ({settings.n_poses} poses, seed "
            f"{settings.seed}); markers: each rule's choice, star: the grid optimum. " + "; ".join(notes))


def iteration_histories(cases, path: str, settings) -> str:
    """Weighted residual norm per iteration, LS / RE / TSVD (the study's Figs. 7 and 9)."""
    figure, axes = _subplots(len(cases), (5.4 * len(cases), 4.2))
    for axis, case in zip(axes[0], cases):
        for method in ("ls", "re", "tsvd"):
            identification = case.results[method].identification
            history = np.asarray(identification.residual_history)
            colour, marker, style = _STYLE[method]
            axis.semilogy(np.arange(history.size), history, marker=marker, linestyle=style, color=colour,
                          ms=5, mfc="none", label=f"{method.upper()} ({case.status(method).replace('_', ' ')})")
        axis.xaxis.set_major_locator(MaxNLocator(integer=True))
        axis.set_xlabel("update")
        axis.set_ylabel("weighted residual norm (dimensionless)")
        axis.set_title(f"{case.model}, {case.dof}-DOF: residual norm per update", fontsize=9)
        axis.grid(True, which="both", alpha=0.3)
        axis.legend(fontsize=7)
    _save(figure, path)
    return ("Weighted residual norm (each row divided by its noise std) at each accepted iterate, for LS, RE "
            "and TSVD (their parameters by GCV), the tables' realisation; curves that lie on top of each other are "
            "told apart by marker and line style; a curve ends where the identification stopped.")


def singular_spectra(cases, path: str, settings) -> str:
    """Singular values of the column-normalised identification Jacobian, 6- against 5-DOF."""
    figure, axes = _subplots(1, (6.5, 4.2))
    axis = axes[0][0]
    for case, (colour, marker, style) in zip(cases, (_STYLE["re"], _STYLE["tsvd"])):
        s = case.identifiability.singular_values
        s = s / s[0]
        axis.semilogy(np.arange(1, s.size + 1), np.maximum(s, 1e-18), marker=marker, linestyle=style, color=colour,
                      ms=4, label=f"{case.dof}-DOF (rank {case.identifiability.rank} of {s.size})")
    axis.axhline(1e-8, color="k", ls="--", lw=0.8, label="rank tolerance 1e-8")
    axis.xaxis.set_major_locator(MaxNLocator(integer=True))
    axis.set_xlabel("index")
    axis.set_ylabel("singular value / largest")
    axis.set_title(f"{cases[0].model}: singular values of the identification Jacobian\n(all {s.size} parameters, "
                   f"nominal geometry, {settings.n_poses} random poses)", fontsize=9)
    axis.grid(True, which="both", alpha=0.3)
    axis.legend(fontsize=8)
    _save(figure, path)
    return ("Singular values of the weighted, column-normalised identification Jacobian of the complete "
            f"parameter set at the nominal geometry ({settings.n_poses} random poses), 6- against 5-DOF "
            "measurement of the same poses; below the dashed line they count as zero.")


def monte_carlo_distributions(evidence, path: str, settings) -> str:
    """The distribution over the realisations of the max position and tilt errors after
    calibration, per method and DOF; failed runs are counted, not plotted."""
    figure, axes = _subplots(2, (11, 4.2))
    labels, position, tilt, failed = [], [], [], []
    for dof, samples in sorted(evidence.samples.items(), reverse=True):
        for method in samples.methods:
            ok = samples.has_result(method)
            labels.append(f"{method.upper()}\n{dof}-DOF")
            position.append(np.asarray(samples.errors[method].max_position_error)[ok] * 1e6)
            tilt.append(np.asarray(samples.errors[method].max_tilt_error)[ok] * 1e6)
            failed.append(int((~ok).sum()))
    runs = len(ok)
    for axis, values, what in ((axes[0][0], position, "max position error (um)"),
                               (axes[0][1], tilt, "max tilt error (urad)")):
        shown = [v if v.size else np.array([np.nan]) for v in values]
        axis.boxplot(shown, showfliers=True)
        axis.set_xticks(np.arange(1, len(labels) + 1), labels, fontsize=7)
        axis.set_yscale("log")
        axis.set_ylabel(what + " after")
        for i, count in enumerate(failed):
            if count:
                axis.annotate(f"{count} of {runs}\nfailed", (i + 1, 0.5), xycoords=("data", "axes fraction"),
                              ha="center", va="center", fontsize=7, color="C3")
        axis.grid(True, which="both", alpha=0.3)
    trials = next(iter(evidence.samples.values())).simulation_ok.size
    axes[0][0].set_title(f"{evidence.model}: max position error over {trials} realisations", fontsize=9)
    axes[0][1].set_title(f"{evidence.model}: max tilt error (tool axis) over {trials} realisations", fontsize=9)
    _save(figure, path)
    return (f"Distribution over {trials} realisations of errors and noise of the maximum position error and the "
            "maximum tilt error (the angle between the achieved and the commanded tool axis) over the output range "
            "after calibration, RE and TSVD with GCV; boxes over the runs that converged, failed runs counted where their box would be.")


def study_figures(cases, evidence, directory: str, settings) -> list:
    """Every figure of one model: ``[(file name, caption), ...]``."""
    model = cases[0].model
    out = []
    for stem, draw in (("error_vs_mu", lambda p: error_against_parameter(cases, "re", p, settings)),
                       ("error_vs_k", lambda p: error_against_parameter(cases, "tsvd", p, settings)),
                       ("iterations", lambda p: iteration_histories(cases, p, settings)),
                       ("singular_values", lambda p: singular_spectra(cases, p, settings))):
        name = f"fig_{model}_{stem}.png"
        out.append((name, draw(os.path.join(directory, name))))
    if evidence.samples:
        name = f"fig_{model}_monte_carlo.png"
        out.append((name, monte_carlo_distributions(evidence, os.path.join(directory, name), settings)))
    return out
