"""The identification Jacobian: derivative of the measured pose with respect to every
geometric parameter, by forward-mode automatic differentiation and the implicit function theorem.

For actuator inputs ``q_k`` (N poses) and the flat parameter vector ``p`` (n_params), the
Jacobian block of pose ``k`` is ``d measure(pose(x_k, p)) / dp`` (dof, n_params), where the
configuration ``x_k`` closes the loops, ``phi(x_k, q_k, p) = 0``. With the partial derivatives
of the loops (``phi_x``: n x n, ``phi_p``: n x n_params) and of the measured components
(``m_x``: dof x n, ``m_p``: dof x n_params), all from ``jax.jacfwd`` at the solution,

    dm/dp = m_p - m_x phi_x^-1 phi_p = m_p - W^T phi_p,    phi_x^T W = m_x^T,

which solves for the dof columns of the adjoint ``W`` (n x dof) instead of pushing n_params
tangents through the solve, and gives ``m_p`` tangents only for the parameters the platform
pose can depend on (:func:`_flat_entries_used`). The same derivative as ``jax.jacfwd``
through :func:`jaxcal.forward_kinematics`, to rounding; on the 3-PRS about 2x cheaper at
N = 200 and 1000 poses, on the tracker 1.3x (``python -m benchmarks``). Every piece is differentiable, so the
design studies differentiate the Jacobian with respect to the poses and the design.
"""

import equinox as eqx
import jax
import jax.extend as jex
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float

from .._core.errors import JaxcalInputError
from .._kinematics.kinematics import forward_kinematics
from .._kinematics.manipulator import AbstractManipulator
from .._measurement.instrumented import check_instrument, predicted_reading
from .._measurement.measurement import AbstractMeasurement
from .._measurement.prediction import check_actuator_batch
from .._kinematics.parameters import AbstractParameters, flatten_parameters
from .._kinematics.root import NewtonOptions
from .._kinematics.small_linalg import small_matmul
from .._core.programs import program


class IdentificationJacobian(eqx.Module):
    """Result of :func:`identification_jacobian`.

    **Fields:**

    - `jacobian`: (N, dof, n_columns) derivative of each measured component (m or rad) with
      respect to each flat parameter (m or rad) asked for (all by default).
    - `prediction`: (N, dof) measured components the model predicts, m and rad.
    - `converged`: (N,) whether forward kinematics converged at each pose.
    - `configuration`: (N, n_configuration) the forward-kinematic solutions (a warm start
      for the next evaluation nearby).
    - `observed_jacobian`: (N, k, n_columns) the derivatives of ``observed`` where it was
      given, else None.
    """

    jacobian: Float[Array, "N dof n_columns"]
    prediction: Float[Array, "N dof"]
    converged: Bool[Array, " N"]
    configuration: Float[Array, "N n_configuration"]
    observed_jacobian: Float[Array, "N k n_columns"] = None

    def weighted(self, measurement: AbstractMeasurement):
        """The stacked, weighted Jacobian (N * dof, n_params): each row divided by its std."""
        scaled = self.jacobian * measurement.weights[None, :, None]
        return scaled.reshape(-1, scaled.shape[-1])


def _check_columns(columns, n_params: int) -> np.ndarray:
    """The static flat indices ``columns`` as a NumPy array (all when None), or a clear error."""
    if columns is None:
        return np.arange(n_params)
    if isinstance(columns, jax.core.Tracer):
        raise JaxcalInputError("columns must be static flat indices (a tuple of ints), not a traced array")
    index = np.asarray(columns)
    if index.ndim != 1 or index.size == 0 or not np.issubdtype(index.dtype, np.integer):
        raise JaxcalInputError(f"columns must be a non-empty tuple of flat indices, got {columns!r}")
    if np.any((index < 0) | (index >= n_params)) or np.unique(index).size != index.size:
        raise JaxcalInputError(f"columns must be distinct flat indices in [0, {n_params}), got {tuple(index.tolist())}")
    return index


def _with_entries(base, positions: np.ndarray):
    """``chosen -> base`` with ``base[positions] = chosen`` (static ``positions``).

    Written as a gather from ``[base, chosen]`` with a static index: under ``jacfwd`` a
    scatter (``base.at[positions].set``) costs every tangent a scatter of its own (the
    3-PRS's Jacobian at N = 200: 0.89 against 0.72 ms)."""
    source = np.arange(base.shape[0])
    source[positions] = base.shape[0] + np.arange(positions.size)
    return lambda chosen: jnp.concatenate([base, chosen])[source]


