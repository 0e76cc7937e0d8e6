"""jaxcal.testing.check_measurement: the built-in instruments keep the contract, and each kind
of broken instrument is caught with a message naming what is wrong."""

import pathlib
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import pytest

import jaxcal
from jaxcal.measurements import Ballbar, Points
from jaxcal.testing import MeasurementContractError, check_measurement

EXAMPLES = pathlib.Path(__file__).resolve().parent.parent / "docs" / "examples"


class HeightParameters(jaxcal.AbstractParameters):
    offset: jax.Array
    units: ClassVar[dict] = {"offset": "m"}


class Height(jaxcal.AbstractMeasurement):
    """The platform origin's height plus an unknown offset: a well-behaved instrument, which
    the broken ones below change one promise at a time."""

    component_names: ClassVar[tuple] = ("z",)
    component_units: ClassVar[tuple] = ("m",)

    @property
    def standard_deviations(self):
        return jnp.full(1, 1e-6, dtype=jnp.float64)

    def nominal_parameters(self):
        return HeightParameters(offset=jnp.zeros((), dtype=jnp.float64))

    def read(self, pose, params):
        return pose[2:3] + params.offset


class InMillimetres(Height):
    component_units: ClassVar[tuple] = ("mm",)


class ZeroNoise(Height):
    @property
    def standard_deviations(self):
        return jnp.zeros(1, dtype=jnp.float64)


class TwoNumbers(Height):
    def read(self, pose, params):
        return pose[1:3] + params.offset


class HoldsAnArray(Height):
    table: jax.Array = eqx.field(default_factory=lambda: jnp.zeros(3))


_calls = [0.0]


class Drifting(Height):
    def read(self, pose, params):
        _calls[0] += 1.0
        return pose[2:3] + params.offset + 1e-3 * _calls[0]


@jax.custom_jvp
def _wrongly_differentiated(z):
    return z


@_wrongly_differentiated.defjvp
def _wrong_jvp(primals, tangents):
    return primals[0], 2.0 * tangents[0]


class WrongDerivative(Height):
    def read(self, pose, params):
        return _wrongly_differentiated(pose[2:3]) + params.offset


class UnusedParameters(jaxcal.AbstractParameters):
    offset: jax.Array
    spare: jax.Array
    units: ClassVar[dict] = {"offset": "m", "spare": "m"}


class UnusedUnknown(Height):
    def nominal_parameters(self):
        return UnusedParameters(offset=jnp.zeros(()), spare=jnp.zeros(()))


class Raises(Height):
    def read(self, pose, params):
        raise ValueError("no reading")


@pytest.mark.parametrize(
    "instrument, message",
    [
        (InMillimetres(), r"component_units must give 'm' or 'rad'"),
        (ZeroNoise(), r"standard_deviations must be finite and positive"),
        (TwoNumbers(), r"shape \(1,\), got float64 \(2,\)"),
        (HoldsAnArray(), r"is not hashable"),
        (Drifting(), r"different readings for the same pose"),
        (WrongDerivative(), r"with respect to the pose differs from central differences"),
        (UnusedUnknown(), r"parameter spare does not change the reading at any pose"),
        (Raises(), r"read \(test_check_measurement.py, line \d+\) raised ValueError: no reading"),
        ("probe", r"is not a jaxcal.AbstractMeasurement"),
    ],
    ids=lambda v: type(v).__name__ if not isinstance(v, str) else None,
)
def test_a_broken_instrument_is_named(instrument, message):
    with pytest.raises(MeasurementContractError, match=message):
        check_measurement(instrument)


def test_the_well_behaved_one_and_the_built_in_instruments_pass():
    report = check_measurement(Height())
    assert (report.dof, report.n_parameters) == (1, 1)
    assert report.pose_jacobian_error < 1e-6 and report.parameter_jacobian_error < 1e-6
    for instrument in (jaxcal.Measurement(dof=5), Points(((0.1, 0.0, 0.0), (0.0, 0.1, 0.0)), unknown=True)):
        check_measurement(instrument)
    # With a model, the instrumented identification Jacobian against central differences.
    report = check_measurement(Ballbar((0.05, 0.0, 0.3), (0.0, 0.0, 0.1)), jaxcal.Hexapod())
    assert report.n_parameters == 7 and report.model_jacobian_error < 1e-6


def test_a_users_instrument_is_loaded_by_name(tmp_path):
    sensor = jaxcal.io.get_measurement(f"{EXAMPLES / 'my_inclinometer.py'}:Inclinometer")
    assert sensor.component_names == ("tilt_x", "tilt_y")
    for name, message in [
        (f"{EXAMPLES / 'my_inclinometer.py'}:Nope", "has no class 'Nope' (measurements there: Inclinometer)"),
        (f"{EXAMPLES / 'my_robot.py'}:MyRobot", "MyRobot is not a subclass of jaxcal.AbstractMeasurement"),
        (str(tmp_path / "absent.py") + ":X", "not found"),
        ("inclinometer", "path/to/instrument.py:ClassName"),
    ]:
        with pytest.raises(jaxcal.JaxcalInputError, match=message.replace("(", r"\(").replace(")", r"\)")):
            jaxcal.io.get_measurement(name)
