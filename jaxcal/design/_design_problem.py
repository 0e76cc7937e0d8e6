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

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._arrays import device_array
from .._config import require_float64
from .._contact import touches
from .._errors import JaxcalInputError
from .._identifiability import resolve_identified
from .._jacobian import identification_jacobian
from .._kinematics import check_batch_shape, forward_kinematics, inverse_kinematics, task_grid
from .._instrumented import check_instrument
from .._manipulator import AbstractManipulator, nominal_parameters_of
from .._measurement import AbstractMeasurement, Measurement
from .._parameters import AbstractParameters, flatten_parameters
from .._rotation import rotation_from_angles

#: Target grid points per task axis, per model name (the study's evaluation grids); other
#: models get :data:`DEFAULT_POINTS_PER_AXIS`.
TARGET_POINTS = {"3prs": 7, "ru-pus-prs": 15, "hexapod": 3}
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


@eqx.filter_jit
def tool_frame_jacobian(manipulator, params, identified: tuple, targets, tool_point):
    """(M, 6, n) derivatives of the tool point position and tool axis at the targets (M, n_task)
    with respect to the identified flat parameters (SI units), at the geometry ``params``;
    the actuator commands are the inverse kinematics of ``params``, held fixed (the controller's
    commands), and forward kinematics is differentiated implicitly."""
    flat, unflatten = flatten_parameters(params)
    index = jnp.asarray(identified)
    point = jnp.asarray(tool_point, dtype=jnp.float64)
    ik = inverse_kinematics(manipulator, params, targets)

    def one(q, start):
        def frame(selected):
            return _tool_frame(manipulator, unflatten(flat.at[index].set(selected)), q, start, point)

        return jax.jacfwd(frame)(flat[index])

    return jax.vmap(one)(ik.actuators, jax.lax.stop_gradient(ik.configuration))


@eqx.filter_jit
def weighted_plan_jacobian(manipulator, params, measurement, identified: tuple, tasks):
    """``(J_w (N * dof, n), ok (N,))``: the weighted identification Jacobian at the poses
    ``tasks`` (N, n_task), commanded by the inverse kinematics of ``params``, and whether each
    pose is reached (inverse kinematics converged inside the stroke, forward kinematics
    converged). Differentiable with respect to ``tasks`` and ``params`` (to second order
    through the implicit kinematics)."""
    ik = inverse_kinematics(manipulator, params, tasks)
    start = jax.lax.stop_gradient(ik.configuration)
    jac = identification_jacobian(manipulator, params, ik.actuators, measurement, identified, start)
    ok = ik.converged & ik.within_stroke & jac.converged
    return jac.weighted(measurement), ok


def plan_jacobian(problem: DesignProblem, tasks):
    """(N * dof, n) the design Jacobian ``J = J_w diag(1 / d)`` of the plan ``tasks``
    (N, n_task), m and rad (see the module docstring)."""
    jacobian, _ = weighted_plan_jacobian(
        problem.manipulator, problem.params, problem.measurement, problem.identified, tasks
    )
    return jacobian / problem.column_scale


def _target_point(measurement, manipulator) -> tuple:
    """The platform point (m) whose pose the targets are: the pose measurement's tool point,
    or, for another instrument, the model's ``measurement_point``."""
    return measurement.tool_point if isinstance(measurement, Measurement) else manipulator.measurement_point


def with_geometry(problem: DesignProblem, manipulator: AbstractManipulator) -> DesignProblem:
    """The same problem (measurement, identified set, column scale, targets) for another
    geometry of the same model: its nominal parameters and task Jacobian recomputed.
    Traceable: the design dimensions of ``manipulator`` may be JAX tracers."""
    params = nominal_parameters_of(manipulator)
    target_jacobian = tool_frame_jacobian(
        manipulator, params, problem.identified, problem.targets, _target_point(problem.measurement, manipulator)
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
      ``"complete"`` or parameter names / flat indices (see :func:`jaxcal.resolve_identified`).
    - `points_per_axis`: the target grid over the output range (:data:`TARGET_POINTS`).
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
            points_per_axis = TARGET_POINTS.get(manipulator.name, DEFAULT_POINTS_PER_AXIS)
        if isinstance(points_per_axis, bool) or not isinstance(points_per_axis, int) or points_per_axis < 2:
            raise JaxcalInputError(f"points_per_axis must be an integer >= 2, got {points_per_axis!r}")
        targets = task_grid(manipulator, points_per_axis)
    targets = check_batch_shape(targets, len(manipulator.task_components), "targets", manipulator)
    if targets.ndim != 2:
        raise JaxcalInputError("targets must be a batch (M, n_task)")
    params = nominal_parameters_of(manipulator)
    # The checks and the column scale on the host: no program of their own.
    reference, ok = jax.device_get(weighted_plan_jacobian(manipulator, params, measurement, index, targets))
    if not np.all(ok):
        raise JaxcalInputError(f"the kinematics of {manipulator.name} fail at some target of the output range")
    scale = np.linalg.norm(reference, axis=0) / np.sqrt(targets.shape[0])
    if not np.all(scale > 0):
        raise JaxcalInputError("an identified parameter has no effect at any target: it cannot be identified")
    problem = DesignProblem(
        manipulator, measurement, index, params, device_array(scale), targets, device_array(np.zeros((0, 6, len(index))))
    )
    return with_geometry(problem, manipulator)
