"""What a measurement plan is judged on: :class:`DesignProblem`.

A *plan* is a set of N poses, given as task coordinates ``tasks`` (N, n_task) inside the output
range (m, rad). The machine is commanded to each by the nominal inverse kinematics, and the
instrument measures ``measurement.dof`` components there. What the plan can tell about the
geometric parameters is the weighted identification Jacobian at those poses, ``J_w`` (N * dof,
n): rows divided by the noise std of their component (dimensionless), columns the identified
parameters (per m or rad).

Columns are scaled by a scale ``d`` (n,) that does not depend on the plan: the root mean square,
per pose, of each column of ``J_w`` over the targets of the output range (the reference set
below). The design Jacobian is

    J = J_w diag(1 / d)        (N * dof, n),

so that a plan spread like the reference set has columns of norm about ``sqrt(N)``, the
indices compare plans of the same model on one scale, and a length and an angle count alike.
A scale computed from each plan's own columns (as :class:`jaxcal.CalibrationProblem` does for
the solvers) would not do here: it would make every plan's columns unit-norm and leave the
indices blind to how much a plan sees, only to how collinear its columns are. ``d`` is
computed once, at the nominal geometry, and held fixed when the geometry is varied.

The identified set is, by default, the base set of the measurement used
(``identified="measured"``: 32 parameters of the 3-PRS under 5-DOF measurement, 33 under
6-DOF): the largest set whose Jacobian has full rank, so that every index is defined. (The
complete model's 6-DOF base set that calibration identifies by default has, under 5-DOF
measurement, one structurally zero singular value; truncated SVD discards that direction,
which affects only the unmeasured spin about the tool axis.) It is the set calibration
identifies where a model has no second stage, and where it has one whose further parameters
the data does not resolve: the tracker's at the study's noise and pose counts, which
calibration holds (:func:`jaxcal.second_stage`), so that the design indices and calibration
use the same 29 parameters there.

The targets (the output range's grid, ``points_per_axis`` per task axis) are where the
predicted error after calibration is evaluated: the derivatives there of the tool point's
position and of the tool axis (the platform normal, a unit vector) with respect to the
identified parameters, ``target_jacobian`` (M, 6, n), are the *task Jacobian* the parameter
covariance is propagated through (:func:`jaxcal.design.predicted_error`).
"""

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._core.arrays import device_array
from .._core.config import require_float64
from .._measurement.contact import touches
from .._core.errors import JaxcalInputError
from .._identification.identifiability import resolve_identified
from .._identification.jacobian import identification_jacobian
from .._kinematics.kinematics import check_batch_shape, forward_kinematics, inverse_kinematics, task_grid
from .._measurement.instrumented import check_instrument
from .._kinematics.manipulator import AbstractManipulator, nominal_parameters_of
from .._measurement.measurement import AbstractMeasurement, Measurement
from .._kinematics.parameters import AbstractParameters, flatten_parameters
from .._kinematics.rotation import rotation_from_angles
from .._core.programs import program

#: Target grid points per task axis for a model that declares no
#: :attr:`~jaxcal.AbstractManipulator.evaluation_points_per_axis` of its own.
DEFAULT_POINTS_PER_AXIS = 5