def _flat_entries_used(fn, x, params) -> np.ndarray:
    """(n_params,) bool: which entries of the flat parameter vector ``fn(x, params)`` can
    depend on, from the data flow of its jaxpr (by whole fields: an entry counts as used when
    any entry of its field is). Structural, not numerical, so it holds at every point and
    for traced manipulators too; conservative (an operation's outputs count as depending on
    all of its inputs)."""
    leaves, treedef = jax.tree_util.tree_flatten(params)
    shapes = [jax.ShapeDtypeStruct(jnp.shape(a), jnp.result_type(a)) for a in (x, *leaves)]
    jaxpr = jax.make_jaxpr(lambda x, *leaves: fn(x, jax.tree_util.tree_unflatten(treedef, leaves)))(*shapes).jaxpr
    needed = {v for v in jaxpr.outvars if isinstance(v, jex.core.Var)}
    for eqn in reversed(jaxpr.eqns):
        if any(v in needed for v in eqn.outvars):
            needed.update(v for v in eqn.invars if isinstance(v, jex.core.Var))
    return np.concatenate(
        [np.full(int(np.prod(jnp.shape(leaf))), v in needed) for v, leaf in zip(jaxpr.invars[1:], leaves)]
    )


def _twice(value):
    return value, value


@program
def identification_jacobian(
    manipulator: AbstractManipulator,
    params: AbstractParameters,
    actuators: Float[ArrayLike, "N n_actuators"],
    measurement: AbstractMeasurement,
    columns: tuple = None,
    initial_configurations=None,
    newton: NewtonOptions = NewtonOptions(),
    observed=None,
) -> IdentificationJacobian:
    """Identification Jacobian at actuator inputs ``actuators`` (N, n_actuators), m.

    Differentiates with respect to the flat vector of ``params`` (see
    :func:`jaxcal.parameter_names` for its order), or only with respect to its entries
    ``columns`` (a tuple of distinct flat indices, in the order the columns come out, for
    example a base parameter set), which costs one tangent of the loop closure per column.
    ``initial_configurations`` (N, n_configuration) warm-start the
    forward kinematics of each pose (the home configuration by default); ``newton`` sets its
    iteration limits (:class:`jaxcal.internal.NewtonOptions`). ``observed``, a function of the platform
    pose (6,) to (k,), gets its derivatives too (``observed_jacobian``), from the same forward
    kinematics and loop-closure derivatives (the design studies' tool frame at their targets).
    Jit- and vmap-compatible.
    """
    actuators = check_actuator_batch(manipulator, actuators)
    check_instrument(manipulator, measurement)
    flat, unflatten = flatten_parameters(params)
    index = _check_columns(columns, flat.shape[0])
    selected = flat[index]
    if columns is None:
        at = unflatten
    else:
        with_columns = _with_entries(flat, index)

        def at(chosen):
            return unflatten(with_columns(chosen))

    if initial_configurations is None:
        initial_configurations = jnp.broadcast_to(
            manipulator.home_configuration(), (actuators.shape[0], manipulator.n_configuration)
        )

    # The reading depends on the parameters only through the platform pose and the
    # instrument's own: on none of the 3-PRS's, on 21 of the tracker's 43 (the platform
    # frame's, not the legs').
    # Only those columns of m_p get tangents (the tracker's Jacobian at N = 200: 2.8 -> 2.5 ms);
    # ``spread`` puts each in its place, and the zero column appended to them everywhere else.
    def readings(x, p):
        reading = predicted_reading(manipulator, measurement, x, p)
        if observed is None:
            return reading
        return jnp.concatenate([reading, observed(manipulator.platform_pose(x, p))])

    pose_columns = np.flatnonzero(_flat_entries_used(readings, manipulator.home_configuration(), params)[index])
    spread = np.full(index.size, pose_columns.size)
    spread[pose_columns] = np.arange(pose_columns.size)
    in_pose_columns = _with_entries(selected, pose_columns)

    def one(q, start):
        fk = forward_kinematics(manipulator, params, q, start, newton)
        configuration = fk.configuration

        def loops(x, chosen):
            return manipulator.constraint(x, q, at(chosen))

        def measured(x, chosen):
            return readings(x, at(chosen))

        # One linearisation of each function (argnums together, the reading as jacfwd's
        # auxiliary output): the tracker's Jacobian program 7004 -> 5661 StableHLO operations,
        # its XLA compile 4.2 -> 3.7 s (fusion emitters; jaxcal/_programs.py).
        loops_x, loops_p = jax.jacfwd(loops, argnums=(0, 1))(configuration, selected)
        (measured_x, measured_pose_p), reading = jax.jacfwd(
            lambda x, chosen: _twice(measured(x, in_pose_columns(chosen))), argnums=(0, 1), has_aux=True
        )(configuration, selected[pose_columns])
        zero = jnp.zeros((measured_x.shape[0], 1), measured_x.dtype)
        measured_p = jnp.concatenate([measured_pose_p, zero], axis=1)[:, spread]
        adjoint = jnp.linalg.solve(loops_x.T, measured_x.T)  # (n_configuration, dof)
        jac = measured_p - small_matmul(adjoint.T, loops_p)
        return jac, reading[:measurement.dof], fk.converged, configuration

    jac, prediction, converged, configuration = jax.vmap(one)(actuators, initial_configurations)
    dof = measurement.dof
    return IdentificationJacobian(jac[:, :dof], prediction, converged, jax.lax.stop_gradient(configuration),
                                  None if observed is None else jac[:, dof:])
