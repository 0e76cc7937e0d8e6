"""Forward and inverse kinematics, written once for every manipulator.

Both solve the manipulator's closed-loop constraint by Newton's method
(:func:`jaxcal._kinematics.root.newton_root`), so both are jit- and vmap-compatible and differentiable, in
forward and reverse mode and to any order, with respect to the actuator inputs or task
coordinates and the geometric parameters. Neither raises on failure inside traced code: each
returns per-pose flags (``converged``, ``within_stroke``) to be checked by the caller.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, PRNGKeyArray

from .._core.arrays import device_array
from .._core.config import require_float64
from .._core.errors import JaxcalInputError
from .manipulator import AbstractManipulator, tool_point_of
from .parameters import AbstractParameters
from .root import NewtonOptions, newton_root
from .rotation import rotation_from_angles
from .._core.programs import program

#: Largest constraint residual (m) at which a Newton solution counts as converged.
RESIDUAL_TOLERANCE = 1e-10

#: Slack (m) on the stroke limits, so that a pose computed at the limit is inside.
STROKE_SLACK = 1e-12


class ForwardKinematicsResult(eqx.Module):
    """Result of :func:`forward_kinematics` for one pose (add a leading axis when batched).

    **Fields:**

    - `pose`: (6,) platform pose, x, y, z in m and alpha, beta, gamma in rad.
    - `configuration`: (n_configuration,) the solved loop-closure unknowns.
    - `converged`: whether Newton's method closed the loops (residual below
      ``RESIDUAL_TOLERANCE`` m, everything finite) in the working assembly mode
      (``manipulator.in_working_mode``).
    - `within_stroke`: whether the actuator inputs lie inside the stroke.
    - `residual_norm`: max absolute constraint residual at the solution, m.
    """

    pose: Float[Array, "*batch 6"]
    configuration: Float[Array, "*batch n_configuration"]
    converged: Bool[Array, "*batch"]
    within_stroke: Bool[Array, "*batch"]
    residual_norm: Float[Array, "*batch"]


class InverseKinematicsResult(eqx.Module):
    """Result of :func:`inverse_kinematics` for one target (add a leading axis when batched).

    **Fields:**

    - `actuators`: (n_actuators,) actuator inputs, m.
    - `pose`: (6,) the full platform pose reached, parasitic components included (the
      platform frame's; :func:`task_coordinates` of it are the task).
    - `configuration`: (n_configuration,) the solved loop-closure unknowns.
    - `converged`, `within_stroke`, `residual_norm`: as in :class:`ForwardKinematicsResult`.
    """

    actuators: Float[Array, "*batch n_actuators"]
    pose: Float[Array, "*batch 6"]
    configuration: Float[Array, "*batch n_configuration"]
    converged: Bool[Array, "*batch"]
    within_stroke: Bool[Array, "*batch"]
    residual_norm: Float[Array, "*batch"]


def tool_pose(pose, tool_point):
    """The pose (6,) of the tool frame: the frame of ``pose`` (6,) moved to ``tool_point``
    (3,), given in that frame (m), its orientation unchanged."""
    offset = rotation_from_angles(pose[3:]) @ jnp.asarray(tool_point, dtype=pose.dtype)
    return jnp.concatenate([pose[:3] + offset, pose[3:]])


@program
def tool_poses(manipulator: AbstractManipulator, poses):
    """The tool poses (N, 6) of platform poses (N, 6) (:func:`tool_pose` at
    :func:`jaxcal.internal.tool_point_of`), one compiled program."""
    point = tool_point_of(manipulator)
    return jax.vmap(lambda pose: tool_pose(pose, point))(poses)


def task_coordinates(manipulator: AbstractManipulator, pose):
    """The task coordinates (n_task,) of a platform pose (6,), m and rad: the components
    ``task_components`` of the tool pose (at :func:`jaxcal.internal.tool_point_of`)."""
    return tool_pose(pose, tool_point_of(manipulator))[jnp.asarray(manipulator.task_components)]


def platform_task(manipulator: AbstractManipulator, task):
    """The platform frame's task coordinates near those of the tool, ``task`` (n_task,): the
    tool offset taken off the position, turned by the orientation the task gives (its
    components the task lacks taken as zero). Exact where the task holds the whole
    orientation or no position; what :meth:`AbstractManipulator.inverse_kinematics_guess`
    takes."""
    components = np.asarray(manipulator.task_components)
    point = np.asarray(tool_point_of(manipulator))
    if not np.any(point):
        return task
    pose = jnp.zeros(6, dtype=task.dtype).at[components].set(task)
    offset = rotation_from_angles(pose[3:]) @ jnp.asarray(point, dtype=task.dtype)
    return pose.at[:3].add(-offset)[components]


def within_stroke(manipulator: AbstractManipulator, actuators):
    """Whether actuator inputs (..., n_actuators), m, all lie inside the stroke: (...,) bool."""
    lower, upper = manipulator.stroke_bounds
    inside = (actuators >= lower - STROKE_SLACK) & (actuators <= upper + STROKE_SLACK)
    return jnp.all(inside, axis=-1)


#: Slack (m or rad) on the output-range limits, so that a grid point on the limit is inside.
OUTPUT_RANGE_SLACK = 1e-12


@program
def within_output_range(manipulator: AbstractManipulator, tasks):
    """Whether task coordinates (..., n_task), m or rad, lie inside the output range: (...,) bool."""
    lower, upper = manipulator.output_range_bounds
    inside = (tasks >= lower - OUTPUT_RANGE_SLACK) & (tasks <= upper + OUTPUT_RANGE_SLACK)
    return jnp.all(inside, axis=-1)


def check_batch_shape(array, size: int, what: str, manipulator: AbstractManipulator):
    """``array`` as a float64 JAX array of shape (size,) or (N, size), or a clear error."""
    require_float64()
    array = device_array(array, jnp.float64)
    if array.ndim not in (1, 2) or array.shape[-1] != size:
        raise JaxcalInputError(
            f"{what} for model {manipulator.name!r} must have shape ({size},) or (N, {size}), "
            f"got shape {tuple(array.shape)}"
        )
    return array


def _is_converged(residual):
    size = jnp.max(jnp.abs(residual))
    return jnp.isfinite(size) & (size <= RESIDUAL_TOLERANCE), size


@program
def forward_kinematics(
    manipulator: AbstractManipulator,
    params: AbstractParameters,
    actuators: Float[ArrayLike, "*batch n_actuators"],
    initial_configuration: Float[ArrayLike, "*batch n_configuration"] = None,
    options: NewtonOptions = NewtonOptions(),
) -> ForwardKinematicsResult:
    """Platform pose for actuator inputs ``actuators`` (n_actuators,), m.

    **Arguments:**

    - `manipulator`: the static description.
    - `params`: its geometric parameters (a pytree of arrays, SI units).
    - `actuators`: (n_actuators,) actuator inputs, m, or (N, n_actuators) for a batch (the
      result then has a leading axis N).
    - `initial_configuration`: Newton's warm start (n_configuration,), or one per pose
      (N, n_configuration) for a batch; the home configuration by default. A nearby solution
      (the previous iterate's, the nominal model's) cuts the Newton iterations by half or more.
    - `options`: Newton iteration limits.

    Returns a :class:`ForwardKinematicsResult`. Differentiable with respect to ``actuators`` and
    ``params`` through the implicit function theorem.
    """
    actuators = check_batch_shape(
        actuators, manipulator.n_actuators, f"actuators {manipulator.actuator_names}", manipulator
    )
    if actuators.ndim == 2:
        if initial_configuration is not None and jnp.ndim(initial_configuration) == 2:
            return jax.vmap(
                lambda q, c: forward_kinematics(manipulator, params, q, c, options)
            )(actuators, initial_configuration)
        return jax.vmap(
            lambda q: forward_kinematics(manipulator, params, q, initial_configuration, options)
        )(actuators)
    if initial_configuration is None:
        initial_configuration = manipulator.home_configuration()

    def loop_closure(configuration, theta):
        q, p = theta
        return manipulator.constraint(configuration, q, p)

    configuration = newton_root(
        loop_closure, initial_configuration, (actuators, params), options
    )
    converged, residual_norm = _is_converged(loop_closure(configuration, (actuators, params)))
    converged = converged & manipulator.in_working_mode(configuration, actuators, params)
    return ForwardKinematicsResult(
        pose=manipulator.platform_pose(configuration, params),
        configuration=configuration,
        converged=converged,
        within_stroke=within_stroke(manipulator, actuators),
        residual_norm=residual_norm,
    )


@program
def inverse_kinematics(
    manipulator: AbstractManipulator,
    params: AbstractParameters,
    task: Float[ArrayLike, "*batch n_task"],
    options: NewtonOptions = NewtonOptions(),
) -> InverseKinematicsResult:
    """Actuator inputs and full pose for task coordinates ``task`` (n_task,).

    The task coordinates are the components ``manipulator.task_components`` of the tool pose
    (:func:`task_coordinates`; for the 3-PRS: the tool's z in m, alpha and beta in rad; for the
    solar tracker: alpha and beta in rad). The loop-closure equations and
    ``task_coordinates(pose) = task`` are solved together for the configuration and the
    actuator inputs, starting from the model's ``inverse_kinematics_guess`` (its closed form
    for the nominal geometry, where it has one) at :func:`platform_task`.

    ``task`` may be (n_task,) or (N, n_task) for a batch. Returns an
    :class:`InverseKinematicsResult`; differentiable with respect to ``task`` and ``params``.
    """
    task = check_batch_shape(
        task, len(manipulator.task_components), f"task {manipulator.task_names}", manipulator
    )
    if task.ndim == 2:
        return jax.vmap(lambda t: inverse_kinematics(manipulator, params, t, options))(task)
    n_configuration = manipulator.n_configuration

    def system(unknowns, theta):
        # No arrays may be closed over here: the function is a static argument of the solver.
        target, p = theta
        configuration, q = unknowns[:n_configuration], unknowns[n_configuration:]
        loops = manipulator.constraint(configuration, q, p)
        pose = manipulator.platform_pose(configuration, p)
        return jnp.concatenate([loops, task_coordinates(manipulator, pose) - target])

    configuration0, actuators0 = manipulator.inverse_kinematics_guess(platform_task(manipulator, task), params)
    configuration0, actuators0 = jax.lax.stop_gradient((configuration0, actuators0))
    unknowns = newton_root(
        system, jnp.concatenate([configuration0, actuators0]), (task, params), options
    )
    converged, residual_norm = _is_converged(system(unknowns, (task, params)))
    configuration, actuators = unknowns[:n_configuration], unknowns[n_configuration:]
    converged = converged & manipulator.in_working_mode(configuration, actuators, params)
    return InverseKinematicsResult(
        actuators=actuators,
        pose=manipulator.platform_pose(configuration, params),
        configuration=configuration,
        converged=converged,
        within_stroke=within_stroke(manipulator, actuators),
        residual_norm=residual_norm,
    )


def task_grid(manipulator: AbstractManipulator, points_per_axis: int) -> Float[Array, "n_grid n_task"]:
    """A regular grid over the output range: (points_per_axis ** n_task, n_task), the last task
    coordinate varying fastest."""
    total = int(points_per_axis) ** len(manipulator.output_range)
    return device_array(task_grid_rows(manipulator, points_per_axis, 0, total))


def task_grid_rows(manipulator: AbstractManipulator, points_per_axis: int, start: int, stop: int) -> np.ndarray:
    """Rows ``start:stop`` of :func:`task_grid`, built alone on the host (no program, and not
    the whole grid): (stop - start, n_task), SI units."""
    bounds = np.asarray(manipulator.output_range, dtype=np.float64)
    axes = [np.linspace(lo, hi, points_per_axis) for lo, hi in bounds]
    index = np.unravel_index(np.arange(start, stop), (points_per_axis,) * len(axes))
    return np.stack([axis[i] for axis, i in zip(axes, index)], axis=-1)


def sample_tasks(manipulator: AbstractManipulator, key: PRNGKeyArray, n_poses: int) -> Float[Array, "n_poses n_task"]:
    """``n_poses`` task coordinates (n_poses, n_task) drawn uniformly over the output range."""
    lower, upper = manipulator.output_range_bounds
    u = jax.random.uniform(key, (n_poses, lower.shape[0]), dtype=lower.dtype)
    return lower + u * (upper - lower)


class WorkspaceReport(eqx.Module):
    """Result of :func:`check_workspace` over a grid of task coordinates (n_grid leading axis).

    **Fields:**

    - `tasks`: (n_grid, n_task) the grid.
    - `inverse_ok`: (n_grid,) inverse kinematics converged inside the stroke.
    - `forward_ok`: (n_grid,) forward kinematics from those actuator inputs converged back to
      the same pose (within 1e-9 m / rad).
    - `constraint_condition`: (n_grid,) condition number of the loop-closure Jacobian with
      respect to the configuration (forward-kinematic singularity where it blows up).
    - `inverse_condition`: (n_grid,) condition number of the inverse-kinematic system (its
      blow-up is an inverse-kinematic or mixed singularity).
    """

    tasks: jax.Array
    inverse_ok: jax.Array
    forward_ok: jax.Array
    constraint_condition: jax.Array
    inverse_condition: jax.Array

    @property
    def all_ok(self) -> bool:
        return bool(jnp.all(self.inverse_ok & self.forward_ok))


def check_workspace(
    manipulator: AbstractManipulator, params: AbstractParameters, points_per_axis: int = 7
) -> WorkspaceReport:
    """Check the output range for singularities and kinematic failures on a regular grid."""
    tasks = task_grid(manipulator, points_per_axis)

    def one(task):
        ik = inverse_kinematics(manipulator, params, task)
        fk = forward_kinematics(manipulator, params, ik.actuators)
        same = jnp.max(jnp.abs(fk.pose - ik.pose)) < 1e-9
        phi_x = jax.jacfwd(manipulator.constraint, argnums=0)(
            ik.configuration, ik.actuators, params
        )
        phi_q = jax.jacfwd(manipulator.constraint, argnums=1)(
            ik.configuration, ik.actuators, params
        )
        task_x = jax.jacfwd(lambda x: task_coordinates(manipulator, manipulator.platform_pose(x, params)))(
            ik.configuration
        )
        inverse_system = jnp.block([[phi_x, phi_q], [task_x, jnp.zeros((len(task), phi_q.shape[1]))]])
        return (
            ik.converged & ik.within_stroke,
            fk.converged & same,
            jnp.linalg.cond(phi_x),
            jnp.linalg.cond(inverse_system),
        )

    inverse_ok, forward_ok, cond_x, cond_ik = jax.jit(jax.vmap(one))(tasks)
    return WorkspaceReport(tasks, inverse_ok, forward_ok, cond_x, cond_ik)
