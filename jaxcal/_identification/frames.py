"""Measurement frames identified with the geometry: the instrument's frame and the measured point.

A campaign rarely measures in the manipulator's base frame at a known point. A laser tracker
measures in its own frame (the *instrument frame*), at a reflector or a 6-DOF probe whose place
on the platform (the *target point*) is known only roughly. :class:`MeasurementFrames` wraps
any manipulator so that both become parameters, identified jointly with its geometry:

    measured = T_IB (pose of the target frame in the base frame),

with ``T_IB`` the pose of the base frame in the instrument frame, position ``t`` (m) and angles
``a`` (rad, the convention of the platform orientation): a point ``p_B`` of the base frame is at
``t + R(a) p_B`` in the instrument frame, an orientation ``R_B`` is ``R(a) R_B``. The target
frame has the platform's axes and its origin at ``target_point`` (platform frame, m).

The parameters are :class:`FramedParameters`: the manipulator's own geometry, then
``instrument_position`` (x, y, z, m), ``instrument_angles`` (alpha, beta, gamma, rad) and
``target_point`` (x, y, z, m), each only where it is identified. The wrapper is a manipulator
written against the public model API, so everything that identifies (problems, stages, rules,
uncertainty, robust losses, priors, identifiability) takes it unchanged.

**The datum.** Measuring in its own frame, the instrument cannot tell where the base frame is:
a rigid motion of the whole base (every base joint moved together) and the opposite change of
``T_IB`` give the same measurements; so do a shift of the target point and the opposite shift
of every platform joint. The instrument transform adds 6 freedoms and the target point 3 that
the geometry already has: the frame parameters are the wrapper's
:attr:`~MeasurementFrames.gauge_parameters`. The base set keeps the geometric parameters the
manipulator's own base set has and adds the frame parameters
(:func:`jaxcal.internal.base_parameter_indices`), and a :class:`jaxcal.CalibrationProblem` fixes the
duplicated freedoms by one datum constraint each (``CalibrationProblem.datum_rows``): of all
the parameter sets that explain the measurements equally, it takes the one whose geometry lies
closest to the reference (nominal) geometry in tolerance units (0.1 mm, 1 mrad), the inner
constraints of free-network adjustment. That *defines* the base frame (and, for an unknown
target, the platform frame) of the calibrated model: the frame in which the machine best fits
its drawing, as a coordinate measuring machine aligns a part to its CAD model.

Why not hold some geometric parameters at nominal instead (a 3-2-1 datum)? Because the
parameters a rank-revealing choice holds are not the ones the data determine best: on the
3-PRS, holding the three actuator offsets and three base point coordinates left a rotation of
the base that the data see only through the difference between an actuator offset and a link
length, and least squares found the base tilted by 14 mrad at the noise level of the residual
(13 mm of output error in the base frame). The inner constraints spread the datum over every
geometric parameter and have no such weak direction.

A real machine's geometry, expressed in the frame its datum defines, satisfies the datum:
:func:`datum_true_parameters` takes any geometry there (a first-order projection), and
:func:`jaxcal.simulate_measurements` of the wrapper measures such a machine, so that an
evaluation in the base frame compares like with like.

Orientation angles measured in a turned instrument frame keep the convention's range
(``|beta| < pi / 2``, alpha and gamma in ``(-pi, pi]``): an instrument frame turned so far that
measured alpha or gamma reach ``+-pi`` would wrap them and is not supported.
"""

from typing import ClassVar, Optional

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._measurement.data import CalibrationData
from .._core.errors import JaxcalInputError
from .identifiability import base_parameter_indices, resolve_second_stage
from .._measurement.prediction import predict_measurements
from .jacobian import identification_jacobian
from .._kinematics.kinematics import inverse_kinematics, sample_tasks
from .._kinematics.manipulator import AbstractManipulator, WrappedManipulator, nominal_parameters_of, tool_point_of
from .._measurement.measurement import Measurement
from .._kinematics.parameters import AbstractParameters, flatten_parameters, parameter_names, parameter_units
from .datum import datum_metric, gauge_basis
from .._kinematics.rotation import angles_from_rotation, rigid_alignment, rotation_from_angles
from .._kinematics.small_linalg import small_matmul
from .._core.seeds import key_from_seed

_XYZ = ("x", "y", "z")

