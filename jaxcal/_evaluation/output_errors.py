"""Compensation and evaluation: how well a model drives the real machine to its targets.

For target task coordinates (N, n_task) over the output range, the controller takes actuator
commands from the inverse kinematics of a model (the nominal one before calibration, the
identified one after); the real machine executes them (forward kinematics with the true
parameters). The *target pose* is the full pose the model predicts for those commands: its task
components are the targets, and its parasitic components are the ones the model expects (and
that, on a hybrid machine, the serial axes would take up). Task coordinates are those of the
tool (:func:`jaxcal.internal.task_coordinates`), so the target pose puts the tool on the targets. The
output error is achieved minus target, at the tool point:

- position error: ``|p_achieved - p_target|`` of the tool point, m;
- orientation error: the angle of ``R_achieved R_target^T``, rad; split into
- tilt error: the angle between the achieved and the target tool axis (the platform normal,
  ``R e_z``), rad: what a spindle or a solar panel cares about;
- spin error: the rotation about the tool axis, rad: the twist angle of the swing-twist
  decomposition of ``R_target^T R_achieved`` about z, which 5-DOF measurement does not see.

These compare the whole pose, parasitic components included: the error of the model's
prediction. Beside them, the *task error* is the achieved tool's task coordinates minus the
targets themselves (m or rad per coordinate): what the user asked for, and what a
compensation that aimed another point than the tool would miss.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike, Float

from .._core.arrays import array_namespace, map_in_chunks
from .._kinematics.kinematics import forward_kinematics, inverse_kinematics, task_coordinates, task_grid_rows, tool_pose
from .._kinematics.manipulator import AbstractManipulator, tool_point_of
from .._kinematics.parameters import AbstractParameters
from .._kinematics.rotation import rigid_alignment, rotation_from_angles
from .._core.programs import program


class OutputErrors(eqx.Module):
    """Output errors at N targets (see the module docstring).

    **Fields:**

    - `position_error`: (N,) m.
    - `orientation_error`, `tilt_error`, `spin_error`: (N,) rad.
    - `ok`: (N,) the commands were found (inverse kinematics converged inside the stroke) and
      executed (forward kinematics converged). Errors at targets that are not ok are NaN.
    - `task_error`: (N, n_task) the achieved tool's task coordinates minus the targets, m or
      rad (NaN where not ok).
    """

    position_error: jax.Array
    orientation_error: jax.Array
    tilt_error: jax.Array
    spin_error: jax.Array
    ok: jax.Array
    task_error: jax.Array

    def statistics(self) -> "OutputErrorStatistics":
        """Maximum and mean of each error over the targets that are ok (computed on the host
        for concrete errors, with no compiled program; traced inside a trace)."""
        xp = array_namespace(self)
        return _statistics(jax.tree_util.tree_map(xp.asarray, self), xp)


class OutputErrorStatistics(eqx.Module):
    """Maximum and mean output errors over a target set (a leading axis when batched).

    **Fields:** `max_position_error`, `mean_position_error` (m); `max_orientation_error`,
    `mean_orientation_error`, `max_tilt_error`, `mean_tilt_error`, `max_spin_error`,
    `mean_spin_error` (rad), over the targets reached; `max_task_error` ((n_task,) the largest
    absolute task error of each task coordinate, m or rad); `n_targets`, `n_failed` (targets
    whose commands were not found or not executed: the statistics then describe only the
    others); `all_targets_ok`.
    """

    max_position_error: jax.Array
    mean_position_error: jax.Array
    max_orientation_error: jax.Array
    mean_orientation_error: jax.Array
    max_tilt_error: jax.Array
    mean_tilt_error: jax.Array
    max_spin_error: jax.Array
    mean_spin_error: jax.Array
    n_targets: jax.Array
    n_failed: jax.Array
    max_task_error: jax.Array

    @property
    def all_targets_ok(self):
        return array_namespace(self.n_failed).asarray(self.n_failed) == 0  # concrete: on the host

    def as_dict(self, manipulator: AbstractManipulator = None) -> dict:
        """JSON-ready floats (one evaluation): errors in m and rad, keys with their units; with
        ``manipulator``, also the task error per task coordinate (``max_task_error``, keyed
        ``"z_m"``, ``"alpha_rad"``, ...)."""
        task = {}
        if manipulator is not None:
            task = {"max_task_error": {
                f"{name}_{unit}": float(value)
                for name, unit, value in zip(manipulator.task_names, manipulator.task_units, np.asarray(self.max_task_error))
            }}
        return task | {
            "max_position_error_m": float(self.max_position_error),
            "mean_position_error_m": float(self.mean_position_error),
            "max_orientation_error_rad": float(self.max_orientation_error),
            "mean_orientation_error_rad": float(self.mean_orientation_error),
            "max_tilt_error_rad": float(self.max_tilt_error),
            "mean_tilt_error_rad": float(self.mean_tilt_error),
            "max_spin_error_rad": float(self.max_spin_error),
            "mean_spin_error_rad": float(self.mean_spin_error),
            "targets": int(self.n_targets),
            "failed_targets": int(self.n_failed),
            "all_targets_ok": bool(self.all_targets_ok),
        }


def _statistics(errors: OutputErrors, xp) -> OutputErrorStatistics:
    """The statistics with the array namespace ``xp`` (``jax.numpy`` or ``numpy``)."""
    ok = errors.ok
    count = xp.sum(ok, axis=-1)

    def max_mean(values):
        masked = xp.where(ok, values, 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):  # no target ok: NaN, as jnp gives
            mean = xp.sum(masked, axis=-1) / count
        return xp.where(count > 0, xp.max(masked, axis=-1), xp.nan), xp.where(count > 0, mean, xp.nan)

    position, orientation = max_mean(errors.position_error), max_mean(errors.orientation_error)
    tilt, spin = max_mean(errors.tilt_error), max_mean(errors.spin_error)
    task = xp.where(count[..., None] > 0, xp.max(xp.where(ok[..., None], xp.abs(errors.task_error), 0.0), axis=-2), xp.nan)
    return OutputErrorStatistics(
        *position, *orientation, *tilt, *spin, xp.asarray(ok.shape[-1]), ok.shape[-1] - count, task
    )


def _tool(pose, tool_point):
    return tool_pose(pose, tool_point)[:3], rotation_from_angles(pose[3:])


def _angle(cosine, sine):
    return jnp.arctan2(sine, cosine)


def pose_errors(target_pose, achieved_pose, tool_point):
    """``(position, orientation, tilt, spin)`` errors (m, rad) between two poses (6,) at the
    tool point (3,) (see the module docstring)."""
    p_target, r_target = _tool(target_pose, tool_point)
    p_achieved, r_achieved = _tool(achieved_pose, tool_point)
    relative = r_achieved @ r_target.T
    # arccos loses precision near zero: the angle from the skew part and the trace together.
    skew = jnp.array([relative[2, 1] - relative[1, 2], relative[0, 2] - relative[2, 0], relative[1, 0] - relative[0, 1]])
    orientation = _angle((jnp.trace(relative) - 1.0) / 2.0, 0.5 * jnp.linalg.norm(skew))
    axis_target, axis_achieved = r_target[:, 2], r_achieved[:, 2]
    tilt = _angle(axis_target @ axis_achieved, jnp.linalg.norm(jnp.cross(axis_target, axis_achieved)))
    # Twist about the target's own z axis: from the quaternion of R_t^T R_a (w, z parts),
    # precise for small errors; valid below 180 deg of relative rotation.
    body = r_target.T @ r_achieved
    w = 0.5 * jnp.sqrt(jnp.maximum(1.0 + jnp.trace(body), 1e-300))
    z = (body[1, 0] - body[0, 1]) / (4.0 * w)
    spin = jnp.abs(2.0 * jnp.arctan2(z, w))
    return jnp.linalg.norm(p_achieved - p_target), orientation, tilt, spin


def _moved(pose, rotation, translation, tool_point):
    """The pose (6,) whose tool point and orientation are those of ``pose`` moved rigidly."""
    from .._kinematics.rotation import angles_from_rotation

    r = rotation @ rotation_from_angles(pose[3:])
    point = rotation @ (pose[:3] + rotation_from_angles(pose[3:]) @ tool_point) + translation
    return jnp.concatenate([point - r @ tool_point, angles_from_rotation(r)])


@program
def output_errors(
    manipulator: AbstractManipulator,
    model_params: AbstractParameters,
    true_params: AbstractParameters,
    targets: Float[ArrayLike, "N n_task"],
    tool_point=None,
    align: bool = False,
) -> OutputErrors:
    """Output errors when ``model_params`` drives the real machine ``true_params``.

    **Arguments:**

    - `targets`: (N, n_task) target task coordinates (m, rad).
    - `tool_point`: (3,) point in the platform frame, m, where the pose errors are measured;
      the model's tool point (:func:`jaxcal.internal.tool_point_of`) by default. The task error is
      always the tool's.
    - `align`: measure the errors after the rigid motion that best brings the achieved tool
      points onto the targets' (:func:`rigid_alignment` over the targets reached): what is
      left once a part set-up has fixed the frame. The errors of a model whose base frame the
      measurements could not fix (measured in an instrument's frame, see
      :mod:`jaxcal._identification.frames`) are judged so.
    """
    if tool_point is None:
        tool_point = tool_point_of(manipulator)
    tool_point = jnp.asarray(tool_point, dtype=jnp.float64)
    ik = inverse_kinematics(manipulator, model_params, targets)
    # The model's solution is close to the real machine's: a warm start for its Newton solve.
    fk = forward_kinematics(manipulator, true_params, ik.actuators, ik.configuration)
    ok = ik.converged & ik.within_stroke & fk.converged
    achieved = fk.pose
    if align:
        def point(pose):
            return _tool(pose, tool_point)[0]

        def points(poses):  # targets not reached take no part (and may be NaN)
            return jnp.where(ok[:, None], jax.vmap(point)(poses), 0.0)

        rotation, translation = rigid_alignment(points(achieved), points(ik.pose), ok)
        achieved = jax.vmap(lambda pose: _moved(pose, rotation, translation, tool_point))(achieved)
    errors = jax.vmap(lambda t, a: pose_errors(t, a, tool_point))(ik.pose, achieved)
    task_error = jax.vmap(lambda pose: task_coordinates(manipulator, pose))(achieved) - targets
    return OutputErrors(*(jnp.where(ok, e, jnp.nan) for e in errors), ok, jnp.where(ok[:, None], task_error, jnp.nan))


@program
def output_error_statistics(
    manipulator: AbstractManipulator, model_params, true_params, targets: Float[ArrayLike, "N n_task"],
    true_batched: bool = False,
    align: bool = False,
) -> OutputErrorStatistics:
    """:class:`OutputErrorStatistics` of a batch of models (leading axis B of
    ``model_params``) driving the real machine ``true_params`` (one, or a batch B when
    ``true_batched``) to ``targets`` (N, n_task), in one compiled call; fields (B,). With
    ``align``, each after its best rigid alignment (see :func:`output_errors`)."""
    in_axes = (0, 0 if true_batched else None)
    return jax.vmap(lambda m, t: output_errors(manipulator, m, t, targets, align=align).statistics(), in_axes=in_axes)(
        model_params, true_params
    )


#: Targets per compiled call of :func:`grid_output_error_statistics` (a few hundred MB of
#: kinematics per chunk at the built-in models' sizes: see :mod:`jaxcal._core.sizes`).
GRID_CHUNK = 32768


def grid_output_error_statistics(
    manipulator: AbstractManipulator, model_params, true_params, points_per_axis: int, chunk: int = GRID_CHUNK,
    progress=None,
) -> OutputErrorStatistics:
    """:class:`OutputErrorStatistics` over the whole grid :func:`jaxcal.task_grid` of
    ``points_per_axis`` points per task axis, computed ``chunk`` targets at a time: one compiled
    program of ``chunk`` targets whatever the grid (the last chunk padded with a target of its
    own, whose copies are not counted), and the grid itself never held whole. The same
    statistics as ``output_errors(...).statistics()`` over the whole grid (its means summed in
    another order: equal to rounding). ``progress(done, total)``, where given, is called after
    each chunk with the targets done so far."""
    total = int(points_per_axis) ** len(manipulator.output_range)
    chunk = max(1, min(int(chunk), total))
    blocks = (task_grid_rows(manipulator, points_per_axis, start, min(start + chunk, total))
              for start in range(0, total, chunk))

    def errors_of(targets):
        e = output_errors(manipulator, model_params, true_params, targets)
        return e.position_error, e.orientation_error, e.tilt_error, e.spin_error, e.ok, e.task_error

    maxima, sums = np.zeros(4), np.zeros(4)
    task = np.zeros(len(manipulator.output_range))
    count = done = 0
    for *errors, ok, task_error in map_in_chunks(errors_of, blocks, chunk):
        values = np.stack([e[ok] for e in errors])
        if ok.any():
            maxima = np.maximum(maxima, values.max(axis=1))
            sums += values.sum(axis=1)
            task = np.maximum(task, np.abs(task_error[ok]).max(axis=0))
        count += int(ok.sum())
        done += ok.shape[0]
        if progress is not None:
            progress(done, total)
    if count:
        means = sums / count
    else:
        maxima = means = np.full(4, np.nan)
        task = np.full_like(task, np.nan)
    interleaved = [v for pair in zip(maxima, means) for v in pair]
    return OutputErrorStatistics(*(np.float64(v) for v in interleaved), np.int64(total), np.int64(total - count), task)
