"""jaxcal.testing.check_manipulator: each broken model gets a message naming what is wrong.
(The built-in models pass it: test_check_manipulator_builtin.py, test_hexapod.py.)"""

import dataclasses
from typing import ClassVar

import jax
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


# Semantic mistakes: the model runs, round-trips and differentiates, but means something else.
# The checks run with a small grid and few poses (the failures come after the round trips).
_QUICK = dict(n_poses=4, points_per_axis=3, fd_poses=1)


def _with_parameters(cls, name, base=ThreePRS):
    """A 3-PRS whose nominal parameters are an instance of ``cls`` (a variant of its own)."""

    def nominal_parameters(self):
        nominal = ThreePRS.nominal_parameters(self)
        values = {f.name: getattr(nominal, f.name) for f in dataclasses.fields(nominal)}
        extra = {f.name: jnp.zeros(1) for f in dataclasses.fields(cls) if f.name not in values}
        return cls(**values, **extra)

    return type(name, (base,), {"name": name, "__annotations__": {"name": ClassVar[str]},
                                "nominal_parameters": nominal_parameters})


class TiltInMetres(ThreePRSParameters):
    units: ClassVar[dict] = {**ThreePRSParameters.units, "rail_tilt": "m"}


class JointInRadians(ThreePRSParameters):
    units: ClassVar[dict] = {**ThreePRSParameters.units, "platform_joint": "rad"}


@pytest.mark.parametrize(
    "parameters, message",
    [
        (TiltInMetres, "parameter field 'rail_tilt' has the unit 'm', but the model treats it as an angle ('rad')"),
        (JointInRadians, "parameter field 'platform_joint' has the unit 'rad', but the model treats it as a length ('m')"),
    ],
)
def test_a_field_with_the_wrong_unit_is_named(parameters, message):
    model = _with_parameters(parameters, f"unit-{parameters.__name__}")()
    with pytest.raises(ManipulatorContractError) as error:
        check_manipulator(model, **_QUICK)
    assert message in str(error.value)
    assert "scale the platform position by 1 + s" in str(error.value)


class HardCodedLength(ThreePRS):
    name: ClassVar[str] = "hard-coded-length"

    def constraint(self, configuration, actuators, params):
        # 2 mm added to every link in the code, not as a parameter: not scale covariant.
        return ThreePRS.constraint(self, configuration, actuators, params.__class__(
            **{**{f.name: getattr(params, f.name) for f in dataclasses.fields(params)},
               "link_length": params.link_length + 0.002}))


def test_a_length_written_into_the_constraint_is_reported_not_refused():
    # Allowed (no single unit explains it), and measured: the 2 mm change with the scale.
    report = check_manipulator(HardCodedLength(), **_QUICK)
    assert 1e-4 < report.scale_error < 1e-2
    assert check_manipulator(ThreePRS(), **_QUICK).scale_error == 0.0


class WithSpare(ThreePRSParameters):
    spare: jax.Array  # (1,) m, read by nothing
    units: ClassVar[dict] = {**ThreePRSParameters.units, "spare": "m"}


class WithDeclaredSpare(WithSpare):
    without_effect: ClassVar[dict] = {"spare": "kept so that the file format matches the 4-PRS"}


def test_a_parameter_without_effect_is_refused_unless_declared_with_its_reason():
    with pytest.raises(ManipulatorContractError, match=r"parameter 'spare\[0\]' does not move the measured pose at any of 4 random poses"):
        check_manipulator(_with_parameters(WithSpare, "spare-parameter")(), **_QUICK)
    report = check_manipulator(_with_parameters(WithDeclaredSpare, "declared-spare")(), **_QUICK)
    assert report.model == "declared-spare"


class DeclaredButUsed(ThreePRSParameters):
    without_effect: ClassVar[dict] = {"link_length[1]": "wrongly declared"}


def test_a_parameter_declared_without_effect_that_has_one_is_refused():
    with pytest.raises(ManipulatorContractError, match=r"'link_length\[1\]' is declared without effect, but a change of it moves"):
        check_manipulator(_with_parameters(DeclaredButUsed, "declared-but-used")(), **_QUICK)


def test_a_stroke_in_millimetres_is_refused():
    model = type("stroke-in-mm", (ThreePRS,), {"name": "stroke-in-mm", "__annotations__": {"name": ClassVar[str]}})(
        stroke=((0.0, 300.0),) * 3  # mm, read as m
    )
    with pytest.raises(ManipulatorContractError, match=r"stroke of q0 \(0, 300\) m is .* times the .* m of travel its output range uses: jaxcal's lengths are in m"):
        check_manipulator(model, **_QUICK)


def test_an_angle_range_in_degrees_is_refused():
    model = ThreePRS(output_range=(ThreePRS.output_range[0], (-10.0, 10.0), (-10.0, 10.0)))
    with pytest.raises(ManipulatorContractError, match=r"output_range of alpha: \(-10, 10\) rad reaches beyond \+-pi"):
        check_manipulator(model)


class RejectsTiltedPlatforms(ThreePRS):
    name: ClassVar[str] = "rejects-tilts"

    def in_working_mode(self, configuration, actuators, params):
        return ThreePRS.in_working_mode(self, configuration, actuators, params) & (configuration[3] < 0.05)


def test_a_solution_the_working_mode_rejects_is_not_called_a_failure_to_converge():
    with pytest.raises(ManipulatorContractError) as error:
        check_manipulator(RejectsTiltedPlatforms(), **_QUICK)
    message = str(error.value)
    assert "inverse kinematics solved the loops at grid task" in message
    assert "but in_working_mode rejects the solution" in message
    assert "did not converge" not in message


class BranchesInPython(ThreePRS):
    name: ClassVar[str] = "branches-in-python"

    def constraint(self, configuration, actuators, params):
        residual = ThreePRS.constraint(self, configuration, actuators, params)
        if actuators[0] > 0.1:  # a Python if on an array: fails under jit
            return residual
        return residual


class RaisesInConstraint(ThreePRS):
    name: ClassVar[str] = "raises-in-constraint"

    def constraint(self, configuration, actuators, params):
        raise ZeroDivisionError("the user's own bug")


def test_python_control_flow_on_a_traced_array_gets_the_rule_and_the_line():
    with pytest.raises(ManipulatorContractError) as error:
        check_manipulator(BranchesInPython())
    message = str(error.value)
    assert message.startswith("model 'branches-in-python': constraint (test_check_manipulator.py, line ")
    assert "asks a traced array for its value (TracerBoolConversionError)" in message
    assert "branch with jnp.where or jax.lax.cond" in message


def test_an_exception_in_the_models_code_is_named_as_the_models():
    with pytest.raises(ManipulatorContractError, match=r"model 'raises-in-constraint': constraint \(test_check_manipulator.py, line \d+\) raised ZeroDivisionError: the user's own bug"):
        check_manipulator(RaisesInConstraint())
