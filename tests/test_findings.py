"""The study's verdicts and the words that state them come from the same rule."""

import pytest

from jaxcal.study._findings import (
    combined_verdict,
    failure_mode_finding,
    smallest_error_finding,
    verdict,
)


@pytest.mark.parametrize(
    "wins, expected",
    [
        # The default run's counts: TSVD 28 of 96, RE 61: TSVD is not the most frequent winner.
        ({"ls": 7, "re": 61, "tsvd": 28}, "does not hold"),
        ({"ls": 10, "re": 20, "tsvd": 66}, "holds"),
        # More than a third, but not clearly ahead of RE: not yet a verdict.
        ({"ls": 2, "re": 45, "tsvd": 49}, "mixed"),
        # Most often, but not clearly more than a third.
        ({"ls": 30, "re": 29, "tsvd": 37}, "mixed"),
    ],
)
def test_tsvd_smallest_needs_both_more_than_a_third_and_more_often_than_the_next(wins, expected):
    finding = smallest_error_finding(wins)
    assert finding.verdict == expected
    assert (finding.count, finding.of) == (wins["tsvd"], sum(wins.values()))
    # The evidence states each part's own verdict, and the verdict is their combination.
    share = verdict(wins["tsvd"], sum(wins.values()), 1 / 3)
    rival = "re" if wins["re"] >= wins["ls"] else "ls"
    most = verdict(wins["tsvd"], wins["tsvd"] + wins[rival])
    assert f"more than a third: {share}" in finding.evidence and f"more often: {most}" in finding.evidence
    assert f"against {rival.upper()}, the next most frequent winner ({wins[rival]})" in finding.evidence
    assert finding.verdict == combined_verdict(share, most)


def test_combined_verdict():
    assert combined_verdict("holds", "holds") == "holds"
    assert combined_verdict("holds", "does not hold") == "does not hold"
    assert combined_verdict("mixed", "does not hold") == "does not hold"
    assert combined_verdict("holds", "mixed") == "mixed"


@pytest.mark.parametrize(
    "statuses, failed, claim, expected",
    [
        # The tracker: no run diverged, so the claim may not say "diverges".
        (["kinematics_failed"] * 12 + ["max_iterations"] * 12, 24,
         "LS loses its kinematics (forward kinematics fails)", "mixed"),
        (["max_iterations"] * 23 + ["diverged"], 24, "LS does not converge (max iterations)", "holds"),
        (["diverged"] * 20 + ["max_iterations"] * 4, 24, "LS diverges", "holds"),
    ],
)
def test_how_ls_fails_is_said_from_its_statuses(statuses, failed, claim, expected):
    finding = failure_mode_finding("m", statuses, failed)
    assert finding.claim == f"m: with 5-DOF measurement, {claim}"
    assert finding.verdict == expected
    if "diverged" not in statuses:
        assert "diverge" not in finding.claim
    for name in set(statuses):
        assert f"{statuses.count(name)} {name.replace('_', ' ')}" in finding.evidence


def test_failures_that_converged_are_counted_apart():
    finding = failure_mode_finding("m", ["max_iterations"] * 5, 8)
    assert (finding.count, finding.of) == (5, 8)
    assert "3 converged, but cut position or tilt by < 90 % or missed a target" in finding.evidence
    assert failure_mode_finding("m", [], 3) is None