#: Names of the frame fields of :class:`FramedParameters`, in their flat order.
FRAME_FIELDS = ("instrument_position", "instrument_angles", "target_point")


class FramedParameters(AbstractParameters):
    """A manipulator's parameters with its measurement frames (see the module docstring).

    **Fields:**

    - `geometry`: the manipulator's own parameters (their names are unchanged).
    - `instrument_position`: (3,) the base frame's origin in the instrument frame, m; None when
      the measurements are in the base frame.
    - `instrument_angles`: (3,) the base frame's orientation in the instrument frame
      (alpha, beta, gamma), rad; None likewise.
    - `target_point`: (3,) the measured point in the platform frame, m; None when it is known
      (then it is the measurement model's ``tool_point``).
    """

    geometry: AbstractParameters
    instrument_position: Optional[jax.Array] = None
    instrument_angles: Optional[jax.Array] = None
    target_point: Optional[jax.Array] = None

    component_labels: ClassVar[dict] = {
        "instrument_position": _XYZ,
        "instrument_angles": ("alpha", "beta", "gamma"),
        "target_point": _XYZ,
    }
    units: ClassVar[dict] = {"instrument_position": "m", "instrument_angles": "rad", "target_point": "m"}


class MeasurementFrames(WrappedManipulator):
    """``manipulator`` as seen by an instrument in its own frame, at an unknown point.

    **Arguments:**

    - `manipulator`: any manipulator.
    - `instrument`: whether the measurements are in the instrument's frame (identify the
      6-parameter instrument transform), not the base frame.
    - `target`: None when the measured point is known (the measurement model's ``tool_point``
      then gives it), or its starting value (3 numbers, platform frame, m) when it is identified.

    Name, actuators, configuration, stroke and output range are the manipulator's; the pose is
    that of the target frame in the instrument frame; ``measurement_point`` is the platform
    origin when the target is identified (the pose already carries it), the manipulator's
    otherwise. Inverse kinematics of the wrapper takes task coordinates of that pose; to command
    the machine, use the manipulator itself with ``params.geometry``.
    """

    manipulator: AbstractManipulator = eqx.field(static=True)
    instrument: bool = eqx.field(static=True, default=True)
    target: Optional[tuple] = eqx.field(static=True, default=None)

    def __check_init__(self):
        if not isinstance(self.manipulator, AbstractManipulator):
            raise JaxcalInputError(f"manipulator must be an AbstractManipulator, got {type(self.manipulator).__name__}")
        if isinstance(self.manipulator, MeasurementFrames):
            raise JaxcalInputError("the manipulator already has its measurement frames")
        if self.target is not None:
            if len(self.target) != 3 or not all(np.isfinite(float(v)) for v in self.target):
                raise JaxcalInputError(f"target must be None or 3 finite numbers (m), got {self.target!r}")
        if not (self.instrument or self.target is not None):
            raise JaxcalInputError("nothing to identify: give instrument=True or a target start")
        clash = set(FRAME_FIELDS) & set(parameter_names(nominal_parameters_of(self.manipulator)))
        if clash:
            raise JaxcalInputError(f"model {self.manipulator.name!r} has a parameter named like a frame field: {sorted(clash)}")

    @property
    def measurement_point(self):
        return (0.0, 0.0, 0.0) if self.target is not None else self.manipulator.measurement_point

    @property
    def tool_point(self):
        """The wrapped manipulator's tool point; the target frame's origin (the pose already
        carries the target) when the target is identified."""
        return (0.0, 0.0, 0.0) if self.target is not None else tool_point_of(self.manipulator)

    @property
    def gauge_parameters(self) -> tuple:
        """The frame parameters' flat indices (after the geometry's): they duplicate freedoms of
        the geometry, which the datum fixes (see the module docstring)."""
        n = self.n_geometry
        return tuple(range(n, n + 6 * self.instrument + 3 * (self.target is not None)))

    # The model API.

    def nominal_parameters(self) -> FramedParameters:
        """The manipulator's nominal geometry, the instrument frame at the base frame (zero
        transform) and the target at its starting value."""
        zeros = jnp.zeros(3, dtype=jnp.float64)
        return FramedParameters(
            geometry=nominal_parameters_of(self.manipulator),
            instrument_position=zeros if self.instrument else None,
            instrument_angles=zeros if self.instrument else None,
            target_point=None if self.target is None else jnp.asarray(self.target, dtype=jnp.float64),
        )

    def platform_pose(self, configuration, params):
        pose = self.manipulator.platform_pose(configuration, params.geometry)
        position, rotation = pose[:3], rotation_from_angles(pose[3:])
        if params.target_point is not None:
            position = position + small_matmul(rotation, params.target_point)
        if params.instrument_position is None:
            return jnp.concatenate([position, pose[3:]])
        turn = rotation_from_angles(params.instrument_angles)
        position = params.instrument_position + small_matmul(turn, position)
        return jnp.concatenate([position, angles_from_rotation(small_matmul(turn, rotation))])

    # Between the wrapper's parameters and the manipulator's.

    def framed(self, geometry: AbstractParameters, instrument_pose=None, target_point=None) -> FramedParameters:
        """:class:`FramedParameters` of ``geometry`` with the instrument frame at
        ``instrument_pose`` (6,: x, y, z in m, alpha, beta, gamma in rad; zero by default) and
        the target at ``target_point`` (3,, m; the starting value by default)."""
        nominal = nominal_parameters_of(self)
        pose = jnp.zeros(6) if instrument_pose is None else jnp.asarray(instrument_pose, dtype=jnp.float64)
        if pose.shape != (6,):
            raise JaxcalInputError(f"instrument_pose must have 6 entries (x, y, z in m, alpha, beta, gamma in rad), got shape {pose.shape}")
        target = nominal.target_point if target_point is None else jnp.asarray(target_point, dtype=jnp.float64)
        return FramedParameters(
            geometry=geometry,
            instrument_position=pose[:3] if self.instrument else None,
            instrument_angles=pose[3:] if self.instrument else None,
            target_point=target if self.target is not None else None,
        )


