"""How many poses to measure: the predicted error after calibration against the plan's size.

For each size N of a grid, the exchange plan of N poses (:func:`jaxcal.design.exchange_plan`,
for D) and ``random`` random plans of N poses, each judged by
:func:`jaxcal.design.estimator_error` for the estimator that will be run: the median over the
sampled machines of the max position error over the targets. The answer is the smallest N of
the grid whose exchange plan's predicted median reaches the target error (and the same for the
random plans' median, what measuring N random poses would give).
"""

import dataclasses

import jax
import numpy as np

from .._core.errors import JaxcalInputError
from ._design_problem import DesignProblem
from ._estimator_error import ESTIMATORS, estimator_errors
from ._plans import random_plans
from ._selection import exchange_plan


@dataclasses.dataclass(frozen=True, eq=False)
class PlanSize:
    """Result of :func:`plan_size` (S sizes), on the host (a plain dataclass: no pytree).

    **Fields:** `sizes` (S,) the plan sizes N tried; `exchange` (S,) the predicted median max
    position error (m) of the exchange plan of each size, `exchange_p90` (S,) its 90th
    percentile; `random` (S,) the median over the random plans of their predicted medians (m);
    `target_error` (m); `exchange_poses` and `random_poses` the smallest N reaching it (None
    where no size of the grid does); `method`.
    """

    sizes: np.ndarray
    exchange: np.ndarray
    exchange_p90: np.ndarray
    random: np.ndarray
    target_error: float
    exchange_poses: object
    random_poses: object
    method: str


def size_grid(problem: DesignProblem, max_poses: int = None) -> np.ndarray:
    """The plan sizes :func:`plan_size` tries: from the fewest poses that can determine the
    identified set, growing by about 20 % a step, to ``max_poses`` (six times that fewest)."""
    least = problem.minimum_poses
    top = 6 * least if max_poses is None else max_poses
    if isinstance(top, bool) or not isinstance(top, (int, np.integer)) or top < least:
        raise JaxcalInputError(f"max_poses must be a whole number >= {least} (the fewest poses), got {top!r}")
    sizes, n = [], float(least)
    while round(n) <= top:
        sizes.append(int(round(n)))
        n = max(n * 1.2, n + 1)
    return np.array(sorted(set(sizes)))


def plan_size(problem: DesignProblem, target_error: float, key, method: str = "tsvd", max_poses: int = None,
              random: int = 8, samples: int = 1000) -> PlanSize:
    """Predicted error against N and the N that reaches ``target_error`` (m; see the module
    docstring). ``key`` draws the random plans and the sampled machines; ``method`` is the
    estimator (:data:`jaxcal.design.ESTIMATORS`, at its expected-GCV parameter); ``random``
    random plans per size (8); ``samples`` machines per prediction (1000)."""
    if not (isinstance(target_error, (int, float)) and not isinstance(target_error, bool) and target_error > 0):
        raise JaxcalInputError(f"the target error must be a positive number (m), got {target_error!r}")
    if method not in ESTIMATORS:
        raise JaxcalInputError(f"unknown estimator {method!r}; known: {', '.join(ESTIMATORS)}")
    if isinstance(random, bool) or not isinstance(random, (int, np.integer)) or random < 1:
        raise JaxcalInputError(f"random must be a whole number >= 1, got {random!r}")
    sizes = size_grid(problem, max_poses)
    plans_key, machines_key = jax.random.split(key)
    exchange, exchange_p90, typical = [], [], []
    for n in sizes:
        n = int(n)
        drawn = np.asarray(random_plans(problem.manipulator, jax.random.fold_in(plans_key, n), random, n))
        plans = np.concatenate([np.asarray(exchange_plan(problem, n, "d").tasks)[None], drawn])
        predictions = estimator_errors(problem, plans, method, key=machines_key, samples=samples)
        exchange.append(predictions[0].median_max_position)
        exchange_p90.append(predictions[0].p90_max_position)
        typical.append(float(np.median([p.median_max_position for p in predictions[1:]])))
    exchange, typical = np.array(exchange), np.array(typical)

    def first(values):
        reached = np.flatnonzero(values <= target_error)
        return None if reached.size == 0 else int(sizes[reached[0]])

    return PlanSize(sizes, exchange, np.array(exchange_p90), typical, float(target_error), first(exchange),
                    first(typical), method)
