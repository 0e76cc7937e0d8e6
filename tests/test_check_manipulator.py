"""jaxcal.testing.check_manipulator: each broken model gets a message naming what is wrong.
(The built-in models pass it: test_check_manipulator_builtin.py, test_hexapod.py.)"""

import dataclasses
from typing import ClassVar

import jax.numpy as jnp
import numpy as np
import pytest

from jaxcal.models import Hexapod, ThreePRS, ThreePRSParameters
from jaxcal.testing import ManipulatorContractError, check_manipulator


class FiveEquations(ThreePRS):
    name: ClassVar[str] = "five-equations"

    def constraint(self, configuration, actuators, params):
        return ThreePRS.constraint(self, configuration, actuators, params)[:5]


_calls = [0]


class CountingCalls(ThreePRS):
    name: ClassVar[str] = "counting-calls"

    def constraint(self, configuration, actuators, params):
        _calls[0] += 1
        return ThreePRS.constraint(self, configuration, actuators, params) + 1e-9 * _calls[0]


class NoisyPose(ThreePRS):
    name: ClassVar[str] = "noisy-pose"

    def platform_pose(self, configuration, params):
        return configuration + 1e-12 * np.random.standard_normal(6)


class UnitlessParameters(ThreePRSParameters):
    units: ClassVar[dict] = {k: v for k, v in ThreePRSParameters.units.items() if k != "rail_tilt"}


class MissingUnit(ThreePRS):
    name: ClassVar[str] = "missing-unit"

    def nominal_parameters(self):
        nominal = ThreePRS.nominal_parameters(self)
        return UnitlessParameters(
            **{f.name: getattr(nominal, f.name) for f in dataclasses.fields(nominal)}
        )


class TaskIndexOutOfRange(ThreePRS):
    name: ClassVar[str] = "task-index-out-of-range"
    task_components: ClassVar[tuple] = (2, 3, 6)


class ListStroke(ThreePRS):
    name: ClassVar[str] = "list-stroke"
    stroke: list = dataclasses.field(default_factory=lambda: [[0.0, 0.3]] * 3)


class SameNameAsBuiltIn(ThreePRS):
    pass  # keeps name "3prs": files could not tell the two apart


@pytest.mark.parametrize(
    "manipulator, message",
    [
        (
            FiveEquations(),
            "model 'five-equations': constraint returned 5 equations (shape (5,)), expected 6",
        ),
        (CountingCalls(), "model 'counting-calls': constraint is not pure"),
        (NoisyPose(), "model 'noisy-pose': platform_pose is not pure"),
        (
            MissingUnit(),
            "parameter field 'rail_tilt' has no unit: UnitlessParameters.units must map it",
        ),
        (TaskIndexOutOfRange(), "task_components (2, 3, 6): 6 is no index into the pose 6-vector"),
        (ListStroke(), "the manipulator is not hashable"),
        (SameNameAsBuiltIn(), "name '3prs' is a built-in model's"),
    ],
)
def test_a_broken_model_gets_a_message_naming_what_is_wrong(manipulator, message):
    with pytest.raises(ManipulatorContractError) as error:
        check_manipulator(manipulator)
    assert message in str(error.value)
    assert isinstance(error.value, AssertionError)


def test_an_output_range_beyond_the_stroke_is_reported_with_the_leg_that_runs_out():
    # The tool (100 mm above the platform) up to z = 0.85 m: the platform 150 mm above home;
    # the legs (0.674 m at home, 0.175 m of stroke left) cannot reach it with the platform tilted.
    wide = Hexapod(
        output_range=((-0.05, 0.05), (-0.05, 0.05), (0.65, 0.85), *Hexapod.output_range[3:])
    )
    with pytest.raises(ManipulatorContractError) as error:
        check_manipulator(wide)
    message = str(error.value)
    assert "the output range is not reachable inside the stroke" in message
    assert "m is outside [0, 0.35] m" in message and "z=0.85 m" in message


def test_labels_of_the_wrong_length_are_reported():
    class BadLabels(ThreePRSParameters):
        component_labels: ClassVar[dict] = {
            **ThreePRSParameters.component_labels,
            "rail_tilt": ("a",),
        }

    class BadLabelModel(ThreePRS):
        name: ClassVar[str] = "bad-labels"

        def nominal_parameters(self):
            nominal = ThreePRS.nominal_parameters(self)
            return BadLabels(
                **{f.name: getattr(nominal, f.name) for f in dataclasses.fields(nominal)}
            )

    with pytest.raises(
        ManipulatorContractError, match=r"'rail_tilt' of shape \(3, 2\) has 1 component labels"
    ):
        check_manipulator(BadLabelModel())


def test_an_unreachable_guess_shape_is_reported():
    class BadGuess(ThreePRS):
        name: ClassVar[str] = "bad-guess"

        def inverse_kinematics_guess(self, task, params):
            return jnp.zeros(6), jnp.zeros(2)

    with pytest.raises(
        ManipulatorContractError,
        match=r"inverse_kinematics_guess must return \(configuration \(6,\), actuators \(3,\)\)",
    ):
        check_manipulator(BadGuess())
