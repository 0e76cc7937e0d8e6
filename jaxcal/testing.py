"""Check that a manipulator keeps the contract every jaxcal algorithm relies on.

In the spirit of scikit-learn's ``check_estimator``: one call on a model of your own (or a
built-in one) runs the checks below, in order, and raises :class:`ManipulatorContractError` (an
``AssertionError``) at the first broken promise, with a message that names the model and what is
wrong. It returns a summary of what it measured when everything holds.

    from jaxcal.testing import check_manipulator
    check_manipulator(jaxcal.get_model("path/to/robot.py:MyRobot"))

1. Class constants: ``name``, ``description``, ``actuator_names``, ``configuration_names``
   (non-empty, unique), ``task_components`` (unique indices into the pose 6-vector, as many as
   actuators: inverse kinematics is a square system), ``measurement_point`` (3 numbers, m),
   ``tool_point`` (None, or 3 numbers, m),
   ``stroke`` (one ``(lower, upper)`` pair per actuator, lower < upper) and ``output_range``
   (one pair per task coordinate); the manipulator is hashable (compiled functions key on it)
   and does not take a built-in model's name (files record the name).
2. ``nominal_parameters()``: an :class:`jaxcal.AbstractParameters` whose every field is a
   finite float64 array with a unit (``"m"`` or ``"rad"``) and, where given, one label per
   entry of its last axis.
3. Shapes: ``constraint`` (n_configuration,), ``platform_pose`` (6,), ``home_configuration``
   (n_configuration,), ``inverse_kinematics_guess`` and ``in_working_mode``.
4. Purity: every method, called twice with the same arguments, returns identical results, and
   jit-compiled equals eager to 1e-12 (a method that reads global mutable state or random
   numbers fails).
5. The nominal output range, on a grid, with :func:`jaxcal.check_workspace`: inverse
   kinematics converges inside the stroke, forward kinematics of its actuator inputs returns
   the same pose to 1e-9, and the loop-closure and inverse-kinematic condition numbers are
   finite and below ``condition_bound``.
6. A real machine (parameters with random errors of 0.1 mm and 1 mrad), at random poses and
   on the grid: the same round trips, and forward kinematics closes the loops (residual below
   :data:`jaxcal.internal.RESIDUAL_TOLERANCE`) in the working mode (``in_working_mode`` accepts it).
7. Batched (vmapped) forward kinematics equals a Python loop over the random poses.
8. The identification Jacobian (6-DOF, :func:`jaxcal.identification_jacobian`) equals central
   finite differences of forward kinematics.
9. Meaning, where shapes and round trips cannot tell: every parameter moves the measured pose
   at the random poses (or is declared in its class's ``without_effect``, with the reason);
   the units are consistent (scaling every length, the parameters in ``"m"`` and the actuator
   inputs, by ``1 + s`` scales the platform position by ``1 + s`` and leaves its orientation
   unchanged; where it does not and one field's unit would make it so, that field is named,
   and otherwise the departure is reported as ``scale_error``); each stroke
   is of the order of the travel its output range uses (not 100 times wider: a stroke in mm),
   and angle ranges lie within +-pi.

Instruments have a contract of their own: :func:`check_measurement` (see
:mod:`jaxcal._identification.measurement_contract`).

A method that raises, or that branches in Python on a traced array (``if x > 0`` inside
``jit``), fails the check with a message naming the method, its file and line, and the rule.

Time: a few seconds to a minute per model on a 2-core CPU, most of it compilation. The knobs
are ``n_poses`` (random poses), ``points_per_axis`` (the grid) and ``fd_poses`` (poses of the
finite-difference check, which costs 2 forward kinematics per parameter and pose).
"""

import dataclasses
import math
import operator
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._identification.jacobian import identification_jacobian
from ._kinematics.kinematics import (
    RESIDUAL_TOLERANCE,
    check_workspace,
    forward_kinematics,
    inverse_kinematics,
    sample_tasks,
    task_grid,
    tool_poses,
)
from ._kinematics.manipulator import POSE_COMPONENT_NAMES, AbstractManipulator
from ._core.model_errors import own_errors_named
from ._kinematics.parameters import (
    AbstractParameters,
    flatten_parameters,
    host_flat,
    parameter_fields,
    parameter_names,
    parameter_units,
)
from ._measurement.measurement import Measurement
from ._identification.measurement_contract import MeasurementReport, check_measurement
from ._measurement.contract import MeasurementContractError, check_measurement_shapes
from ._measurement.simulation import perturb_parameters
from ._core.programs import program
from ._core.seeds import key_from_seed

