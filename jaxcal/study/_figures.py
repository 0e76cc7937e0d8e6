"""Figures of the study (PNG; errors in um, parameters as given).

Figures are built as ``matplotlib.figure.Figure`` objects, not through ``pyplot``, so that
importing jaxcal never changes the user's matplotlib backend (a notebook keeps its inline one).
"""

import io

import numpy as np
from matplotlib.figure import Figure

from .._io import write_atomic
from .._methods import RULES

_MARKERS = {"gcv": "o", "lcurve": "s", "discrepancy": "^", "holdout": "D"}


def _subplots(ncols, figsize):
    figure = Figure(figsize=figsize)
    return figure, figure.subplots(1, ncols, squeeze=False)


def _save(figure, path):
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, dpi=110, format="png")
    write_atomic(path, buffer.getvalue(), force=True)


def error_against_parameter(cases, method: str, path: str) -> None:
    """Max position error after calibration against mu (RE) or k (TSVD), per DOF, with the
    rules' choices marked (the reference study's Figs. 6, 8, 10 and 11)."""
    figure, axes = _subplots(len(cases), (5.2 * len(cases), 4))
    for axis, case in zip(axes[0], cases):
        comparison = case.comparison.grids[method]
        grid, errors = comparison.grid, comparison.max_position_error * 1e6
        axis.plot(grid, np.where(np.isfinite(errors), errors, np.nan), "-", color="C0", label="after calibration")
        for rule in RULES:
            index = comparison.rules[rule].index
            axis.plot(grid[index], errors[index], _MARKERS[rule], mfc="none", ms=9, label=rule)
        best = comparison.optimum
        axis.plot(grid[best], errors[best], "*", color="k", ms=10, label="grid optimum")
        if method == "re":
            axis.set_xscale("log")
        axis.set_yscale("log")
        axis.set_xlabel("ridge parameter mu (dimensionless)" if method == "re" else "truncation rank k")
        axis.set_ylabel("max position error (um)")
        axis.set_title(f"{case.model}, {case.dof}-DOF (before: {float(case.before.max_position_error) * 1e6:.0f} um)")
        axis.grid(True, which="both", alpha=0.3)
    axes[0][0].legend(fontsize=8)
    _save(figure, path)


def iteration_histories(cases, path: str) -> None:
    """Weighted residual norm per iteration, LS / RE / TSVD (the study's Figs. 7 and 9)."""
    figure, axes = _subplots(len(cases), (5.2 * len(cases), 4))
    for axis, case in zip(axes[0], cases):
        for method in ("ls", "re", "tsvd"):
            identification = case.results[method].identification
            history = np.asarray(identification.residual_history)
            axis.semilogy(np.arange(history.size), history, "o-", ms=3,
                          label=f"{method.upper()} ({case.status(method)})")
        axis.set_xlabel("iteration")
        axis.set_ylabel("weighted residual norm")
        axis.set_title(f"{case.model}, {case.dof}-DOF")
        axis.grid(True, which="both", alpha=0.3)
        axis.legend(fontsize=8)
    _save(figure, path)


def singular_spectra(cases, path: str) -> None:
    """Singular values of the column-normalised identification Jacobian, 6- against 5-DOF."""
    figure, axes = _subplots(1, (6, 4))
    axis = axes[0][0]
    for case in cases:
        s = case.identifiability.singular_values
        s = s / s[0]
        axis.semilogy(np.arange(1, s.size + 1), np.maximum(s, 1e-18), "o-", ms=3,
                      label=f"{case.model}, {case.dof}-DOF (rank {case.identifiability.rank})")
    axis.axhline(1e-8, color="k", ls="--", lw=0.8, label="rank tolerance")
    axis.set_xlabel("index")
    axis.set_ylabel("singular value / largest")
    axis.grid(True, which="both", alpha=0.3)
    axis.legend(fontsize=8)
    _save(figure, path)
