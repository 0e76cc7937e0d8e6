"""Compensation and evaluation: how well a model drives the real machine to its targets.

For target task coordinates (N, n_task) over the output range, the controller takes actuator
commands from the inverse kinematics of a model (the nominal one before calibration, the
identified one after); the real machine executes them (forward kinematics with the true
parameters). The *target pose* is the full pose the model predicts for those commands: its task
components are the targets, and its parasitic components are the ones the model expects (and
that, on a hybrid machine, the serial axes would take up). The output error is achieved minus
target, at the tool point:

- position error: ``|p_achieved - p_target|`` of the tool point, m;
- orientation error: the angle of ``R_achieved R_target^T``, rad.
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from ._kinematics import forward_kinematics, inverse_kinematics
from ._manipulator import AbstractManipulator, AbstractParameters
from ._rotation import rotation_from_angles


class OutputErrors(eqx.Module):
    """Output errors at N targets.

    **Fields:**

    - `position_error`: (N,) m.
    - `orientation_error`: (N,) rad.
    - `ok`: (N,) the commands were found (inverse kinematics converged inside the stroke) and
      executed (forward kinematics converged).
    """

    position_error: jax.Array
    orientation_error: jax.Array
    ok: jax.Array

    def summary(self) -> dict:
        """Maximum and mean of each error over the targets (floats, m and rad)."""
        return {
            "max_position_error_m": float(jnp.max(self.position_error)),
            "mean_position_error_m": float(jnp.mean(self.position_error)),
            "max_orientation_error_rad": float(jnp.max(self.orientation_error)),
            "mean_orientation_error_rad": float(jnp.mean(self.orientation_error)),
            "all_targets_ok": bool(jnp.all(self.ok)),
        }


def _tool(pose, tool_point):
    rotation = rotation_from_angles(pose[3:])
    return pose[:3] + rotation @ tool_point, rotation


@eqx.filter_jit
def output_errors(
    manipulator: AbstractManipulator,
    model_params: AbstractParameters,
    true_params: AbstractParameters,
    targets,
    tool_point=None,
) -> OutputErrors:
    """Output errors when ``model_params`` drives the real machine ``true_params``.

    **Arguments:**

    - `targets`: (N, n_task) target task coordinates.
    - `tool_point`: (3,) point in the platform frame, m; the model's ``measurement_point``
      by default.
    """
    if tool_point is None:
        tool_point = manipulator.measurement_point
    tool_point = jnp.asarray(tool_point, dtype=jnp.float64)
    ik = inverse_kinematics(manipulator, model_params, targets)
    # The model's solution is close to the real machine's: a warm start for its Newton solve.
    fk = forward_kinematics(manipulator, true_params, ik.actuators, ik.configuration)

    def errors(target_pose, achieved_pose):
        p_target, r_target = _tool(target_pose, tool_point)
        p_achieved, r_achieved = _tool(achieved_pose, tool_point)
        relative = r_achieved @ r_target.T
        cos_angle = jnp.clip((jnp.trace(relative) - 1.0) / 2.0, -1.0, 1.0)
        # arccos loses precision near zero: take the angle from the skew part as well.
        skew = jnp.array(
            [relative[2, 1] - relative[1, 2], relative[0, 2] - relative[2, 0], relative[1, 0] - relative[0, 1]]
        )
        angle = jnp.arctan2(0.5 * jnp.linalg.norm(skew), cos_angle)
        return jnp.linalg.norm(p_achieved - p_target), angle

    position, orientation = jax.vmap(errors)(ik.pose, fk.pose)
    return OutputErrors(position, orientation, ik.converged & ik.within_stroke & fk.converged)


@eqx.filter_jit
def output_error_statistics(manipulator: AbstractManipulator, model_params, true_params, targets) -> dict:
    """Output-error statistics of a batch of models (leading axis B of ``model_params``)
    driving the real machine ``true_params`` (one, or a batch B) to ``targets`` (N, n_task).

    Returns ``{"max_position_error_m", "mean_position_error_m", "max_orientation_error_rad",
    "mean_orientation_error_rad", "all_targets_ok"}``, each (B,): :meth:`OutputErrors.summary`
    for every model, in one compiled call.
    """
    batch = jax.tree_util.tree_leaves(model_params)[0].shape[0]
    if jax.tree_util.tree_leaves(true_params)[0].ndim == jax.tree_util.tree_leaves(model_params)[0].ndim - 1:
        true_params = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (batch, *a.shape)), true_params)

    def one(model, true):
        errors = output_errors(manipulator, model, true, targets)
        return {
            "max_position_error_m": jnp.max(errors.position_error),
            "mean_position_error_m": jnp.mean(errors.position_error),
            "max_orientation_error_rad": jnp.max(errors.orientation_error),
            "mean_orientation_error_rad": jnp.mean(errors.orientation_error),
            "all_targets_ok": jnp.all(errors.ok),
        }

    return jax.vmap(one)(model_params, true_params)