#: Tolerance (m, rad) of the forward-inverse round trip, as in :func:`jaxcal.check_workspace`.
ROUND_TRIP_TOLERANCE = 1e-9
#: Tolerance of jit against eager and of vmap against a loop, relative to the values' size.
EXECUTION_TOLERANCE = 1e-12


class ContractReport(NamedTuple):
    """What :func:`check_manipulator` measured on a model that keeps the contract."""

    model: str
    grid_points: int
    random_poses: int
    max_constraint_condition: float
    max_inverse_condition: float
    max_round_trip_error: float  # m or rad
    jacobian_error: float  # relative to the Jacobian's largest entry
    #: Departure from scale covariance, m or rad per unit scale (see the module docstring):
    #: 0.0 where every length of the model is a parameter in m; otherwise lengths written into
    #: its code as numbers, or parameters in other units (rad/m), which calibration cannot
    #: identify or whose datum and simulated errors are not 0.1 mm / 1 mrad.
    scale_error: float


class ManipulatorContractError(AssertionError):
    """A manipulator breaks the contract of :class:`jaxcal.AbstractManipulator`; the message
    names the model and what is wrong."""


class _Checker:
    def __init__(self, manipulator):
        self.label = repr(getattr(type(manipulator), "name", type(manipulator).__name__))

    def fail(self, message):
        raise ManipulatorContractError(f"model {self.label}: {message}")

    def require(self, condition, message):
        if not condition:
            self.fail(message)


def _max_abs(a, b):
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return float(np.max(np.abs(a - b), initial=0.0))


def _leaves(tree):
    return [np.asarray(x) for x in jax.tree_util.tree_leaves(tree)]


def _format_task(manipulator, task):
    return ", ".join(
        f"{n}={float(v):.6g} {u}"
        for n, v, u in zip(manipulator.task_names, task, manipulator.task_units)
    )


def _check_constants(m, c: _Checker):
    cls = type(m)
    for attr in ("name", "description"):
        value = getattr(cls, attr, None)
        c.require(
            isinstance(value, str) and value,
            f"class constant {attr} must be a non-empty str, got {value!r}",
        )
    from .models import MODELS

    c.require(
        m.name not in MODELS or type(m) is MODELS[m.name],
        f"name {m.name!r} is a built-in model's; files record the name, so choose another",
    )
    for attr in ("actuator_names", "configuration_names"):
        value = getattr(cls, attr, None)
        c.require(
            isinstance(value, tuple) and value and all(isinstance(v, str) and v for v in value),
            f"class constant {attr} must be a non-empty tuple of names, got {value!r}",
        )
        c.require(len(set(value)) == len(value), f"{attr} {value} has a duplicate name")
    components = getattr(cls, "task_components", None)
    c.require(
        isinstance(components, tuple) and components,
        f"task_components must be a non-empty tuple, got {components!r}",
    )
    for index in components:
        try:
            ok = 0 <= operator.index(index) < 6
        except TypeError:
            ok = False
        c.require(
            ok,
            f"task_components {components}: {index!r} is no index into the pose 6-vector "
            f"{POSE_COMPONENT_NAMES} (0 to 5)",
        )
    c.require(
        len(set(components)) == len(components),
        f"task_components {components} has a duplicate index",
    )
    c.require(
        len(components) == m.n_actuators,
        f"{len(components)} task coordinates {m.task_names} for {m.n_actuators} actuators "
        f"{m.actuator_names}: inverse kinematics needs as many task coordinates as actuators",
    )
    point = getattr(cls, "measurement_point", None)
    c.require(
        isinstance(point, (tuple, list))
        and len(point) == 3
        and all(isinstance(v, (int, float)) and math.isfinite(v) for v in point),
        f"measurement_point must be 3 finite numbers (m, platform frame), got {point!r}",
    )
    tool = getattr(cls, "tool_point", None)
    c.require(
        tool is None
        or (isinstance(tool, (tuple, list)) and len(tool) == 3
            and all(isinstance(v, (int, float)) and math.isfinite(v) for v in tool)),
        f"tool_point must be None (the measurement point) or 3 finite numbers (m, platform frame), got {tool!r}",
    )
    for attr, per, names, units in (
        ("stroke", "actuator", m.actuator_names, ("m",) * m.n_actuators),
        ("output_range", "task coordinate", m.task_names, m.task_units),
    ):
        value = getattr(m, attr, None)
        try:
            bounds = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            bounds = np.zeros(0)
        c.require(
            bounds.shape == (len(names), 2),
            f"{attr} must hold one (lower, upper) pair per {per} {names}, got {value!r}",
        )
        for name, unit, (lower, upper) in zip(names, units, bounds):
            c.require(
                np.isfinite(lower) and np.isfinite(upper) and lower < upper,
                f"{attr} of {name}: ({lower}, {upper}) {unit} is not a finite interval with "
                "lower < upper",
            )
            c.require(
                unit != "rad" or (lower >= -math.pi - 1e-12 and upper <= math.pi + 1e-12),
                f"{attr} of {name}: ({lower:.6g}, {upper:.6g}) rad reaches beyond +-pi: "
                "jaxcal's angles are in rad (degrees?)",
            )
    try:
        hash(m)
    except TypeError as error:
        c.fail(
            f"the manipulator is not hashable ({error}); jaxcal's compiled functions and caches "
            "key on it: make its fields floats and tuples, not lists or arrays"
        )


