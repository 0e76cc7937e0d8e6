"""The reference study's findings, judged over many realisations of errors and noise.

Each claim is checked in every realisation of the Monte Carlo (and, for the acceptable ranges,
in the realisations whose whole grids were swept); it *holds in k of n*. The verdict comes
from the 95 % Wilson interval of the share k / n against a threshold (one half, unless a claim
says otherwise): **holds** when the whole interval lies above it, **does not hold** when below,
**mixed** otherwise. Two runs of different size (``--quick`` and the default) can then disagree
on a clear verdict only if one of them is wrong about a share that is not near the threshold.
Numbers over failed identifications are never medians: failures are counted.
"""

import math
from typing import NamedTuple

import numpy as np
from .._kinematics.manipulator import nominal_parameters_of

#: Share of an error cut that makes an identification "work" (the reference study's 90 %).
WORKS = 0.9
#: A grid value is "acceptable" when its true maximum position error is within this factor of
#: the grid optimum's.
ACCEPTABLE = 1.5


class Finding(NamedTuple):
    """One claim, as this run judges it.

    - `claim`: the reference study's claim.
    - `verdict`: ``"holds"``, ``"does not hold"`` or ``"mixed"`` (see the module docstring).
    - `count`, `of`: in how many realisations (or case-realisations) it held, of how many.
    - `judged_on`: what was measured.
    - `evidence`: the numbers behind the verdict.
    - `caveat`: what the verdict does not say (empty when nothing).
    """

    claim: str
    verdict: str
    count: int
    of: int
    judged_on: str
    evidence: str
    caveat: str = ""

    @property
    def share(self) -> str:
        return f"{self.count} of {self.of}"


