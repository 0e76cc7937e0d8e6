"""The interface every manipulator implements, and the parameter bookkeeping shared by all.

A manipulator is described by two objects, as in Pinocchio's split of ``Model`` and algorithms:

- an :class:`AbstractManipulator`: the constant, static description (joint structure, stroke,
  output range, which pose components are the task coordinates) with three pure methods, its
  closed-loop ``constraint``, its ``platform_pose`` and its ``nominal_parameters``;
- a parameters pytree (:class:`jaxcal.AbstractParameters`, SI units): the geometric parameters
  that calibration identifies. Every algorithm in jaxcal takes both and works for every
  manipulator.

The *configuration* ``x`` is whatever unknowns close the vector loops for given actuator inputs
``q``: for the 3-PRS it is the platform pose itself; for the solar tracker it is the three joint
angles of the central RU chain. ``constraint(x, q, params) = 0`` has as many equations as ``x``
has entries.

The platform *pose* is the 6-vector ``(x, y, z, alpha, beta, gamma)`` in metres and radians,
the angles as in :mod:`jaxcal._kinematics.rotation` (``R = Rx(alpha) Ry(beta) Rz(gamma)``).
"""

import abc
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._core.arrays import device_array
from .._core.errors import JaxcalInputError
from .parameters import AbstractParameters, parameter_names
from .._core.programs import program

POSE_COMPONENT_NAMES = ("x", "y", "z", "alpha", "beta", "gamma")
POSE_COMPONENT_UNITS = ("m", "m", "m", "rad", "rad", "rad")