def _check_parameters(m, c: _Checker):
    params = m.nominal_parameters()
    c.require(
        isinstance(params, AbstractParameters),
        "nominal_parameters() must return a jaxcal.AbstractParameters, got "
        f"{type(params).__name__}",
    )
    cls = type(params)
    fields = [f.name for f in dataclasses.fields(params)]
    c.require(fields, f"{cls.__name__} has no parameter fields")
    for table in ("units", "component_labels"):
        stray = sorted(set(getattr(cls, table)) - set(fields))
        if stray:
            c.fail(f"{cls.__name__}.{table} names {stray[0]!r}, which is no field of it")
    for field in fields:
        value = getattr(params, field)
        c.require(
            isinstance(value, (jax.Array, np.ndarray)),
            f"parameter field {field!r} is a {type(value).__name__}, not an array",
        )
        c.require(
            value.dtype == jnp.float64, f"parameter field {field!r} is {value.dtype}, not float64"
        )
        c.require(
            not getattr(value, "weak_type", False),
            f"parameter field {field!r} is weakly typed (made from a Python number, as "
            "jnp.asarray(0.0) or jnp.full(3, 0.4) make it): every compiled function would be "
            "built twice, once for it and once for identified parameters; give dtype=jnp.float64",
        )
        c.require(bool(np.all(np.isfinite(value))), f"parameter field {field!r} is not finite")
        unit = cls.units.get(field)
        c.require(
            unit in ("m", "rad"),
            f"parameter field {field!r} has no unit: {cls.__name__}.units must map it to "
            "'m' or 'rad'" + ("" if unit is None else f", not {unit!r}"),
        )
        labels = cls.component_labels.get(field)
        if labels is not None:
            c.require(
                value.ndim >= 1 and len(labels) == value.shape[-1],
                f"parameter field {field!r} of shape {tuple(value.shape)} has {len(labels)} "
                f"component labels {tuple(labels)}: one per entry of its last axis expected",
            )
    names = parameter_names(params)
    c.require(len(set(names)) == len(names), "two parameters have the same name")
    return params