def wilson_interval(k: int, n: int, z: float = 1.96):
    """The Wilson score interval ``(low, high)`` of a share ``k / n`` (95 % by default)."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def verdict(k: int, n: int, threshold: float = 0.5) -> str:
    """``"holds"``, ``"does not hold"`` or ``"mixed"`` for ``k`` of ``n`` (module docstring)."""
    low, high = wilson_interval(k, n)
    if low > threshold:
        return "holds"
    if high < threshold:
        return "does not hold"
    return "mixed"


def _interval_text(k, n) -> str:
    low, high = wilson_interval(k, n)
    return f"{k} of {n} (95 % interval {low * 100:.0f}-{high * 100:.0f} %)"


def _um(values) -> str:
    return f"{np.median(values) * 1e6:.3g} um (p90 {np.percentile(values, 90) * 1e6:.3g})" if len(values) else "-"


def _cut(before, after):
    return 1.0 - np.asarray(after) / np.asarray(before)


class Evidence(NamedTuple):
    """What the findings are judged on, for one model: ``samples`` (``{dof:
    MonteCarloSamples}``), ``ranges`` (``{dof: [GridComparison of "re" and "tsvd" per swept
    realisation]}``) and ``headline`` (``{dof: StudyCase}``, the tables' realisation)."""

    model: str
    samples: dict
    ranges: dict
    headline: dict


def combined_verdict(*verdicts: str) -> str:
    """The verdict of a claim that needs every part: holds when all hold, does not hold when
    any does not, mixed otherwise."""
    if all(v == "holds" for v in verdicts):
        return "holds"
    if any(v == "does not hold" for v in verdicts):
        return "does not hold"
    return "mixed"


#: How each failed status reads in a claim.
_FAILURE_WORDS = {"diverged": "diverges", "max_iterations": "does not converge (max iterations)",
                  "kinematics_failed": "loses its kinematics (forward kinematics fails)"}


def failure_mode_finding(model: str, statuses, failed: int) -> "Finding | None":
    """How LS fails: the most frequent failed status among the ``failed`` runs (``statuses``:
    the status names of the runs that did not converge), judged as a share of them against
    one half. None when nothing failed by a status (every failure converged, to a poor cut)."""
    statuses = np.asarray(statuses)
    if statuses.size == 0:
        return None
    names, counts = np.unique(statuses, return_counts=True)
    mode = str(names[int(np.argmax(counts))])
    k = int(np.max(counts))
    return Finding(
        f"{model}: with 5-DOF measurement, LS {_FAILURE_WORDS.get(mode, mode.replace('_', ' '))}",
        verdict(k, failed), k, failed,
        "the status of the failed LS runs (a failure is a run that did not converge or cut position or tilt by "
        "< 90 %); the claim names the most frequent",
        f"of {failed} failed runs: " + ", ".join(f"{c} {n.replace('_', ' ')}" for n, c in zip(names, counts))
        + (f"; {failed - statuses.size} converged, but cut position or tilt by < 90 % or missed a target"
           if failed > statuses.size else ""),
    )


def smallest_error_finding(wins: dict) -> "Finding":
    """"TSVD gives the smallest output error in many cases", from the count of cases each
    method won (``wins``: ``{"ls": n, "re": n, "tsvd": n}``): it holds when TSVD's share of the
    wins lies above a third (its share among three) *and* TSVD wins more often than the most
    frequent other winner (its share of the two against one half); each part's verdict as in
    :func:`verdict`, the claim's by :func:`combined_verdict`."""
    total = sum(wins.values())
    rival = max(("ls", "re"), key=lambda m: wins[m])
    share = verdict(wins["tsvd"], total, threshold=1 / 3)
    most = verdict(wins["tsvd"], wins["tsvd"] + wins[rival])
    return Finding(
        "TSVD gives the smallest output error in many cases",
        combined_verdict(share, most), wins["tsvd"], total,
        "which of LS, RE and TSVD (by GCV) has the smallest max position error, in every case and realisation "
        "(failed runs cannot win); holds when TSVD wins more than a third (its share among three) and more often "
        "than the next most frequent winner",
        f"TSVD smallest in {_interval_text(wins['tsvd'], total)} (more than a third: {share}); against "
        f"{rival.upper()}, the next most frequent winner ({wins[rival]}): TSVD in "
        f"{_interval_text(wins['tsvd'], wins['tsvd'] + wins[rival])} of the two's wins (more often: {most}); "
        f"RE {wins['re']}, LS {wins['ls']}",
    )


def _works(samples, method, dof):
    """Per trial: converged with every target reached, position cut >= WORKS (and, under
    5-DOF, tilt cut >= WORKS)."""
    before, after = samples.before, samples.errors[method]
    ok = samples.has_result(method) & (_cut(before.max_position_error, after.max_position_error) >= WORKS)
    if dof == 5:
        ok &= _cut(before.max_tilt_error, after.max_tilt_error) >= WORKS
    return ok & samples.simulation_ok


def _status_counts(samples, method) -> str:
    names, counts = np.unique(samples.status[method], return_counts=True)
    return ", ".join(f"{c} {n.replace('_', ' ')}" for n, c in zip(names, counts))


def _far_parameters(case, method, limit: float = 10.0) -> str:
    """The headline case's identified parameters farther from the truth than ``limit`` x the
    simulated error std, and the weakest direction they move along."""
    from .._kinematics.parameters import flatten_parameters, parameter_names, parameter_units

    problem = case.problem
    identification = case.results[method].identification
    index = np.asarray(problem.identified)
    nominal = np.asarray(flatten_parameters(nominal_parameters_of(problem.manipulator))[0])[index]
    identified = np.asarray(flatten_parameters(identification.params)[0])[index] - nominal
    true = np.asarray(flatten_parameters(case.true)[0])[index] - nominal
    units = np.asarray(parameter_units(case.true))[index]
    names = np.asarray(parameter_names(case.true))[index]
    std = np.where(units == "m", 1e-4, 1e-3)
    far = np.flatnonzero(np.abs(identified - true) > limit * std)
    if far.size == 0:
        return ""
    worst = far[np.argsort(-np.abs(identified - true)[far] / std[far])][:3]
    scale = lambda v, u: f"{v * 1e3:+.3g} {'mm' if u == 'm' else 'mrad'}"  # noqa: E731
    listed = ", ".join(f"{names[i]} {scale(identified[i], units[i])} (true {scale(true[i], units[i])})" for i in worst)
    s = np.asarray(identification.final.singular_values)
    return (f"{method.upper()} ({case.model} {case.dof}-DOF, the tables' realisation) identifies {listed}: far "
            f"from the truth along the weakest direction (singular value {s[-1] / s[0]:.2g} of the largest), "
            "which moves the outputs little; the outputs, not these parameters, are what it got right")


def judge(evidence: list) -> list:
    """Every finding of the reference study over ``evidence`` (one :class:`Evidence` per model)."""
    findings = []
    for model_evidence in evidence:
        model, samples = model_evidence.model, model_evidence.samples
        if 6 in samples:
            s6 = samples[6]
            ok = _works(s6, "ls", 6)
            errors = np.asarray(s6.errors["ls"].max_position_error)[s6.has_result("ls")]
            far = _far_parameters(model_evidence.headline[6], "ls") if 6 in model_evidence.headline else ""
            findings.append(Finding(
                f"{model}: LS works with 6-DOF measurement", verdict(int(ok.sum()), ok.size), int(ok.sum()), ok.size,
                "convergence and the max position error over the output range (cut by >= 90 %)",
                f"LS converged and cut the error by >= 90 % in {_interval_text(int(ok.sum()), ok.size)}; "
                f"status: {_status_counts(s6, 'ls')}; max position error after, converged runs: {_um(errors)}; "
                f"before: {_um(np.asarray(s6.before.max_position_error))}",
                far,
            ))
        if 5 in samples:
            s5 = samples[5]
            failed = ~_works(s5, "ls", 5)
            spin = np.asarray(s5.errors["ls"].max_spin_error)[s5.has_result("ls")]
            findings.append(Finding(
                f"{model}: LS fails with 5-DOF measurement", verdict(int(failed.sum()), failed.size),
                int(failed.sum()), failed.size,
                "convergence, and position and tilt (the tool axis) over the output range; spin is not "
                "measured under 5-DOF and not judged",
                f"LS failed (did not converge, or cut position or tilt by < 90 %) in "
                f"{_interval_text(int(failed.sum()), failed.size)}; status: {_status_counts(s5, 'ls')} "
                "(diverged and did not converge are counted apart: a run at max_iterations did not diverge); "
                f"spin error of the converged runs {np.median(spin) * 1e6:.3g} urad median" if spin.size else
                f"LS failed in {_interval_text(int(failed.sum()), failed.size)}; status: {_status_counts(s5, 'ls')}",
            ))
            status = np.asarray(s5.status["ls"])
            how = failure_mode_finding(model, status[failed & (status != "converged")], int(failed.sum()))
            if how is not None:
                findings.append(how)
        both = [d for d in (6, 5) if d in samples]
        if both:
            ok = np.logical_and.reduce([_works(samples[d], m, d) for d in both for m in ("re", "tsvd")])
            details = "; ".join(
                f"{d}-DOF: RE {int(_works(samples[d], 're', d).sum())}, TSVD {int(_works(samples[d], 'tsvd', d).sum())} "
                f"of {samples[d].simulation_ok.size} (TSVD after: {_um(np.asarray(samples[d].errors['tsvd'].max_position_error))})"
                for d in both
            )
            findings.append(Finding(
                f"{model}: RE and TSVD work with 6- and 5-DOF measurement", verdict(int(ok.sum()), ok.size),
                int(ok.sum()), ok.size,
                "each with its parameter chosen by GCV: convergence, position cut >= 90 % (and tilt under 5-DOF)",
                f"all four worked in {_interval_text(int(ok.sum()), ok.size)}; per method: {details}",
                "; ".join(filter(None, (_far_parameters(model_evidence.headline[6], m) for m in ("re", "tsvd"))))
                if 6 in model_evidence.headline else "",
            ))
    wins = {"ls": 0, "re": 0, "tsvd": 0}
    for model_evidence in evidence:
        for s in model_evidence.samples.values():
            errors = np.stack([np.where(s.has_result(m), np.asarray(s.errors[m].max_position_error), np.inf)
                               for m in ("ls", "re", "tsvd")])
            for column in errors.T[np.isfinite(errors.T).any(axis=1)]:
                wins[("ls", "re", "tsvd")[int(np.argmin(column))]] += 1
    findings.append(smallest_error_finding(wins))
    tsvd_fraction, re_fraction, gcv_good, ranges_total, widths = [], [], 0, 0, []
    for model_evidence in evidence:
        for dof, grids in model_evidence.ranges.items():
            for pair in grids:
                tsvd, ridge = pair["tsvd"], pair["re"]
                t = tsvd.max_position_error <= ACCEPTABLE * tsvd.optimum_error
                r = ridge.max_position_error <= ACCEPTABLE * ridge.optimum_error
                tsvd_fraction.append(t.mean())
                re_fraction.append(r.mean())
                gcv_good += int(ridge.rules["gcv"].ratio <= ACCEPTABLE)
                ranges_total += 1
                k = tsvd.grid[t]
                mu = ridge.grid[r]
                widths.append(f"{model_evidence.model} {dof}-DOF: k in [{k.min()}, {k.max()}] of {tsvd.grid.size}, "
                              f"mu over {np.log10(mu.max() / mu.min()):.1f} of "
                              f"{np.log10(ridge.grid.max() / ridge.grid.min()):.0f} decades")
    wider = int(np.sum(np.asarray(tsvd_fraction) > np.asarray(re_fraction)))
    findings.append(Finding(
        "TSVD's parameter has a wide acceptable range; RE's must be found by trial and error",
        verdict(wider, ranges_total), wider, ranges_total,
        f"the share of each grid (every k; mu log-spaced) whose true max position error is within {ACCEPTABLE}x "
        "of the grid optimum, in the realisations whose grids were swept; and how often GCV finds RE's mu "
        "without trial and error",
        f"TSVD's acceptable share larger than RE's in {_interval_text(wider, ranges_total)}; median acceptable "
        f"share: TSVD {np.median(tsvd_fraction) * 100:.0f} % of its k, RE {np.median(re_fraction) * 100:.0f} % of "
        f"its decades ({'; '.join(widths[:4])}{'; ...' if len(widths) > 4 else ''}); GCV chose mu within "
        f"{ACCEPTABLE}x of the RE optimum in {gcv_good} of {ranges_total}",
    ))
    return findings
