"""The identification Jacobian: derivative of the measured pose with respect to every
geometric parameter, by forward-mode automatic differentiation and the implicit function theorem.

For actuator inputs ``q_k`` (N poses) and the flat parameter vector ``p`` (n_params), the
Jacobian block of pose ``k`` is ``d measure(pose(x_k, p)) / dp`` (dof, n_params), where the
configuration ``x_k`` closes the loops, ``phi(x_k, q_k, p) = 0``. With the partial derivatives
of the loops (``phi_x``: n x n, ``phi_p``: n x n_params) and of the measured components
(``m_x``: dof x n, ``m_p``: dof x n_params), all from ``jax.jacfwd`` at the solution,

    dm/dp = m_p - m_x phi_x^-1 phi_p = m_p - W^T phi_p,    phi_x^T W = m_x^T,

which solves for the dof columns of the adjoint ``W`` (n x dof) instead of pushing n_params
tangents through the solve. The same derivative as ``jax.jacfwd`` through
:func:`jaxcal.forward_kinematics`, to rounding; at N = 200 poses on the 3-PRS about 1.6x
cheaper (issue 15). Every piece is differentiable, so the design studies differentiate the
Jacobian with respect to the poses and the design.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ._errors import JaxcalInputError
from ._kinematics import check_batch_shape, forward_kinematics
from ._manipulator import AbstractManipulator
from ._measurement import Measurement
from ._parameters import AbstractParameters, flatten_parameters
from ._root import NewtonOptions
from ._small_linalg import small_matmul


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


def _parameters_at(flat, unflatten, columns):
    """``at(selected) -> params``: the parameters with the flat entries ``columns`` (static
    indices; all when None) set to ``selected``.

    Written as a gather from ``[flat, selected]`` with a static index: under ``jacfwd`` a
    scatter (``flat.at[columns].set``) costs every tangent a scatter of its own (the 3-PRS's
    Jacobian at N = 200: 0.89 against 0.72 ms)."""
    n = flat.shape[0]
    if columns is None:
        return unflatten
    if isinstance(columns, jax.core.Tracer):
        raise JaxcalInputError("columns must be static flat indices (a tuple of ints), not a traced array")
    index = np.asarray(columns)
    if index.ndim != 1 or index.size == 0 or not np.issubdtype(index.dtype, np.integer):
        raise JaxcalInputError(f"columns must be a non-empty tuple of flat indices, got {columns!r}")
    if np.any((index < 0) | (index >= n)) or np.unique(index).size != index.size:
        raise JaxcalInputError(f"columns must be distinct flat indices in [0, {n}), got {tuple(index.tolist())}")
    source = np.arange(n)
    source[index] = n + np.arange(index.size)
    return lambda selected: unflatten(jnp.concatenate([flat, selected])[source])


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
    ``columns`` (a tuple of distinct flat indices, in the order the columns come out, for
    example a base parameter set), which costs one tangent of the loop closure per column.
    ``initial_configurations`` (N, n_configuration) warm-start the
    forward kinematics of each pose (the home configuration by default); ``newton`` sets its
    iteration limits (:class:`jaxcal.NewtonOptions`). Jit- and vmap-compatible.
    """
    actuators = _check_actuator_batch(manipulator, actuators)
    flat, unflatten = flatten_parameters(params)
    at = _parameters_at(flat, unflatten, columns)
    index = np.arange(flat.shape[0]) if columns is None else np.asarray(columns)

    if initial_configurations is None:
        initial_configurations = jnp.broadcast_to(
            manipulator.home_configuration(), (actuators.shape[0], manipulator.n_configuration)
        )

    def one(q, start):
        fk = forward_kinematics(manipulator, params, q, start, newton)
        configuration = fk.configuration
        selected = flat[index]

        def loops(x, chosen):
            return manipulator.constraint(x, q, at(chosen))

        def measured(x, chosen):
            return measurement.measure(manipulator.platform_pose(x, at(chosen)))

        loops_x = jax.jacfwd(loops, argnums=0)(configuration, selected)
        loops_p = jax.jacfwd(loops, argnums=1)(configuration, selected)
        measured_x, measured_p = jax.jacfwd(measured, argnums=(0, 1))(configuration, selected)
        adjoint = jnp.linalg.solve(loops_x.T, measured_x.T)  # (n_configuration, dof)
        jac = measured_p - small_matmul(adjoint.T, loops_p)
        return jac, measured(configuration, selected), fk.converged, configuration

    jac, prediction, converged, configuration = jax.vmap(one)(actuators, initial_configurations)
    return IdentificationJacobian(jac, prediction, converged, jax.lax.stop_gradient(configuration))