class DesignProblem(eqx.Module):
    """What a plan is judged on (see the module docstring); build it with
    :func:`design_problem`.

    **Fields:**

    - `manipulator`: the model (its design dimensions are leaves, so that a structure study
      can trace them).
    - `measurement`: the instrument of the plan (a :class:`jaxcal.AbstractMeasurement`; static).
    - `identified`: ascending tuple of flat parameter indices (static).
    - `params`: the nominal parameters of ``manipulator`` (SI units).
    - `column_scale`: (n,) ``d``, per m or rad: RMS per pose of each weighted column over the
      targets, at the nominal geometry the problem was first built for.
    - `targets`: (M, n_task) task coordinates of the output range's grid (m, rad).
    - `target_jacobian`: (M, 6, n) derivatives of the tool point's position (rows 0-2, m per
      unit) and of the tool axis (rows 3-5, a unit vector: rad per unit for small changes)
      at each target, with respect to the identified parameters (SI units).
    """

    manipulator: AbstractManipulator
    measurement: AbstractMeasurement = eqx.field(static=True)
    identified: tuple = eqx.field(static=True)
    params: AbstractParameters
    column_scale: jax.Array
    targets: jax.Array
    target_jacobian: jax.Array

    @property
    def n_identified(self) -> int:
        return len(self.identified)

    @property
    def minimum_poses(self) -> int:
        """The fewest poses whose rows can determine the identified parameters:
        ``ceil(n / dof)``."""
        return -(-self.n_identified // self.measurement.dof)


def _tool_frame(manipulator, params, actuators, start, tool_point):
    """Tool point position (3,) and tool axis (3,) of the machine ``params`` at ``actuators``."""
    pose = forward_kinematics(manipulator, params, actuators, start).pose
    rotation = rotation_from_angles(pose[3:])
    return jnp.concatenate([pose[:3] + rotation @ tool_point, rotation[:, 2]])


def _tool_frame_rows(manipulator, params, identified: tuple, ik, tool_point):
    flat, unflatten = flatten_parameters(params)
    index = jnp.asarray(identified)
    point = jnp.asarray(tool_point, dtype=jnp.float64)

    def one(q, start):
        def frame(selected):
            return _tool_frame(manipulator, unflatten(flat.at[index].set(selected)), q, start, point)

        return jax.jacfwd(frame)(flat[index])

    return jax.vmap(one)(ik.actuators, jax.lax.stop_gradient(ik.configuration))


@program
def tool_frame_jacobian(manipulator, params, identified: tuple, targets, tool_point):
    """(M, 6, n) derivatives of the tool point position and tool axis at the targets (M, n_task)
    with respect to the identified flat parameters (SI units), at the geometry ``params``;
    the actuator commands are the inverse kinematics of ``params``, held fixed (the controller's
    commands), and forward kinematics is differentiated implicitly."""
    ik = inverse_kinematics(manipulator, params, targets)
    return _tool_frame_rows(manipulator, params, identified, ik, tool_point)


def stroke_violation(manipulator, actuators):
    """(...,) the squared distance (m^2, or rad^2) of the commands ``actuators`` (..., n_act)
    outside the stroke: zero inside it."""
    lower, upper = manipulator.stroke_bounds
    outside = jnp.maximum(lower - actuators, 0.0) + jnp.maximum(actuators - upper, 0.0)
    return jnp.sum(outside**2, axis=-1)


def plan_rows(manipulator, params, measurement, identified: tuple, tasks):
    """``(J_w (N * dof, n), reached (N,), actuators (N, n_act))`` at the poses ``tasks``: the
    weighted identification Jacobian, whether each pose is reached, and its commands by the
    inverse kinematics of ``params`` (traceable, differentiable in ``tasks`` and ``params``)."""
    ik = inverse_kinematics(manipulator, params, tasks)
    start = jax.lax.stop_gradient(ik.configuration)
    jac = identification_jacobian(manipulator, params, ik.actuators, measurement, identified, start)
    ok = ik.converged & ik.within_stroke & jac.converged
    return jac.weighted(measurement), ok, ik.actuators


@program
def weighted_plan_jacobian(manipulator, params, measurement, identified: tuple, tasks):
    """``(J_w (N * dof, n), ok (N,))``: the weighted identification Jacobian at the poses
    ``tasks`` (N, n_task), commanded by the inverse kinematics of ``params``, and whether each
    pose is reached (inverse kinematics converged inside the stroke, forward kinematics
    converged). Differentiable with respect to ``tasks`` and ``params`` (to second order
    through the implicit kinematics)."""
    jacobian, ok, _ = plan_rows(manipulator, params, measurement, identified, tasks)
    return jacobian, ok


def _tool_frame_of_pose(pose, tool_point):
    rotation = rotation_from_angles(pose[3:])
    return jnp.concatenate([pose[:3] + rotation @ jnp.asarray(tool_point, dtype=pose.dtype), rotation[:, 2]])


@program
def design_rows(manipulator, params, measurement, identified: tuple, tasks, tool_point):
    """``(J_w, reached, actuators, platform poses, tool frame Jacobian)`` at the poses ``tasks``, from one
    identification Jacobian (the tool frame's derivatives share its forward kinematics and
    loop-closure derivatives): the one compiled program of a design problem, for its
    reference (the targets) and, in chunks of as many poses, for every candidate and plan
    evaluated on the host."""
    ik = inverse_kinematics(manipulator, params, tasks)
    jac = identification_jacobian(manipulator, params, ik.actuators, measurement, identified,
                                  jax.lax.stop_gradient(ik.configuration),
                                  observed=lambda pose: _tool_frame_of_pose(pose, tool_point))
    reached = ik.converged & ik.within_stroke & jac.converged
    return jac.weighted(measurement), reached, ik.actuators, ik.pose, jac.observed_jacobian


class PoseRows(NamedTuple):
    """Result of :func:`pose_rows` (P poses): `blocks` (P, dof, n) the design Jacobian's rows
    of each pose (``J_w / d``, grouped by pose); `reached` (P,) whether the nominal machine
    reaches it (inverse kinematics converged inside the stroke, in the working mode, forward
    kinematics converged); `actuators` (P, n_act) the commands of the nominal inverse
    kinematics (m or rad); `poses` (P, 6) the nominal machine's platform pose there (x, y, z
    in m, alpha, beta, gamma in rad)."""

    blocks: np.ndarray
    reached: np.ndarray
    actuators: np.ndarray
    poses: np.ndarray


def pose_rows(problem: DesignProblem, tasks) -> PoseRows:
    """The design Jacobian's rows, reachability and commands of the poses ``tasks``
    (..., n_task), on the host, as :class:`PoseRows` with the leading axes of ``tasks``.

    Computed in chunks of as many poses as the problem has targets (the last one padded
    with the first target), so that every pose set of a design study, whatever its size, is
    evaluated by the one compiled program that built the problem."""
    tasks = np.asarray(tasks, dtype=np.float64)
    n_task = len(problem.manipulator.task_components)
    if tasks.ndim < 1 or tasks.shape[-1] != n_task:
        raise JaxcalInputError(f"poses must have shape (..., {n_task}), got {tasks.shape}")
    lead = tasks.shape[:-1]
    jacobian, reached, actuators, poses, _ = rows_in_chunks(problem, tasks.reshape(-1, n_task), problem.identified)
    dof, n, count = problem.measurement.dof, problem.n_identified, reached.shape[0]
    blocks = jacobian.reshape(count, dof, n) / np.asarray(problem.column_scale)
    return PoseRows(blocks.reshape(*lead, dof, n), reached.reshape(lead), actuators.reshape(*lead, -1),
                    poses.reshape(*lead, 6))


def rows_in_chunks(problem: DesignProblem, tasks, identified: tuple):
    """:func:`design_rows` of the poses ``tasks`` (P, n_task) for the columns ``identified``,
    on the host, in chunks of as many poses as the problem has targets (the last padded with
    the first target): one compiled program for every pose set of that many columns."""
    size, count = problem.targets.shape[0], tasks.shape[0]
    padded = np.concatenate([tasks, np.broadcast_to(np.asarray(problem.targets)[:1], (-count % size, tasks.shape[1]))])
    point = target_point(problem.measurement, problem.manipulator)
    pieces = [jax.device_get(design_rows(problem.manipulator, problem.params, problem.measurement, identified,
                                         padded[i:i + size], point))
              for i in range(0, len(padded), size)]
    jacobian, reached, actuators, poses, frame = (np.concatenate(part) for part in zip(*pieces))
    rows = count * problem.measurement.dof
    return jacobian[:rows], reached[:count], actuators[:count], poses[:count], frame[:count]


def check_plan_size(problem: DesignProblem, n_poses) -> int:
    """``n_poses`` as an int, or a clear error when its rows cannot determine the identified
    parameters (the message names the minimum)."""
    if isinstance(n_poses, bool) or not isinstance(n_poses, (int, np.integer)):
        raise JaxcalInputError(f"the number of poses must be a whole number, got {n_poses!r}")
    minimum = problem.minimum_poses
    if n_poses < minimum:
        dof = problem.measurement.dof
        raise JaxcalInputError(
            f"a plan of {n_poses} poses gives {n_poses * dof} measured rows ({dof}-DOF), fewer than the "
            f"{problem.n_identified} identified parameters of {problem.manipulator.name}: at least "
            f"{minimum} poses are needed"
        )
    return int(n_poses)


def plan_jacobian(problem: DesignProblem, tasks):
    """(N * dof, n) the design Jacobian ``J = J_w diag(1 / d)`` of the plan ``tasks``
    (N, n_task), m and rad (see the module docstring)."""
    jacobian, _ = weighted_plan_jacobian(
        problem.manipulator, problem.params, problem.measurement, problem.identified, tasks
    )
    return jacobian / problem.column_scale


def target_point(measurement, manipulator) -> tuple:
    """The platform point (m) whose pose the targets are: the pose measurement's tool point,
    or, for another instrument, the model's ``measurement_point``."""
    return measurement.tool_point if isinstance(measurement, Measurement) else manipulator.measurement_point


def with_geometry(problem: DesignProblem, manipulator: AbstractManipulator) -> DesignProblem:
    """The same problem (measurement, identified set, column scale, targets) for another
    geometry of the same model: its nominal parameters and task Jacobian recomputed.
    Traceable: the design dimensions of ``manipulator`` may be JAX tracers."""
    params = nominal_parameters_of(manipulator)
    target_jacobian = tool_frame_jacobian(
        manipulator, params, problem.identified, problem.targets, target_point(problem.measurement, manipulator)
    )
    return DesignProblem(
        manipulator, problem.measurement, problem.identified, params, problem.column_scale,
        problem.targets, target_jacobian,
    )


def design_problem(
    manipulator: AbstractManipulator,
    dof: int = 5,
    identified="measured",
    points_per_axis: int = None,
    position_std: float = 5e-6,
    orientation_std: float = 2e-5,
    targets=None,
    measurement: AbstractMeasurement = None,
) -> DesignProblem:
    """A :class:`DesignProblem` for ``manipulator`` under ``dof``-DOF measurement at its
    ``measurement_point``, or under another instrument.

    **Arguments:**

    - `dof`: 6, 5 or 3.
    - `identified`: ``"measured"`` (the base set of this measurement; the default),
      ``"complete"`` or parameter names / flat indices (see :func:`jaxcal.internal.resolve_identified`).
    - `points_per_axis`: the target grid over the output range (the model's ``evaluation_points_per_axis``, else :data:`DEFAULT_POINTS_PER_AXIS`).
    - `position_std`, `orientation_std`: measurement noise std, m and rad (5e-6, 2e-5).
    - `targets`: (M, n_task) targets instead of the grid.
    - `measurement`: an instrument (a :class:`jaxcal.AbstractMeasurement`, e.g. a
      :class:`jaxcal.measurements.Ballbar`) instead of the pose measurement that ``dof`` and
      the stds describe; ``manipulator`` is then :class:`jaxcal.Instrumented` with it where
      it has unknowns of its own. The targets are still the pose of the model's
      ``measurement_point``: the plan is judged on the tool, whatever instrument reads it.

    Raises :class:`jaxcal.JaxcalInputError` for bad arguments, and when the kinematics fail
    at a target.
    """
    require_float64()
    if not isinstance(manipulator, AbstractManipulator):
        raise JaxcalInputError(f"manipulator must be an AbstractManipulator, got {type(manipulator).__name__}")
    if measurement is None:
        measurement = Measurement(dof=dof, position_std=position_std, orientation_std=orientation_std,
                                  tool_point=manipulator.measurement_point)
    elif not isinstance(measurement, AbstractMeasurement):
        raise JaxcalInputError(f"measurement must be a jaxcal.AbstractMeasurement, got {type(measurement).__name__}")
    check_instrument(manipulator, measurement)
    if touches(measurement):
        raise JaxcalInputError(
            f"{type(measurement).__name__} is a contact: its poses are wherever the machine touches, so there is "
            "no plan of poses to design (simulate a contact campaign with jaxcal.simulate_measurements)"
        )
    index = resolve_identified(manipulator, measurement, identified)
    if targets is None:
        if points_per_axis is None:
            points_per_axis = manipulator.evaluation_points_per_axis or DEFAULT_POINTS_PER_AXIS
        if isinstance(points_per_axis, bool) or not isinstance(points_per_axis, int) or points_per_axis < 2:
            raise JaxcalInputError(f"points_per_axis must be an integer >= 2, got {points_per_axis!r}")
        targets = task_grid(manipulator, points_per_axis)
    targets = check_batch_shape(targets, len(manipulator.task_components), "targets", manipulator)
    if targets.ndim != 2:
        raise JaxcalInputError("targets must be a batch (M, n_task)")
    params = nominal_parameters_of(manipulator)
    # The checks and the column scale on the host: no program of their own.
    reference, ok, _, _, target_jacobian = jax.device_get(
        design_rows(manipulator, params, measurement, index, targets, target_point(measurement, manipulator)))
    if not np.all(ok):
        raise JaxcalInputError(f"the kinematics of {manipulator.name} fail at some target of the output range")
    scale = np.linalg.norm(reference, axis=0) / np.sqrt(targets.shape[0])
    if not np.all(scale > 0):
        raise JaxcalInputError("an identified parameter has no effect at any target: it cannot be identified")
    return DesignProblem(manipulator, measurement, index, params, device_array(scale), targets,
                         device_array(target_jacobian))
