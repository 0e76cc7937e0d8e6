"""The identification Jacobian: derivative of the measured pose with respect to every
geometric parameter, by forward-mode automatic differentiation through forward kinematics.

For actuator inputs ``q_k`` (N poses) and the flat parameter vector ``p`` (n_params), the
Jacobian block of pose ``k`` is ``d measure(FK(q_k, p)) / dp`` (dof, n_params), computed by
``jax.jacfwd`` (one forward pass per parameter, n_params << N * dof) through the implicitly
differentiated Newton solve, and vmapped over poses.
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from ._errors import JaxcalInputError
from ._kinematics import check_batch_shape, forward_kinematics
from ._manipulator import AbstractManipulator
from ._measurement import Measurement
from ._parameters import AbstractParameters, flatten_parameters
from ._root import NewtonOptions


class IdentificationJacobian(eqx.Module):
    """Result of :func:`identification_jacobian`.

    **Fields:**

    - `jacobian`: (N, dof, n_columns) derivative of each measured component (m or rad) with
      respect to each flat parameter (m or rad) asked for (all by default).
    - `prediction`: (N, dof) measured components the model predicts, m and rad.
    - `converged`: (N,) whether forward kinematics converged at each pose.
    - `configuration`: (N, n_configuration) the forward-kinematic solutions (a warm start
      for the next evaluation nearby).
    """

    jacobian: jax.Array
    prediction: jax.Array
    converged: jax.Array
    configuration: jax.Array

    def weighted(self, measurement: Measurement):
        """The stacked, weighted Jacobian (N * dof, n_params): each row divided by its std."""
        scaled = self.jacobian * measurement.weights[None, :, None]
        return scaled.reshape(-1, scaled.shape[-1])


def _check_actuator_batch(manipulator, actuators):
    actuators = check_batch_shape(actuators, manipulator.n_actuators, "actuators", manipulator)
    if actuators.ndim != 2:
        raise JaxcalInputError(
            f"actuators must be a batch of shape (N, {manipulator.n_actuators}), "
            f"got shape {tuple(actuators.shape)}"
        )
    return actuators


@eqx.filter_jit
def predict_measurements(
    manipulator: AbstractManipulator,
    params: AbstractParameters,
    actuators,
    measurement: Measurement,
):
    """``(prediction (N, dof), converged (N,))`` for actuator inputs (N, n_actuators), m."""
    actuators = _check_actuator_batch(manipulator, actuators)

    def one(q):
        fk = forward_kinematics(manipulator, params, q)
        return measurement.measure(fk.pose), fk.converged

    return jax.vmap(one)(actuators)


@eqx.filter_jit
def identification_jacobian(
    manipulator: AbstractManipulator,
    params: AbstractParameters,
    actuators,
    measurement: Measurement,
    columns: tuple = None,
    initial_configurations=None,
    newton: NewtonOptions = NewtonOptions(),
) -> IdentificationJacobian:
    """Identification Jacobian at actuator inputs ``actuators`` (N, n_actuators), m.

    Differentiates with respect to the flat vector of ``params`` (see
    :func:`jaxcal.parameter_names` for its order), or only with respect to its entries
    ``columns`` (a tuple of flat indices, for example a base parameter set), which costs one
    forward pass per column. ``initial_configurations`` (N, n_configuration) warm-start the
    forward kinematics of each pose (the home configuration by default); ``newton`` sets its
    iteration limits (:class:`jaxcal.NewtonOptions`). Jit- and vmap-compatible.
    """
    actuators = _check_actuator_batch(manipulator, actuators)
    flat, unflatten = flatten_parameters(params)
    index = jnp.arange(flat.shape[0]) if columns is None else jnp.asarray(columns)

    if initial_configurations is None:
        initial_configurations = jnp.broadcast_to(
            manipulator.home_configuration(), (actuators.shape[0], manipulator.n_configuration)
        )

    def measured(selected, q, start):
        fk = forward_kinematics(manipulator, unflatten(flat.at[index].set(selected)), q, start, newton)
        prediction = measurement.measure(fk.pose)
        return prediction, (prediction, fk.converged, fk.configuration)

    def one(q, start):
        jac, aux = jax.jacfwd(measured, has_aux=True)(flat[index], q, start)
        return (jac, *aux)

    jac, prediction, converged, configuration = jax.vmap(one)(actuators, initial_configurations)
    return IdentificationJacobian(jac, prediction, converged, jax.lax.stop_gradient(configuration))
