"""Contact campaigns: the platform brought to touch a fixed point or a plane from many poses.

A contact instrument (:class:`jaxcal.measurements.FixedPoint`, :class:`~jaxcal.measurements.Plane`,
or one of your own with the class constant ``touches = True``) reads the constraint's residual, which is zero at
every recorded pose: the machine was driven until the contact was made, and its actuator
inputs were recorded. Such poses are not free: they lie on the set of commands where the real
machine touches. :func:`touching_actuators` finds them, from any commands, by Gauss-Newton on
the actuator inputs with least-change (minimum-norm) steps,

    q <- q - J^+ r(q),   r(q) = reading of the machine at q,   J = dr/dq (dof, n_actuators),

``J`` through the implicit forward kinematics. Simulation (:func:`jaxcal.simulate_measurements`)
and identifiability (:func:`jaxcal.internal.base_parameter_indices`) use it, so that what a contact
campaign can identify is judged where it is measured. A machine with as many actuators as the
contact has components (a 3-PRS and a fixed point) touches at isolated poses only: nothing
varies, and the base sets say so.
"""

import jax
import jax.numpy as jnp

from .instrumented import reading_at_pose
from .._kinematics.kinematics import forward_kinematics
from .._kinematics.manipulator import AbstractManipulator
from .measurement import AbstractMeasurement
from .._kinematics.parameters import AbstractParameters
from .._core.programs import program

#: Gauss-Newton steps of :func:`touching_actuators`, and the residual (in the reading's units,
#: m) below which a pose counts as touching.
CONTACT_ITERATIONS, CONTACT_TOLERANCE = 30, 1e-12


def touches(measurement: AbstractMeasurement) -> bool:
    """Whether ``measurement`` is a contact (:attr:`jaxcal.AbstractMeasurement.touches`)."""
    return bool(measurement.touches)


@program
def touching_actuators(
    manipulator: AbstractManipulator, params: AbstractParameters, measurement: AbstractMeasurement, actuators
):
    """``(actuators (N, n_actuators), converged (N,))``: the commands nearest ``actuators``
    (N, n_actuators), m, along least-change Gauss-Newton steps projected onto the stroke, at
    which the machine ``params``
    makes the contact ``measurement`` (its reading below :data:`CONTACT_TOLERANCE`), and
    whether each got there with forward kinematics converged."""

    def reading(q, start):
        fk = forward_kinematics(manipulator, params, q, start)
        return reading_at_pose(manipulator, measurement, fk.pose, params), fk

    lower, upper = (jnp.asarray(b, dtype=jnp.float64) for b in zip(*manipulator.stroke))

    def one(q):
        def step(_, carry):
            q, start = carry
            r, fk = reading(q, start)
            jac = jax.jacfwd(lambda x: reading(x, start)[0])(q)
            move = jnp.linalg.lstsq(jac, r)[0]
            # Kept inside the stroke (the contact is wanted where the machine can go): an
            # actuator at a limit that the step would push beyond it is held there, and the
            # others take the step (a zero column gets no share of a least-norm step).
            held = ((q <= lower) & (q - move < lower)) | ((q >= upper) & (q - move > upper))
            move = jnp.linalg.lstsq(jnp.where(held[None, :], 0.0, jac), r)[0]
            return jnp.clip(q - move, lower, upper), jax.lax.stop_gradient(fk.configuration)

        start = manipulator.home_configuration()
        q, start = jax.lax.fori_loop(0, CONTACT_ITERATIONS, step, (q, start))
        r, fk = reading(q, start)
        return q, fk.converged & (jnp.max(jnp.abs(r)) < CONTACT_TOLERANCE)

    return jax.vmap(one)(actuators)