def _check_shapes(m, params, c: _Checker):
    home = m.home_configuration()
    n = m.n_configuration
    c.require(
        np.shape(home) == (n,),
        f"home_configuration() returned shape {np.shape(home)}, expected ({n},): one entry per "
        f"configuration name {m.configuration_names}",
    )
    lower, upper = m.stroke_bounds
    mid = 0.5 * (lower + upper)
    residual = m.constraint(home, mid, params)
    c.require(
        np.shape(residual) == (n,),
        f"constraint returned {int(np.size(residual))} equations (shape {np.shape(residual)}), "
        f"expected {n}: one per configuration entry {m.configuration_names}",
    )
    pose = m.platform_pose(home, params)
    c.require(
        np.shape(pose) == (6,),
        f"platform_pose returned shape {np.shape(pose)}, expected (6,): {POSE_COMPONENT_NAMES}",
    )
    for what, value in (
        ("home_configuration()", home),
        ("constraint", residual),
        ("platform_pose", pose),
    ):
        c.require(
            jnp.asarray(value).dtype == jnp.float64,
            f"{what} returned {jnp.asarray(value).dtype}, not float64",
        )
        c.require(
            bool(np.all(np.isfinite(value))), f"{what} is not finite at the home configuration"
        )
    task = 0.5 * sum(m.output_range_bounds)
    guess = m.inverse_kinematics_guess(task, params)
    got = [np.shape(g) for g in guess] if isinstance(guess, tuple) else type(guess).__name__
    c.require(
        isinstance(guess, tuple)
        and len(guess) == 2
        and np.shape(guess[0]) == (n,)
        and np.shape(guess[1]) == (m.n_actuators,),
        f"inverse_kinematics_guess must return (configuration ({n},), actuators "
        f"({m.n_actuators},)), got {got}",
    )
    mode = m.in_working_mode(home, mid, params)
    c.require(
        np.shape(mode) == (),
        f"in_working_mode returned shape {np.shape(mode)}, expected a scalar bool",
    )
    return home, mid, task


def _check_purity(m, params, home, mid, task, c: _Checker):
    calls = {
        "nominal_parameters": (lambda: m.nominal_parameters(), ()),
        "home_configuration": (lambda: m.home_configuration(), ()),
        "constraint": (m.constraint, (home, mid, params)),
        "platform_pose": (m.platform_pose, (home, params)),
        "inverse_kinematics_guess": (m.inverse_kinematics_guess, (task, params)),
        "in_working_mode": (m.in_working_mode, (home, mid, params)),
    }
    for name, (method, args) in calls.items():
        first, second = _leaves(method(*args)), _leaves(method(*args))
        same = all(
            a.shape == b.shape and np.array_equal(a, b, equal_nan=True)
            for a, b in zip(first, second)
        )
        c.require(
            same,
            f"{name} is not pure: two calls with the same arguments gave different results; "
            "it must not read global mutable state or random numbers",
        )
        jitted = _leaves(jax.jit(lambda *a, method=method: method(*a))(*args))
        error = max(
            (
                _max_abs(a, b) / max(1.0, float(np.max(np.abs(a), initial=0.0)))
                for a, b in zip(first, jitted)
            ),
            default=0.0,
        )
        c.require(
            error <= EXECUTION_TOLERANCE,
            f"{name} jit-compiled differs from eager by {error:.3g}: "
            "it must be a pure function of its arguments",
        )