class AbstractManipulator(eqx.Module):
    """Static description of a parallel manipulator; see the module docstring.

    Subclasses define the class constants ``name``, ``actuator_names``,
    ``configuration_names`` and ``task_components`` (indices into the pose 6-vector of the task
    coordinates that inverse kinematics takes), ``measurement_point`` (the default measured
    point in the platform frame, m), optionally ``tool_point``, the fields ``stroke`` (per
    actuator, ``(lower, upper)`` in m) and ``output_range`` (per task coordinate, ``(lower,
    upper)`` in m or rad), and the abstract methods below.

    **Task coordinates** are components of the *tool pose*: the platform frame moved to the
    tool point (platform frame, m), its orientation unchanged (:func:`jaxcal.internal.tool_pose`).
    Inverse kinematics, compensation, the compensation table and evaluation all aim the tool
    there, so a task ``z`` is the height of the tool, not of the platform frame's origin (the
    two differ by the tool offset, and by the parasitic tilt times it). ``tool_point`` None (the
    default) takes the measurement point.
    """

    # Every concrete model defines these (equinox refuses to instantiate one that does not).
    name: eqx.AbstractClassVar[str]
    description: eqx.AbstractClassVar[str]
    actuator_names: eqx.AbstractClassVar[tuple]
    configuration_names: eqx.AbstractClassVar[tuple]
    task_components: eqx.AbstractClassVar[tuple]
    measurement_point: ClassVar[tuple] = (0.0, 0.0, 0.0)
    #: The tool centre point in the platform frame (3 numbers, m) whose pose the task
    #: coordinates give; None: the measurement point (see :func:`jaxcal.internal.tool_point_of`).
    tool_point: ClassVar[tuple] = None
    #: Target grid points per task coordinate over which the design studies and the reference
    #: study judge output errors (:func:`jaxcal.task_grid`); None: their own defaults.
    evaluation_points_per_axis: ClassVar[int] = None
    #: Optional data, for a model whose default instance is used often: the flat indices its
    #: base sets leave out, ``{"nominal": {dof: (...)}, "generic": {dof: (...)}}`` (see
    #: :func:`jaxcal.internal.base_parameter_indices`, :func:`jaxcal.internal.generic_base_indices`). Read only
    #: for an instance equal to the default one of the class that defines it; every other
    #: manipulator has its sets computed.
    base_set_exclusions: ClassVar[dict] = {}

    stroke: eqx.AbstractVar[tuple]
    output_range: eqx.AbstractVar[tuple]

    @abc.abstractmethod
    def nominal_parameters(self) -> AbstractParameters:
        """The geometric parameters of the nominal (as-designed) machine."""

    @abc.abstractmethod
    def constraint(self, configuration, actuators, params):
        """Closed-loop residual (n_configuration,), in m, zero where the loops close."""

    @abc.abstractmethod
    def platform_pose(self, configuration, params):
        """Pose 6-vector (x, y, z [m], alpha, beta, gamma [rad]) of the platform frame."""

    @abc.abstractmethod
    def home_configuration(self):
        """Configuration (n_configuration,) at the middle of the output range, nominal geometry.

        Newton's method starts here unless told otherwise.
        """

    def in_working_mode(self, configuration, actuators, params):
        """Whether a solution of the loop closure is in the working assembly mode (bool).

        Newton's method can land on another solution of the same equations (a platform flipped
        over, a link on the wrong side of its slider); such a solution counts as a failure.
        The default accepts every solution.
        """
        del configuration, actuators, params
        return True

    @property
    def commanded(self) -> "AbstractManipulator":
        """The manipulator whose inverse kinematics gives the actuator commands for task
        coordinates: this one; for :class:`jaxcal.MeasurementFrames`, whose pose is what the
        instrument sees, the manipulator it wraps."""
        return self

    @property
    def gauge_parameters(self) -> tuple:
        """Flat indices of parameters that duplicate freedoms of the others by construction
        (ascending; empty by default).

        :class:`jaxcal.MeasurementFrames` lists its frame parameters here: an instrument
        transform and a rigid motion of the whole base have the same effect. The base-set
        selection (:func:`jaxcal.internal.base_parameter_indices`) chooses among the other parameters and
        adds these; a :class:`jaxcal.CalibrationProblem` then fixes the freedoms they duplicate
        by datum constraints (see :mod:`jaxcal._identification.frames`).
        """
        return ()

    def inverse_kinematics_guess(self, task, params):
        """Starting point ``(configuration, actuators)`` for inverse kinematics at ``task``,
        the task coordinates of the *platform frame's* pose (jaxcal converts the tool's to them
        before it calls this, approximately: the orientation components the task lacks taken
        as zero).

        The default is the home configuration and mid-stroke; models with a closed-form
        solution for their nominal geometry return it (a perfect start when ``params`` is
        nominal, a close one when it carries small errors).
        """
        del task, params
        lower, upper = self.stroke_bounds
        return self.home_configuration(), 0.5 * (lower + upper)

    # Derived properties shared by all models.

    @property
    def n_actuators(self) -> int:
        return len(self.actuator_names)

    @property
    def n_configuration(self) -> int:
        return len(self.configuration_names)

    @property
    def task_names(self) -> tuple:
        return tuple(POSE_COMPONENT_NAMES[i] for i in self.task_components)

    @property
    def task_units(self) -> tuple:
        return tuple(POSE_COMPONENT_UNITS[i] for i in self.task_components)

    @property
    def stroke_bounds(self):
        """``(lower, upper)`` actuator limits, two (n_actuators,) arrays in m."""
        bounds = np.asarray(self.stroke, dtype=np.float64)
        return device_array(bounds[:, 0]), device_array(bounds[:, 1])

    @property
    def output_range_bounds(self):
        """``(lower, upper)`` task-coordinate limits, two (n_task,) arrays in m or rad."""
        bounds = np.asarray(self.output_range, dtype=np.float64)
        return device_array(bounds[:, 0]), device_array(bounds[:, 1])


def _strong_float64(params: AbstractParameters) -> AbstractParameters:
    return jax.tree_util.tree_map(lambda leaf: jnp.asarray(leaf, dtype=jnp.float64), params)


@program
def _nominal_program(manipulator: AbstractManipulator) -> AbstractParameters:
    return _strong_float64(manipulator.nominal_parameters())


#: Nominal parameters by manipulator, as :func:`nominal_parameters_of` evaluated them.
_NOMINAL = {}
_NOMINAL_CACHE_SIZE = 64


