"""The reference study reproduced end to end: ``jaxcal reproduce`` (see :func:`reproduce`).

For each model and measurement (6- and 5-DOF): one realisation in full (the paper's tables:
LS, RE over its grid of mu and TSVD over every k, every parameter-choice rule, the figures),
the same grids for a few more realisations (the acceptable ranges of mu and k), and a Monte
Carlo over ``trials`` realisations of errors and noise (LS, RE and TSVD by GCV), over which
every finding of the paper is judged (:mod:`jaxcal.study._findings`).
"""

from ._cases import StudyCase, run_case, trial_keys
from ._comparison import MethodComparison, compare_methods
from ._findings import Finding, judge
from ._monte_carlo import MonteCarloSamples, monte_carlo, summarise
from ._reproduce import Reproduction, reproduce
from ._settings import STUDY_MODELS, StudySettings

__all__ = [
    "Finding",
    "MethodComparison",
    "MonteCarloSamples",
    "Reproduction",
    "STUDY_MODELS",
    "StudyCase",
    "StudySettings",
    "compare_methods",
    "judge",
    "monte_carlo",
    "reproduce",
    "run_case",
    "summarise",
    "trial_keys",
]