def _check_round_trips(m, params, tasks, labels, c: _Checker):
    """Inverse then forward kinematics at every task; ``labels[k]`` says where task k is from."""
    ik = inverse_kinematics(m, params, tasks)
    fk = forward_kinematics(m, params, ik.actuators)
    at_solutions = jax.jit(
        jax.vmap(
            lambda x, a, p: (m.constraint(x, a, p), m.in_working_mode(x, a, p)),
            in_axes=(0, 0, None),
        )
    )
    residual, mode = at_solutions(fk.configuration, ik.actuators, params)
    residual, mode = np.max(np.abs(np.asarray(residual)), axis=-1), np.asarray(mode)
    reached = np.asarray(tool_poses(m, ik.pose))[:, list(m.task_components)]
    task_error = np.max(np.abs(reached - np.asarray(tasks)), axis=-1)
    pose_error = np.max(np.abs(np.asarray(fk.pose) - np.asarray(ik.pose)), axis=-1)
    lower, upper = (np.asarray(b) for b in m.stroke_bounds)
    q = np.asarray(ik.actuators)

    def where(k):
        return f"{labels[k]} task ({_format_task(m, tasks[k])})"

    def outside(k):
        a = int(np.argmax(np.maximum(lower - q[k], q[k] - upper)))
        return (
            f"{m.actuator_names[a]} = {q[k, a]:.6g} m is outside [{lower[a]:.6g}, {upper[a]:.6g}] m"
        )

    ik_residual = np.asarray(ik.residual_norm)
    solved_but_rejected = ~np.asarray(ik.converged) & (ik_residual <= RESIDUAL_TOLERANCE)
    failures = (
        (
            solved_but_rejected,
            lambda k: (
                f"inverse kinematics solved the loops at {where(k)} (residual "
                f"{ik_residual[k]:.3g}), but in_working_mode rejects the solution "
                f"(configuration {np.asarray(ik.configuration[k]).tolist()}): Newton went from "
                "inverse_kinematics_guess to another working or assembly mode, or "
                "in_working_mode is stricter than the output range"
            ),
        ),
        (
            ~np.asarray(ik.converged) | (task_error > ROUND_TRIP_TOLERANCE),
            lambda k: (
                f"inverse kinematics did not converge, first at {where(k)} (residual "
                f"{ik_residual[k]:.3g})"
            ),
        ),
        (
            ~np.asarray(ik.within_stroke),
            lambda k: (
                f"the output range is not reachable inside the stroke: first at {where(k)}, "
                f"{outside(k)}"
            ),
        ),
        (
            residual > RESIDUAL_TOLERANCE,
            lambda k: (
                f"forward kinematics did not close the loops, first at {where(k)}: residual "
                f"{residual[k]:.3g} m > RESIDUAL_TOLERANCE {RESIDUAL_TOLERANCE:g} m"
            ),
        ),
        (
            ~mode,
            lambda k: (
                f"in_working_mode rejects the forward-kinematic solution at {where(k)}, which "
                f"closes the loops (configuration {np.asarray(fk.configuration[k]).tolist()})"
            ),
        ),
        (
            pose_error > ROUND_TRIP_TOLERANCE,
            lambda k: (
                f"forward kinematics of the inverse kinematics' actuator inputs returns another "
                f"pose at {where(k)}: max difference {pose_error[k]:.3g} (m, rad) > "
                f"{ROUND_TRIP_TOLERANCE:g}"
            ),
        ),
    )
    for failed, message in failures:
        if np.any(failed):
            c.fail(
                f"{message(int(np.argmax(failed)))} ({int(np.sum(failed))} of {len(failed)} tasks)"
            )
    return ik, fk, float(np.max(pose_error, initial=0.0))


def check_manipulator(
    manipulator: AbstractManipulator,
    *,
    n_poses: int = 8,
    seed: int = 0,
    rtol: float = 1e-6,
    points_per_axis: int | None = None,
    fd_poses: int = 2,
    condition_bound: float = 1e4,
) -> ContractReport:
    """Run the contract checks of the module docstring on ``manipulator``.

    **Arguments:**

    - `manipulator`: an instance of a :class:`jaxcal.AbstractManipulator` subclass.
    - `n_poses`: random poses of the output range for the round trips and the vmap check (8).
    - `seed`: seed of the ``jax.random`` key for the poses and the perturbed parameters (0).
    - `rtol`: largest difference between the identification Jacobian and central differences
      (step 1e-6 m or rad), relative to the Jacobian's largest entry (1e-6).
    - `points_per_axis`: grid points per task coordinate; by default the most that keep the grid
      at or below 1000 points, and at least 3 (corners and centre).
    - `fd_poses`: poses of the finite-difference check (2).
    - `condition_bound`: largest acceptable condition number of the loop-closure and
      inverse-kinematic Jacobians on the grid (1e4).

    Returns a :class:`ContractReport` of what it measured; raises
    :class:`ManipulatorContractError` naming what is wrong.
    """
    with _the_models_errors_named(manipulator):
        return _check_manipulator(
            manipulator, n_poses, seed, rtol, points_per_axis, fd_poses, condition_bound
        )


def _the_models_errors_named(manipulator):
    """An exception raised in the model's own code becomes a :class:`ManipulatorContractError`
    naming its method, file and line (:func:`jaxcal._core.model_errors.describe_model_error`)."""
    return own_errors_named(manipulator, ManipulatorContractError, f"model {_Checker(manipulator).label}")