def frame_values(params: FramedParameters) -> dict:
    """The frame parameters as plain numbers: ``{"instrument_position_m": [3] or None,
    "instrument_angles_rad": [3] or None, "target_point_m": [3] or None}``."""

    def listed(value):
        return None if value is None else np.asarray(value, dtype=np.float64).tolist()

    return {
        "instrument_position_m": listed(params.instrument_position),
        "instrument_angles_rad": listed(params.instrument_angles),
        "target_point_m": listed(params.target_point),
    }


def _framed_rows(frames: MeasurementFrames, geometry: AbstractParameters, dof: int, n_poses: int = 50, seed: int = 0):
    """The weighted ``dof``-DOF rows (rows, n_params) of ``frames`` at ``geometry`` (frames at
    their nominal values), at ``n_poses`` random poses the nominal model commands; NumPy."""
    own = frames.manipulator
    tasks = sample_tasks(own, key_from_seed(seed), n_poses)
    actuators = inverse_kinematics(own, nominal_parameters_of(own), tasks).actuators
    at = eqx.tree_at(lambda p: p.geometry, nominal_parameters_of(frames), geometry)
    measurement = Measurement(dof=dof, tool_point=frames.measurement_point)
    jac = identification_jacobian(frames, at, actuators, measurement)
    if not bool(jnp.all(jac.converged)):
        raise JaxcalInputError(f"forward kinematics of {own.name} failed at a random pose of this geometry")
    return np.asarray(jac.weighted(measurement))


def identified_set(frames: MeasurementFrames, dof: int = 6) -> tuple:
    """The flat indices a calibration of ``frames`` identifies in its last stage, for the
    complete model's base sets under ``dof``-DOF measurement: the generic base set where the
    manipulator has two stages, the base set otherwise (gauge parameters included)."""
    measurement = Measurement(dof=dof, tool_point=frames.measurement_point)
    return resolve_second_stage(frames, measurement, "complete") or base_parameter_indices(frames, 6)


def gauge_directions(frames: MeasurementFrames, geometry: AbstractParameters = None, dof: int = 6):
    """``(identified, directions, unseen, scale)``: the set :func:`identified_set`; the (n, k)
    directions, in parameter units (m, rad), along which the parameters at ``geometry``
    (nominal by default; the frames at their nominal values) can move without changing what
    ``dof``-DOF measurement sees, one per gauge parameter; and, in the column-scaled
    coordinates ``x = scale * p`` of its Jacobian, the (n, n) projector onto the directions the
    geometry cannot show (see ``jaxcal._identification.datum.gauge_basis``)."""
    if geometry is None:
        geometry = nominal_parameters_of(frames.manipulator)
    identified = identified_set(frames, dof)
    rows = _framed_rows(frames, geometry, dof)[:, list(identified)]
    scale = np.linalg.norm(rows, axis=0)
    is_gauge = np.isin(np.asarray(identified), frames.gauge_parameters)
    basis, unseen = gauge_basis(jnp.asarray(rows / scale), is_gauge)
    return identified, np.asarray(basis) / scale[:, None], np.asarray(unseen), scale


