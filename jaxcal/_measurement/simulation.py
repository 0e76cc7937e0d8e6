"""Simulated "real" manipulators and their measurements, for tests, studies and the CLI.

A real manipulator is the nominal one plus independent Gaussian errors on every complete
geometric parameter: standard deviation ``length_error`` (default 0.1 mm) on lengths and
positions, ``angle_error`` (default 1 mrad) on angles. Its measurements are taken at poses
sampled uniformly over the output range: the controller commands the actuator inputs that the
*nominal* model's inverse kinematics gives for each sampled target, the real machine moves to
its own forward kinematics of those inputs, and the instrument adds Gaussian noise with the
measurement model's standard deviations (default 5 um and 2e-5 rad).
"""

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, PRNGKeyArray

from .._core.arrays import device_array
from .contact import touches, touching_actuators
from .data import CalibrationData
from .prediction import predict_measurements
from .._kinematics.kinematics import inverse_kinematics, sample_tasks, within_stroke
from .._kinematics.manipulator import AbstractManipulator, nominal_parameters_of
from .measurement import Measurement
from .._kinematics.parameters import AbstractParameters, flatten_parameters, parameter_units
from .._core.programs import program
from .._core.seeds import key_from_seed
from .._core.sizes import check_memory, kinematics_bytes

#: Default standard deviation of length / position errors, m.
LENGTH_ERROR = 1e-4
#: Default standard deviation of angle errors, rad.
ANGLE_ERROR = 1e-3


def keys_from_seed(seed: int, count: int = 2) -> tuple:
    """``count`` independent ``jax.random`` keys, ``jax.random.split(key)`` of the seed's key
    (any non-negative integer: :func:`jaxcal._core.seeds.key_from_seed`), in one compiled program
    whatever the seed (run op by op, four programs)."""
    return _split_key(key_from_seed(seed), int(count))


@program
def _split_key(key, count: int) -> tuple:
    return tuple(jax.random.split(key, count))


@program
def perturb_parameters(
    params: AbstractParameters, key: PRNGKeyArray, length_error=LENGTH_ERROR, angle_error=ANGLE_ERROR
) -> AbstractParameters:
    """``params`` plus Gaussian errors on every entry (std ``length_error`` m, ``angle_error`` rad)."""
    flat, unflatten = flatten_parameters(params)
    scale = jnp.array([length_error if u == "m" else angle_error for u in parameter_units(params)])
    return unflatten(flat + scale * jax.random.normal(key, flat.shape, dtype=flat.dtype))


#: A contact campaign draws this many times the poses it keeps (see :func:`simulate_measurements`).
CONTACT_DRAWS = 2


@program
def simulate_measurements(
    manipulator: AbstractManipulator,
    true_params: AbstractParameters,
    measurement: Measurement,
    key: PRNGKeyArray,
    n_poses: int,
    noise: bool = True,
) -> tuple[CalibrationData, Bool[Array, ""]]:
    """``(data, converged)``: simulated :class:`CalibrationData` of the real machine
    ``true_params`` at ``n_poses`` random poses, and whether every pose worked (bool scalar).

    For a contact (:attr:`jaxcal.AbstractMeasurement.touches`), each pose is the one nearest a
    drawn one where the real machine touches (:func:`jaxcal.internal.touching_actuators`), and the
    readings are the noise alone: :data:`CONTACT_DRAWS` times ``n_poses`` poses are drawn and
    the first ``n_poses`` from which the machine reaches the contact inside its stroke are kept
    (as an operator skips a pose the machine cannot bring into contact); ``converged`` says
    whether there were that many.

    ``key`` is split into one key for the poses and one for the noise. Jit- and vmap-compatible
    (vmap over ``key`` and ``true_params`` for Monte Carlo). The commands are those the
    nominal inverse kinematics of ``manipulator.commanded`` gives for targets drawn over its
    output range: for a :class:`jaxcal.MeasurementFrames`, the wrapped manipulator's, measured
    through the frames (``true_params`` a :class:`jaxcal.internal.FramedParameters`).
    """
    commanded = manipulator.commanded  # for jaxcal.MeasurementFrames: the manipulator it wraps
    contact = touches(measurement)
    # Checked while the program is traced: before anything of it is allocated.
    draws = n_poses * (CONTACT_DRAWS if contact else 1)
    check_memory(kinematics_bytes(commanded, draws), f"simulating {n_poses} poses of {manipulator.name}",
                 "lower n_poses (--poses)")
    pose_key, noise_key = jax.random.split(key)
    tasks = sample_tasks(commanded, pose_key, n_poses * (CONTACT_DRAWS if contact else 1))
    ik = inverse_kinematics(commanded, nominal_parameters_of(commanded), tasks)
    actuators, ok = ik.actuators, ik.converged & ik.within_stroke
    if contact:  # the real machine driven from there until it touches
        actuators, touching = touching_actuators(manipulator, true_params, measurement, actuators)
        ok = ik.converged & touching & within_stroke(commanded, actuators)
        kept = jnp.argsort(~ok, stable=True)[:n_poses]  # the first n_poses that touch
        actuators, ok = actuators[kept], ok[kept]
    measured, fk_ok = predict_measurements(manipulator, true_params, actuators, measurement)
    if noise:
        std = measurement.standard_deviations
        measured = measured + std * jax.random.normal(noise_key, measured.shape, dtype=measured.dtype)
    return CalibrationData(actuators, measured), jnp.all(ok & fk_ok)


def plant_blunders(data: CalibrationData, key, count: int, size: float = 1e-3):
    """``(data, rows)``: ``data`` with the measured position of ``count`` poses (drawn without
    replacement with ``key``) moved by ``size`` m in a random direction, and those rows (an
    ascending (count,) int array, 0-based): a broken beam, a bumped reflector."""
    row_key, direction_key = jax.random.split(key)
    rows = jnp.sort(jax.random.choice(row_key, data.n_poses, (count,), replace=False))
    direction = jax.random.normal(direction_key, (count, 3), dtype=data.measured.dtype)
    jump = size * direction / jnp.linalg.norm(direction, axis=1, keepdims=True)
    measured = data.measured.at[rows, :3].add(jump)
    return CalibrationData(data.actuators, measured, data.row_weights), rows