def check_manipulator_shapes(manipulator: AbstractManipulator) -> None:
    """The quick part of :func:`check_manipulator` (checks 1 to 3 of the module docstring:
    class constants, parameters, shapes of every method's result), in well under a second;
    raises :class:`ManipulatorContractError` naming what is wrong. The command line runs it on
    a model of the user's when a command fails inside jaxcal, to tell a broken model from a
    bug of jaxcal's."""
    c = _Checker(manipulator)
    c.require(
        isinstance(manipulator, AbstractManipulator),
        f"{type(manipulator).__name__} is not a jaxcal.AbstractManipulator",
    )
    with _the_models_errors_named(manipulator):
        _check_constants(manipulator, c)
        _check_shapes(manipulator, _check_parameters(manipulator, c), c)


def _check_manipulator(manipulator, n_poses, seed, rtol, points_per_axis, fd_poses, condition_bound):
    c = _Checker(manipulator)
    c.require(
        isinstance(manipulator, AbstractManipulator),
        f"{type(manipulator).__name__} is not a jaxcal.AbstractManipulator",
    )
    _check_constants(manipulator, c)
    params = _check_parameters(manipulator, c)
    home, mid, centre = _check_shapes(manipulator, params, c)
    _check_purity(manipulator, params, home, mid, centre, c)

    n_task = len(manipulator.task_components)
    if points_per_axis is None:
        points_per_axis = max(3, math.floor(1000 ** (1.0 / n_task) + 1e-9))
    pose_key, error_key = jax.random.split(key_from_seed(seed))
    grid = task_grid(manipulator, points_per_axis)

    report = check_workspace(manipulator, params, points_per_axis)
    if not report.all_ok:  # find out what fails, and where
        _check_round_trips(manipulator, params, grid, ["grid"] * grid.shape[0], c)
        c.fail("jaxcal.check_workspace reports failures on the grid")
    conditions = {}
    for field in ("constraint_condition", "inverse_condition"):
        value = np.asarray(getattr(report, field))
        worst = int(np.argmax(np.where(np.isfinite(value), value, np.inf)))
        conditions[field] = float(value[worst])
        c.require(
            np.isfinite(value[worst]) and value[worst] < condition_bound,
            f"{field.replace('_', ' ')} {value[worst]:.4g} >= {condition_bound:g} at grid task "
            f"({_format_task(manipulator, grid[worst])}): near a singularity",
        )

    # A real machine: the same round trips on the grid and at random poses, with errors.
    perturbed = perturb_parameters(params, error_key)
    tasks = jnp.concatenate([sample_tasks(manipulator, pose_key, n_poses), grid])
    labels = ["random"] * n_poses + ["grid"] * grid.shape[0]
    labels = [f"{label} (perturbed parameters)" for label in labels]
    ik, fk, round_trip_error = _check_round_trips(manipulator, perturbed, tasks, labels, c)
    _check_stroke_use(manipulator, np.asarray(ik.actuators)[n_poses:], c)

    q = ik.actuators[:n_poses]
    for k in range(n_poses):
        one = forward_kinematics(manipulator, perturbed, q[k])
        error = _max_abs(one.pose, fk.pose[k])
        c.require(
            error <= EXECUTION_TOLERANCE and bool(one.converged) == bool(fk.converged[k]),
            f"vmapped forward kinematics differs from a loop at random pose {k} by {error:.3g}",
        )
    measurement = Measurement(dof=6, tool_point=manipulator.measurement_point)
    result = identification_jacobian(manipulator, perturbed, q, measurement)
    jac = np.asarray(result.jacobian)
    c.require(
        bool(np.all(np.asarray(result.converged))) and np.all(np.isfinite(jac)),
        "the identification Jacobian is not finite, or forward kinematics failed under it",
    )
    jacobian_error = _check_jacobian(manipulator, perturbed, q[:fd_poses], jac[:fd_poses], rtol, c)
    _check_effects(perturbed, jac, c)
    scale_error = _check_units(manipulator, perturbed, q, fk.configuration[:n_poses], c)
    return ContractReport(
        model=manipulator.name,
        grid_points=int(grid.shape[0]),
        random_poses=int(n_poses),
        max_constraint_condition=conditions["constraint_condition"],
        max_inverse_condition=conditions["inverse_condition"],
        max_round_trip_error=round_trip_error,
        jacobian_error=jacobian_error,
        scale_error=scale_error,
    )


