"""The contract every measurement model keeps: :func:`jaxcal.testing.check_measurement`.

One call on an instrument of your own (or a built-in one) runs the checks below, in order, and
raises :class:`MeasurementContractError` (an ``AssertionError``) at the first broken promise,
naming the instrument and what is wrong:

1. Constants: an instance of :class:`jaxcal.AbstractMeasurement`, hashable (compiled programs
   and base sets key on it); ``component_names`` unique non-empty strings, one unit per
   component in ``component_units`` (``"m"`` or ``"rad"``); ``standard_deviations`` (dof,)
   finite and positive.
2. ``nominal_parameters()``: None, or an :class:`jaxcal.AbstractParameters` whose every field
   is a finite float64 array with a unit.
3. ``read(pose, params)`` at random poses: shape (dof,), float64, finite; ``measure(pose)`` is
   the reading at the nominal parameters; called twice it returns the same; jit-compiled equals
   eager and vmapped equals a Python loop (to 1e-12 of the reading's size).
4. Derivatives (what identification differentiates): the Jacobian of the reading with respect
   to the pose and to the instrument's own parameters equals central finite differences
   (step 1e-6 m or rad) to ``rtol`` of its largest entry; every own parameter moves the reading
   at some pose (one that does not can never be identified).
5. With a ``manipulator``: the identification Jacobian of the instrumented model
   (:class:`jaxcal.Instrumented`, or the model itself for an instrument without unknowns) at
   the model's nominal geometry equals central differences of its predicted readings, every
   geometry and instrument column.

The random poses are platform poses of ``manipulator`` over its output range where one is
given, and otherwise positions within 0.3 m of the origin and angles within 0.5 rad.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._measurement.instrumented import Instrumented
from .._measurement.prediction import predict_measurements
from .jacobian import identification_jacobian
from .._kinematics.kinematics import inverse_kinematics, sample_tasks
from .._kinematics.manipulator import AbstractManipulator, nominal_parameters_of
from .._measurement.measurement import AbstractMeasurement
from .._kinematics.parameters import flatten_parameters, parameter_names
from .._core.programs import program
from .._core.seeds import key_from_seed
from .._measurement.contract import check_constants, check_parameters, fail, named

#: Tolerance of jit against eager and of vmap against a loop, relative to the readings' size.
EXECUTION_TOLERANCE = 1e-12
_STEP = 1e-6


class MeasurementReport(NamedTuple):
    """What :func:`check_measurement` measured on an instrument that keeps the contract."""

    measurement: str
    dof: int
    n_parameters: int  # the instrument's own unknowns
    poses: int
    max_execution_error: float  # jit vs eager and vmap vs loop, in the readings' units
    pose_jacobian_error: float  # relative to the Jacobian's largest entry
    parameter_jacobian_error: float  # relative; 0.0 without own parameters
    model_jacobian_error: float  # relative; nan without a manipulator


def check_measurement(
    measurement: AbstractMeasurement,
    manipulator: AbstractManipulator = None,
    *,
    n_poses: int = 8,
    seed: int = 0,
    rtol: float = 1e-6,
) -> MeasurementReport:
    """Run the contract checks of :mod:`jaxcal._identification.measurement_contract` on ``measurement``.

    **Arguments:**

    - `measurement`: an instance of a :class:`jaxcal.AbstractMeasurement` subclass.
    - `manipulator`: a model to check it with (check 5; its platform poses are the random
      poses), or None.
    - `n_poses`: random poses (8); `seed`: seed of their ``jax.random`` key (0).
    - `rtol`: largest difference between a Jacobian and central differences, relative to its
      largest entry (1e-6).

    Returns a :class:`MeasurementReport`; raises :class:`MeasurementContractError` naming what
    is wrong (an exception raised in the instrument's own code is named by its method, file
    and line).
    """
    return named(measurement, lambda label: _check(measurement, manipulator, label, n_poses, seed, rtol))


def _check(measurement, manipulator, label, n_poses, seed, rtol):
    dof = check_constants(measurement, label)
    own = check_parameters(measurement, label)
    poses = _random_poses(manipulator, key_from_seed(seed), n_poses)
    execution = _check_reading(measurement, own, poses, dof, label)
    pose_error = _relative_error(*_jacobian_and_differences(lambda p: measurement.read(p, own), poses[0]))
    if pose_error > rtol:
        fail(label, f"the derivative of read() with respect to the pose differs from central differences by {pose_error:.2e} (relative)")
    parameter_error = 0.0
    if own is not None:
        parameter_error = _check_own_columns(measurement, own, poses, label, rtol)
    model_error = float("nan")
    if manipulator is not None:
        model_error = _check_with_model(measurement, manipulator, label, rtol)
    return MeasurementReport(label, dof, 0 if own is None else len(parameter_names(own)), n_poses, execution,
                             pose_error, parameter_error, model_error)


def _random_poses(manipulator, key, n_poses):
    if manipulator is None:
        scale = jnp.array([0.3, 0.3, 0.3, 0.5, 0.5, 0.5])
        return scale * jax.random.uniform(key, (n_poses, 6), jnp.float64, -1.0, 1.0)
    params = nominal_parameters_of(manipulator)
    ik = inverse_kinematics(manipulator, params, sample_tasks(manipulator, key, n_poses))
    return jax.vmap(lambda c: manipulator.platform_pose(c, params))(ik.configuration)


def _check_reading(m, own, poses, dof, label) -> float:
    readings = [np.asarray(m.read(p, own)) for p in poses]
    first = readings[0]
    if first.shape != (dof,) or first.dtype != np.float64:
        fail(label, f"read() must return a float64 array of shape ({dof},), got {first.dtype} {first.shape}")
    for j, r in enumerate(readings):
        if not np.all(np.isfinite(r)):
            fail(label, f"read() is not finite at the pose {np.asarray(poses[j]).tolist()}")
    if np.max(np.abs(np.asarray(m.read(poses[0], own)) - first)) != 0.0:
        fail(label, "read() returns different readings for the same pose: it reads state outside its arguments")
    if np.max(np.abs(np.asarray(m.measure(poses[0])) - np.asarray(m.read(poses[0], m.nominal_parameters())))) != 0.0:
        fail(label, "measure(pose) differs from read(pose, nominal_parameters())")
    loop = np.stack(readings)
    jitted = np.asarray(jax.vmap(program(lambda p, o: m.read(p, o)), in_axes=(0, None))(poses, own))
    eager = np.stack([np.asarray(jax.jit(lambda p, o: m.read(p, o))(p, own)) for p in poses[:2]])
    size = max(1.0, float(np.max(np.abs(loop))))
    execution = max(float(np.max(np.abs(jitted - loop))), float(np.max(np.abs(eager - loop[:2]))))
    if execution > EXECUTION_TOLERANCE * size:
        fail(label, f"jit/vmap of read() differs from a loop of eager calls by {execution:.2e}")
    return execution


def _jacobian_and_differences(f, x):
    """``(jacfwd of f at x, central differences of f at x)``, both (dof, len(x)); one compiled
    program for every difference."""
    f = jax.jit(f)
    jac = np.asarray(jax.jit(jax.jacfwd(f))(x))
    columns = []
    for j in range(x.shape[0]):
        step = jnp.zeros_like(x).at[j].set(_STEP)
        columns.append((np.asarray(f(x + step)) - np.asarray(f(x - step))) / (2 * _STEP))
    return jac, np.stack(columns, axis=-1)


def _relative_error(jac, differences) -> float:
    return float(np.max(np.abs(jac - differences)) / max(float(np.max(np.abs(jac))), 1e-300))


def _check_own_columns(m, own, poses, label, rtol) -> float:
    flat, unflatten = flatten_parameters(own)
    names = parameter_names(own)
    jac = np.stack([np.asarray(jax.jacfwd(lambda x: m.read(p, unflatten(x)))(flat)) for p in poses])  # (N, dof, k)
    moved = np.max(np.abs(jac), axis=(0, 1))
    for name, size in zip(names, moved):
        if size == 0.0:
            fail(label, f"its parameter {name} does not change the reading at any pose: it cannot be identified")
    error = _relative_error(*_jacobian_and_differences(lambda x: m.read(poses[0], unflatten(x)), flat))
    if error > rtol:
        fail(label, f"the derivative of read() with respect to its own parameters differs from central differences by {error:.2e} (relative)")
    return error


def _check_with_model(m, manipulator, label, rtol) -> float:
    model = Instrumented(manipulator, m) if m.nominal_parameters() is not None else manipulator
    params = nominal_parameters_of(model)
    ik = inverse_kinematics(model, params, sample_tasks(model, jax.random.PRNGKey(1), 2))
    jac = np.asarray(identification_jacobian(model, params, ik.actuators, m).jacobian)  # (2, dof, n)
    flat, unflatten = flatten_parameters(params)

    def readings(x):
        return predict_measurements(model, unflatten(x), ik.actuators, m)[0]

    columns = []
    for j in range(flat.shape[0]):
        step = jnp.zeros_like(flat).at[j].set(_STEP)
        columns.append((np.asarray(readings(flat + step)) - np.asarray(readings(flat - step))) / (2 * _STEP))
    error = _relative_error(jac, np.stack(columns, axis=-1))
    if error > rtol:
        fail(label, f"the identification Jacobian on {manipulator.name} differs from central differences by {error:.2e} (relative)")
    return error