def initial_alignment(
    frames: MeasurementFrames, data: CalibrationData, measurement: Measurement, reference: FramedParameters = None
) -> FramedParameters:
    """Where to start the identification: ``reference`` (the nominal frame parameters by
    default) with the instrument transform replaced by the best rigid fit of the positions the
    reference model predicts in the base frame onto the measured ones (poses of positive row
    weight). Gauss-Newton from a zero transform would start metres and radians away.

    Raises :class:`jaxcal.JaxcalInputError` when forward kinematics fails at a pose or the
    measured positions do not span a plane.
    """
    if reference is None:
        reference = nominal_parameters_of(frames)
    if not frames.instrument:
        return reference
    at_base = eqx.tree_at(
        lambda p: (p.instrument_position, p.instrument_angles), reference, (jnp.zeros(3), jnp.zeros(3))
    )
    predicted, converged = predict_measurements(frames, at_base, data.actuators, measurement)
    converged = np.asarray(converged)
    if not converged.all():
        raise JaxcalInputError(
            f"forward kinematics of the reference model failed at pose {int(np.flatnonzero(~converged)[0]) + 1}"
        )
    use = np.asarray(data.row_weights) > 0
    measured = np.asarray(data.measured)[use, :3]
    spread = np.linalg.svd(measured - measured.mean(axis=0), compute_uv=False)
    if spread[1] <= 1e-9 * max(spread[0], 1e-300):
        raise JaxcalInputError(
            "the measured positions lie on a line: the instrument frame cannot be aligned (measure poses that span a plane)"
        )
    rotation, translation = rigid_alignment(predicted[:, :3], data.measured[:, :3], jnp.asarray(use))
    return eqx.tree_at(
        lambda p: (p.instrument_position, p.instrument_angles),
        reference,
        (translation, angles_from_rotation(rotation)),
    )


def datum_true_parameters(frames: MeasurementFrames, geometry: AbstractParameters, dof: int = 6) -> AbstractParameters:
    """``geometry`` (the manipulator's parameters) moved, along the directions the frames
    duplicate, to satisfy the datum (see the module docstring): a real machine's geometry in
    the frame its datum defines, to first order.

    The datum is judged as the identification judges it: at this geometry, on the set a
    calibration identifies (:func:`identified_set`). The errors of the parameters outside it
    are first carried over to the identified ones whose effect they have (least squares on the
    Jacobian's columns, as :func:`jaxcal.identifiability` writes its combinations), and the
    shift that makes that equivalent geometry satisfy the datum is applied to the identified
    parameters."""
    identified, directions, unseen, scale = gauge_directions(frames, geometry, dof)
    geo = [k for k, i in enumerate(identified) if i < frames.n_geometry]
    base = np.asarray([identified[k] for k in geo])
    outside = np.asarray([j for j in range(frames.n_geometry) if j not in set(base.tolist())], dtype=int)
    flat, unflatten = flatten_parameters(geometry)
    nominal, _ = flatten_parameters(nominal_parameters_of(frames.manipulator))
    deviation = np.asarray(flat - nominal)
    equivalent = deviation[base]
    if outside.size:  # their effect, as that of the identified parameters
        rows = _framed_rows(frames, geometry, dof)
        absorbed, *_ = np.linalg.lstsq(rows[:, base], rows[:, outside], rcond=None)
        equivalent = equivalent + absorbed @ deviation[outside]
    metric = datum_metric(parameter_units(geometry), base)
    g = directions[geo]  # (n_base, k)
    seen = scale[geo] * equivalent  # in x coordinates, less what the geometry cannot show
    seen = (seen - unseen[np.ix_(geo, geo)] @ seen) / scale[geo]
    shift = g @ np.linalg.solve(g.T @ (metric[:, None] * g), g.T @ (metric * seen))
    return unflatten(flat.at[jnp.asarray(base)].add(-jnp.asarray(shift)))
