"""What a model predicts an instrument reads: the measured components at actuator inputs,
through forward kinematics and the instrument's reading at the platform pose."""

import jax
from jaxtyping import Array, ArrayLike, Bool, Float

from .._core.errors import JaxcalInputError
from .._core.programs import program
from .._kinematics.kinematics import check_batch_shape, forward_kinematics
from .._kinematics.manipulator import AbstractManipulator
from .._kinematics.parameters import AbstractParameters
from .instrumented import check_instrument, reading_at_pose
from .measurement import AbstractMeasurement


def check_actuator_batch(manipulator, actuators):
    actuators = check_batch_shape(actuators, manipulator.n_actuators, "actuators", manipulator)
    if actuators.ndim != 2:
        raise JaxcalInputError(
            f"actuators must be a batch of shape (N, {manipulator.n_actuators}), "
            f"got shape {tuple(actuators.shape)}"
        )
    return actuators


@program
def predict_measurements(
    manipulator: AbstractManipulator,
    params: AbstractParameters,
    actuators: Float[ArrayLike, "N n_actuators"],
    measurement: AbstractMeasurement,
) -> tuple[Float[Array, "N dof"], Bool[Array, " N"]]:
    """``(prediction (N, dof), converged (N,))`` for actuator inputs (N, n_actuators), m."""
    actuators = check_actuator_batch(manipulator, actuators)
    check_instrument(manipulator, measurement)

    def one(q):
        fk = forward_kinematics(manipulator, params, q)
        return reading_at_pose(manipulator, measurement, fk.pose, params), fk.converged

    return jax.vmap(one)(actuators)
