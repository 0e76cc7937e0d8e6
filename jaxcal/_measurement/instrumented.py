"""An instrument's own unknowns identified with the geometry, and the reading a model predicts.

A ballbar's pivots, the places of the reflectors on the platform, a probe's point: an
instrument (:class:`jaxcal.AbstractMeasurement`) whose constants are known only roughly
declares them as parameters of its own (:meth:`~jaxcal.AbstractMeasurement.nominal_parameters`).
:class:`Instrumented` wraps any manipulator so that they become parameters of the model,

    reading = measurement.read(platform_pose(configuration, geometry), instrument),

with :class:`InstrumentedParameters` ``(geometry, instrument)``: the manipulator's geometry,
then the instrument's unknowns, in the flat order. Everything that identifies (problems,
stages, rules, uncertainty, robust losses, priors, identifiability) takes the wrapper
unchanged, as it takes :class:`jaxcal.MeasurementFrames`; which of the instrument's unknowns
the data determine is found as for the geometry's (the base set). The pose is the wrapped
manipulator's, so evaluation and compensation read ``params.geometry``.

:func:`predicted_reading` is the one place where a reading is computed from a model: with the
instrument's parameters where the model is instrumented, at the instrument's nominal values
otherwise.
"""

import equinox as eqx

from .._core.errors import JaxcalInputError
from .._kinematics.manipulator import AbstractManipulator, WrappedManipulator, nominal_parameters_of
from .measurement import AbstractMeasurement
from .._kinematics.parameters import AbstractParameters, parameter_names


class InstrumentedParameters(AbstractParameters):
    """A manipulator's parameters with an instrument's unknowns.

    **Fields:**

    - `geometry`: the manipulator's own parameters (their names are unchanged).
    - `instrument`: the instrument's unknowns (its
      :meth:`~jaxcal.AbstractMeasurement.nominal_parameters` type; their names are its own).
    """

    geometry: AbstractParameters
    instrument: AbstractParameters


class Instrumented(WrappedManipulator):
    """``manipulator`` measured by ``measurement``, whose own unknowns are identified with it.

    **Arguments:**

    - `manipulator`: any manipulator (not itself instrumented).
    - `measurement`: an :class:`jaxcal.AbstractMeasurement` with parameters of its own; the
      problems built on the wrapper must use this measurement.

    The description, the loops and the platform pose are the manipulator's (see
    :class:`jaxcal.WrappedManipulator`); the parameters are :class:`InstrumentedParameters`.
    """

    manipulator: AbstractManipulator = eqx.field(static=True)
    measurement: AbstractMeasurement = eqx.field(static=True)

    def __check_init__(self):
        if not isinstance(self.manipulator, AbstractManipulator):
            raise JaxcalInputError(f"manipulator must be an AbstractManipulator, got {type(self.manipulator).__name__}")
        if isinstance(self.manipulator, Instrumented):
            raise JaxcalInputError("the manipulator is already instrumented")
        if not isinstance(self.measurement, AbstractMeasurement):
            raise JaxcalInputError(f"measurement must be a jaxcal.AbstractMeasurement, got {type(self.measurement).__name__}")
        own = self.measurement.nominal_parameters()
        if not isinstance(own, AbstractParameters):
            raise JaxcalInputError(
                f"measurement {type(self.measurement).__name__} has no parameters of its own to identify "
                "(its nominal_parameters() is None): use the manipulator itself"
            )
        clash = set(parameter_names(own)) & set(parameter_names(nominal_parameters_of(self.manipulator)))
        if clash:
            raise JaxcalInputError(
                f"model {self.manipulator.name!r} and measurement {type(self.measurement).__name__} "
                f"both have parameters named {sorted(clash)}"
            )

    @property
    def gauge_parameters(self) -> tuple:
        return tuple(self.manipulator.gauge_parameters)

    def nominal_parameters(self) -> InstrumentedParameters:
        """The manipulator's nominal geometry and the instrument's nominal unknowns."""
        return InstrumentedParameters(
            geometry=nominal_parameters_of(self.manipulator), instrument=self.measurement.nominal_parameters()
        )

    def platform_pose(self, configuration, params):
        return self.manipulator.platform_pose(configuration, params.geometry)


def instrument_parameters(manipulator: AbstractManipulator, params):
    """The instrument's parameters inside ``params`` of ``manipulator``: ``params.instrument``
    where the manipulator is :class:`Instrumented`, None (the instrument's nominal values)
    otherwise."""
    return params.instrument if isinstance(manipulator, Instrumented) else None


def check_instrument(manipulator: AbstractManipulator, measurement: AbstractMeasurement) -> None:
    """Refuse a measurement that is not an instrument, or one other than an instrumented
    model's own."""
    if not isinstance(measurement, AbstractMeasurement):
        raise JaxcalInputError(f"measurement must be a jaxcal.AbstractMeasurement, got {type(measurement).__name__}")
    if isinstance(manipulator, Instrumented) and measurement != manipulator.measurement:
        raise JaxcalInputError(
            f"the model is instrumented for {manipulator.measurement!r}, but the measurement is {measurement!r}"
        )


def predicted_reading(manipulator: AbstractManipulator, measurement: AbstractMeasurement, configuration, params):
    """The reading (dof,) ``measurement`` gives at ``configuration`` of ``manipulator`` with
    parameters ``params``: m and rad, as its components say."""
    return reading_at_pose(manipulator, measurement, manipulator.platform_pose(configuration, params), params)


def reading_at_pose(manipulator: AbstractManipulator, measurement: AbstractMeasurement, pose, params):
    """The reading (dof,) at a platform pose (6,) already computed from ``params``."""
    own = instrument_parameters(manipulator, params)
    return measurement.read(pose, own if own is not None else measurement.nominal_parameters())