def nominal_parameters_of(manipulator: AbstractManipulator) -> AbstractParameters:
    """``manipulator.nominal_parameters()``, computed once per manipulator in one compiled
    program, every leaf a strongly typed float64 array.

    What every algorithm of jaxcal calls: a model's own method runs op by op (a dozen small
    programs on the first call), and a leaf made from a Python number is weakly typed, which
    makes every compiled function taking the parameters a second program beside the one for
    identified (strongly typed) parameters. A manipulator that cannot be hashed (one whose
    fields are traced, as in the design studies' derivatives with respect to the design) is
    evaluated where it is, each time.
    """
    try:
        hash(manipulator)
    except TypeError:
        return _strong_float64(manipulator.nominal_parameters())
    cached = _NOMINAL.get(manipulator)
    if cached is None:
        cached = _nominal_program(manipulator)
        if any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(cached)):
            return cached  # first asked for inside a trace: the cache never holds tracers
        if len(_NOMINAL) >= _NOMINAL_CACHE_SIZE:
            _NOMINAL.clear()
        _NOMINAL[manipulator] = cached
    return cached


def tool_point_of(manipulator: AbstractManipulator) -> tuple:
    """The tool point of ``manipulator`` (3 floats, platform frame, m): its ``tool_point``, or
    its ``measurement_point`` where it declares none. Task coordinates are that point's pose
    (see :class:`AbstractManipulator`)."""
    point = manipulator.tool_point if manipulator.tool_point is not None else manipulator.measurement_point
    try:
        values = tuple(float(v) for v in point)
    except (TypeError, ValueError):
        values = ()
    if len(values) != 3 or not all(np.isfinite(values)):
        which = "tool_point" if manipulator.tool_point is not None else "measurement_point"
        raise JaxcalInputError(
            f"model {manipulator.name!r}: {which} must be 3 finite numbers (m, platform frame), got {point!r}"
        )
    return values


class WrappedManipulator(AbstractManipulator):
    """A manipulator that adds parameters of its own to another one (``manipulator``), whose
    parameters sit in the wrapper's as the field ``geometry``: the base of
    :class:`jaxcal.MeasurementFrames` and :class:`jaxcal.Instrumented`.

    The description (name, actuators, configuration, task, stroke, output range, measured and
    tool points) and the loops are the wrapped manipulator's; ``commanded`` is the wrapped
    manipulator, which commands the machine with ``params.geometry``.
    """

    manipulator: eqx.AbstractVar[AbstractManipulator]

    @property
    def name(self):
        return self.manipulator.name

    @property
    def description(self):
        return self.manipulator.description

    @property
    def actuator_names(self):
        return self.manipulator.actuator_names

    @property
    def configuration_names(self):
        return self.manipulator.configuration_names

    @property
    def task_components(self):
        return self.manipulator.task_components

    @property
    def stroke(self):
        return self.manipulator.stroke

    @property
    def output_range(self):
        return self.manipulator.output_range

    @property
    def measurement_point(self):
        return self.manipulator.measurement_point

    @property
    def tool_point(self):
        return tool_point_of(self.manipulator)

    @property
    def evaluation_points_per_axis(self):
        return self.manipulator.evaluation_points_per_axis

    @property
    def commanded(self) -> AbstractManipulator:
        """The wrapped manipulator: its inverse kinematics commands the machine."""
        return self.manipulator

    @property
    def n_geometry(self) -> int:
        """Number of the wrapped manipulator's flat parameters (the first of the flat order)."""
        return len(parameter_names(nominal_parameters_of(self.manipulator)))

    def constraint(self, configuration, actuators, params):
        return self.manipulator.constraint(configuration, actuators, params.geometry)

    def home_configuration(self):
        return self.manipulator.home_configuration()

    def in_working_mode(self, configuration, actuators, params):
        return self.manipulator.in_working_mode(configuration, actuators, params.geometry)

    def inverse_kinematics_guess(self, task, params):
        return self.manipulator.inverse_kinematics_guess(task, params.geometry)