def _check_jacobian(m, params, q, jac, rtol, c: _Checker):
    """Largest relative difference of the 6-DOF identification Jacobian ``jac`` at ``q`` from
    central differences of the measured pose (step 1e-6 in every flat parameter)."""
    measurement = Measurement(dof=6, tool_point=m.measurement_point)
    flat, unflatten = flatten_parameters(params)
    h = 1e-6

    def predicted(f, pose):
        # Single-pose forward kinematics: the program compiled for the vmap check, reused.
        return measurement.measure(forward_kinematics(m, unflatten(f), q[pose]).pose)

    fd = np.zeros_like(jac)
    for pose in range(q.shape[0]):
        for i in range(flat.shape[0]):
            step = jnp.zeros_like(flat).at[i].set(h)
            fd[pose, :, i] = (predicted(flat + step, pose) - predicted(flat - step, pose)) / (2 * h)
    scale = float(np.max(np.abs(jac)))
    c.require(scale > 0, "the identification Jacobian is zero: no parameter moves the platform")
    error = float(np.max(np.abs(jac - fd))) / scale
    if error > rtol:
        column = int(np.argmax(np.max(np.abs(jac - fd), axis=(0, 1))))
        c.fail(
            f"the identification Jacobian differs from central finite differences by {error:.3g} "
            f"(relative, > rtol {rtol:g}), worst in parameter {parameter_names(params)[column]!r}"
        )
    return error


#: A parameter whose 0.1 mm / 1 mrad change moves the measured pose by less than this times
#: the largest parameter's effect has none (the built-in models' least: 2e-5, the tracker's
#: column axis point along that axis).
NO_EFFECT_RATIO = 1e-10
#: Largest departure from scale covariance (m or rad per unit scale, relative to the platform
#: position's size where that is above 1 m) that counts as rounding (built-in models: 1e-15).
SCALE_TOLERANCE = 1e-9
#: A stroke wider than this times the travel its output range uses is refused.
STROKE_USE_RATIO = 100.0


def _check_stroke_use(m, actuators, c: _Checker):
    """Each stroke is of the order of the travel the output range's grid uses (``actuators``:
    the grid's inverse kinematics, (n_grid, n_actuators), m)."""
    lower, upper = (np.asarray(b) for b in m.stroke_bounds)
    travel = np.max(actuators, axis=0) - np.min(actuators, axis=0)
    for name, lo, hi, used in zip(m.actuator_names, lower, upper, travel):
        c.require(
            (hi - lo) <= STROKE_USE_RATIO * used,
            f"stroke of {name} ({lo:.6g}, {hi:.6g}) m is {(hi - lo) / max(used, 1e-300):.3g} times "
            f"the {used:.3g} m of travel its output range uses: jaxcal's lengths are in m "
            "(a stroke in mm?), and a stroke should bound the actuator's real travel",
        )


def _declared_without_effect(params, names, c: _Checker) -> np.ndarray:
    """(n_params,) bool: the entries the parameters' ``without_effect`` declares."""
    declared = np.zeros(len(names), bool)
    fields = [name.split("[")[0].split(".")[0] for name in names]
    for owner in {type(params)} | {owner for owner, _, _ in parameter_fields(params)}:
        for key, reason in getattr(owner, "without_effect", {}).items():
            hits = [i for i, (name, field) in enumerate(zip(names, fields)) if key in (name, field)]
            c.require(hits, f"{owner.__name__}.without_effect names {key!r}, which is no parameter")
            c.require(
                isinstance(reason, str) and reason.strip(),
                f"{owner.__name__}.without_effect[{key!r}] must give the reason (a str)",
            )
            declared[hits] = True
    return declared


def _check_effects(params, jac, c: _Checker):
    """Every parameter moves the measured pose (``jac``: (N, 6, n_params) at N poses) by the
    order its unit implies, unless declared without effect."""
    names, units = parameter_names(params), parameter_units(params)
    unit_change = np.asarray([1e-4 if u == "m" else 1e-3 for u in units])
    effect = np.max(np.abs(jac), axis=(0, 1)) * unit_change  # m or rad
    none = effect <= NO_EFFECT_RATIO * np.max(effect)
    declared = _declared_without_effect(params, names, c)
    for i in np.flatnonzero(none & ~declared):
        change = "0.1 mm" if units[i] == "m" else "1 mrad"
        c.fail(
            f"parameter {names[i]!r} does not move the measured pose at any of {jac.shape[0]} "
            f"random poses (a {change} change moves it by {effect[i]:.3g} m or rad at most): "
            "it is no part of the constraint or the platform pose; remove it, or declare it "
            f"with the reason in {type(params).__name__}.without_effect"
        )
    for i in np.flatnonzero(declared & ~none):
        c.fail(
            f"parameter {names[i]!r} is declared without effect, but a change of it moves the "
            f"measured pose by {effect[i]:.3g} m or rad"
        )


