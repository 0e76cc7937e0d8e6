"""Held-out poses for validation: interior poses, away from the plan, to measure besides it.

A plan's poses sit mostly on the limits of the output range, where the parameters are best
seen; whether the calibrated model is right *between* them is checked at poses it was not
calibrated on. :func:`holdout_poses` chooses ``count`` of them among the candidate poses of the
interior, every task coordinate at least ``interior`` of its range from both limits, by
farthest-point selection (greedy maximin): each next pose is the admissible candidate farthest
(Chebyshev distance in fractions of the output range) from the plan's poses and the held-out
poses chosen before it, ties to the first. Deterministic; the campaign's stroke margin and
visibility apply as for the plan.
"""

import numpy as np

from .._core.errors import JaxcalInputError
from .._kinematics.kinematics import check_batch_shape, task_grid
from ._design_problem import DesignProblem, pose_rows
from ._selection import admissible


def holdout_poses(problem: DesignProblem, plan, count: int, interior: float = 0.2, points_per_axis: int = None,
                  stroke_margin: float = 0.0, visible=None):
    """``(tasks (count, n_task), actuators (count, n_act))``: held-out poses for the plan
    ``plan`` (N, n_task) (see the module docstring); the candidates are a grid of
    ``points_per_axis`` per task axis over the interior (enough for ``4 * count`` poses by
    default). Raises :class:`jaxcal.JaxcalInputError` where fewer than ``count`` candidates are
    admissible."""
    manipulator = problem.manipulator
    n_task = len(manipulator.task_components)
    plan = np.asarray(check_batch_shape(plan, n_task, "plan", manipulator), dtype=np.float64).reshape(-1, n_task)
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise JaxcalInputError(f"the number of held-out poses must be a whole number >= 1, got {count!r}")
    if not (isinstance(interior, (int, float)) and 0.0 <= interior < 0.5):
        raise JaxcalInputError(f"interior must be a fraction of the output range in [0, 0.5), got {interior!r}")
    if points_per_axis is None:
        points_per_axis = 2
        while points_per_axis**n_task < 4 * count:
            points_per_axis += 1
    low, high = (np.asarray(b) for b in manipulator.output_range_bounds)
    fractions = (np.asarray(task_grid(manipulator, points_per_axis)) - low) / (high - low)
    candidates = low + (high - low) * (interior + (1.0 - 2.0 * interior) * fractions)
    rows = pose_rows(problem, candidates)
    usable = admissible(manipulator, rows.actuators, rows.poses, stroke_margin, visible)
    if np.count_nonzero(usable) < count:
        raise JaxcalInputError(f"{np.count_nonzero(usable)} of the {len(candidates)} interior candidates are admissible, "
                               f"fewer than the {count} held-out poses asked for")
    scaled = (candidates - low) / (high - low)
    planned = (plan - low) / (high - low)
    distance = np.min(np.max(np.abs(scaled[:, None] - planned[None]), axis=-1), axis=1)
    chosen = []
    for _ in range(count):
        pick = int(np.argmax(np.where(usable, distance, -np.inf)))
        chosen.append(pick)
        usable[pick] = False
        distance = np.minimum(distance, np.max(np.abs(scaled - scaled[pick]), axis=-1))
    return candidates[chosen], rows.actuators[chosen]
