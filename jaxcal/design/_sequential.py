"""The next poses to measure: the exchange plan that holds the poses measured so far.

A campaign measured in rounds chooses each round from what it already has: with the poses
measured so far included (their information already in the plan's, never exchanged), the
greedy build-up and the exchange of :func:`jaxcal.design.exchange_plan` choose the K poses
that add the most to the criterion. The measured poses are where the nominal machine's
forward kinematics puts the recorded commands (the commands are what a measurement file
holds for every instrument).
"""

import equinox as eqx
import jax
import numpy as np

from .._core.errors import JaxcalInputError
from .._kinematics.kinematics import check_batch_shape, forward_kinematics, task_coordinates
from ._design_problem import DesignProblem, pose_rows
from ._indices import PlanIndices, check_criterion, indices_of_rows
from ._selection import PlanSelection, exchange_plan
from .._core.programs import program


@program
def measured_tasks(manipulator, params, actuators):
    """``(tasks (N, n_task), converged (N,))``: the task coordinates (m, rad) the machine
    ``params`` reaches at the commands ``actuators`` (N, n_act), by forward kinematics."""
    fk = forward_kinematics(manipulator, params, actuators)
    return jax.vmap(lambda pose: task_coordinates(manipulator, pose))(fk.pose), fk.converged


class NextPoses(eqx.Module):
    """Result of :func:`next_poses` (M measured poses, K new ones).

    **Fields:** `tasks` (K, n_task) the poses to measure next (m, rad); `actuators` (K, n_act)
    their nominal commands; `measured_tasks` (M, n_task) where the measured poses are;
    `plan` the :class:`jaxcal.design.PlanSelection` of all M + K poses (the measured first);
    `measured_indices` the :class:`jaxcal.design.PlanIndices` of the M measured poses alone
    (their criterion is not finite where they do not determine every identified parameter).
    """

    tasks: np.ndarray
    actuators: np.ndarray
    measured_tasks: np.ndarray
    plan: PlanSelection
    measured_indices: PlanIndices


def next_poses(problem: DesignProblem, actuators, n_new: int, criterion: str = "d", candidates=None,
               **constraints) -> NextPoses:
    """The ``n_new`` poses to measure next, given the commands ``actuators`` (M, n_act, m or
    rad) of the poses measured so far: the exchange plan of M + ``n_new`` poses that includes
    them (see the module docstring). ``candidates`` and ``constraints`` (``stroke_margin``,
    ``min_separation``, ``visible``) as for :func:`jaxcal.design.exchange_plan`; the
    separation applies between the new poses and the measured ones too.

    Raises :class:`jaxcal.JaxcalInputError` for bad arguments and for a measured command the
    nominal forward kinematics does not solve (the row named).
    """
    check_criterion(criterion)
    if "include" in constraints:
        raise JaxcalInputError("next_poses includes the measured poses itself: give no include")
    if isinstance(n_new, bool) or not isinstance(n_new, (int, np.integer)) or n_new < 1:
        raise JaxcalInputError(f"the number of new poses must be a whole number >= 1, got {n_new!r}")
    manipulator = problem.manipulator
    actuators = check_batch_shape(actuators, manipulator.n_actuators, "actuators", manipulator)
    if actuators.ndim != 2 or actuators.shape[0] < 1:
        raise JaxcalInputError(f"actuators must be a batch (M, {manipulator.n_actuators}), got {tuple(actuators.shape)}")
    tasks, converged = jax.device_get(measured_tasks(manipulator, problem.params, actuators))
    if not np.all(converged):
        bad = int(np.flatnonzero(~converged)[0])
        raise JaxcalInputError(f"the nominal {manipulator.name}'s forward kinematics does not solve the measured "
                               f"commands of row {bad + 1}: {np.asarray(actuators[bad]).tolist()}")
    count = tasks.shape[0]
    plan = exchange_plan(problem, count + int(n_new), criterion, candidates, include=tasks, **constraints)
    measured = jax.device_get(indices_of_rows(problem, pose_rows(problem, tasks[None]).blocks))
    return NextPoses(np.asarray(plan.tasks)[count:], np.asarray(plan.actuators)[count:], tasks, plan,
                     jax.tree_util.tree_map(lambda a: a[0], measured))