def _field_directions(params):
    """``(names, units, directions (n_fields, n_params))``: each field's entries of the flat
    parameter vector (its values there, zero elsewhere)."""
    flat = host_flat(params)
    names, units, rows = [], [], []
    for owner, field, entries in parameter_fields(params):
        row = np.zeros_like(flat)
        row[entries] = flat[entries]
        names.append(field)
        units.append(owner.units[field])
        rows.append(row)
    return names, units, np.stack(rows)


def _scale_rates(m, params, q, configurations, directions, actuator_rates):
    """(N, n_directions, 6) derivative of the platform pose at ``q`` (N, n_actuators) along
    each direction of the flat parameters (row of ``directions``) with the actuator inputs
    moving at ``actuator_rates[d] * q``."""
    flat, unflatten = flatten_parameters(params)

    def one(q, x0):
        def along(direction, rate):
            def pose(s):
                return forward_kinematics(m, unflatten(flat + s * direction), q + s * rate * q, x0).pose

            return jax.jvp(pose, (jnp.zeros(()),), (jnp.ones(()),))[1]

        return jax.vmap(along)(directions, actuator_rates)

    return jax.vmap(one)(q, configurations)


_scale_rates_program = program(_scale_rates)


def _check_units(m, params, q, configurations, c: _Checker):
    """Scale covariance: all lengths (the parameters in m and the actuator inputs) times
    ``1 + s`` scale the platform position by ``1 + s`` and leave its orientation unchanged.
    Where they do not and one field's unit would make them, that field is named; otherwise
    the departure (m or rad per unit scale) is returned, 0.0 when within rounding."""
    names, units, fields = _field_directions(params)
    lengths = np.sum(fields[[u == "m" for u in units]], axis=0)
    directions = np.concatenate([lengths[None], fields])
    actuator_rates = np.concatenate([[1.0], np.zeros(len(names))])
    rates = np.asarray(_scale_rates_program(m, params, q, configurations, directions, actuator_rates))
    poses = np.asarray(forward_kinematics(m, params, q, configurations).pose)
    expected = np.concatenate([poses[:, :3], np.zeros_like(poses[:, 3:])], axis=1)
    mismatch = rates[:, 0] - expected  # (N, 6)
    tolerance = SCALE_TOLERANCE * max(1.0, float(np.max(np.abs(poses[:, :3]))))
    worst = float(np.max(np.abs(mismatch)))
    if worst <= tolerance:
        return 0.0
    # A field in m that is an angle: its rate should not be there; one in rad that is a
    # length: its rate is missing.
    sign = np.asarray([1.0 if u == "m" else -1.0 for u in units])
    left = np.max(np.abs(mismatch[:, None, :] - sign[None, :, None] * rates[:, 1:]), axis=(0, 2))
    best = int(np.argmin(left))
    rule = (
        "scaling every length (the parameters in 'm' and the actuator inputs) by 1 + s should "
        "scale the platform position by 1 + s and leave its orientation unchanged; it departs "
        f"by {worst:.3g} (m or rad per unit s)"
    )
    if left[best] <= tolerance:
        other = "rad" if units[best] == "m" else "m"
        c.fail(
            f"parameter field {names[best]!r} has the unit {units[best]!r}, but the model treats "
            f"it as {'an angle' if other == 'rad' else 'a length'} ({other!r}): {rule}, and by "
            f"{left[best]:.3g} with {names[best]!r} in {other!r}"
        )
    # No one unit explains it: lengths written into the code as numbers, or parameters in
    # other units (rad/m); allowed, and reported.
    return worst


__all__ = [
    "ContractReport",
    "ManipulatorContractError",
    "MeasurementContractError",
    "MeasurementReport",
    "ROUND_TRIP_TOLERANCE",
    "check_manipulator",
    "check_manipulator_shapes",
    "check_measurement",
    "check_measurement_shapes",
]
