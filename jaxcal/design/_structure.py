"""What to build: the accuracy a calibration can reach as a function of the design dimensions.

The *structure loss* of a geometry is the predicted error after calibration
(:func:`jaxcal.design.predicted_error`: the mean over the targets of the tool point's position
error RMS, m) with a fixed plan, at the geometry ``ThreePRS(base_radius=..., ...)`` built from
the dimensions: the identification Jacobian of the plan and the task Jacobian at the targets
are recomputed there (:func:`jaxcal.design.with_geometry`), the plan's commands follow from the
geometry's inverse kinematics, and the column scale stays the nominal one (so the loss sees how
much the plan's rows tell about the parameters, not only how collinear they are). Its
derivative with respect to the dimensions goes through second derivatives of the implicit
kinematics; forward mode (``jax.jacfwd``: four dimensions, one pass each).

The workspace constraint: at every target of the output range the inverse kinematics of the
new geometry converges inside the stroke, and the condition number of the loop-closure
Jacobian ``d constraint / d configuration`` (a forward-kinematic singularity where it blows
up) stays below a bound. The optimisation (Adam on the logarithms of the dimensions, so that a
step is relative) minimises

    log(loss) + CONSTRAINT_WEIGHT * sum_t (relu(log(cond_t / bound))^2 + stroke_violation_t / (1 mm)^2),

and keeps the best iterate that satisfies the constraint (the nominal geometry when none does
better). With ``move_plan=True`` the plan moves with the structure (structure and plan
optimised jointly): the same Adam steps move its poses' fractions of the output range, projected
back onto it. Either way the constraint includes that every pose of the plan is reached inside
the new geometry's stroke.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from .._core.arrays import device_array
from .._core.errors import JaxcalInputError
from .._kinematics.kinematics import inverse_kinematics
from ._design_problem import DesignProblem, stroke_violation, with_geometry
from ._indices import predicted_error
from ._plans import MAX_STEPS
from .._kinematics.manipulator import nominal_parameters_of
from .._core.programs import program

#: The design dimensions (fields of the model) the structure studies vary, per model name.
DESIGN_DIMENSIONS = {
    "3prs": ("base_radius", "platform_radius", "link_length", "rail_spacing"),
    "ru-pus-prs": ("column_height", "base_radius", "platform_radius", "link_length"),
    "hexapod": ("base_radius", "platform_radius", "base_pair_angle", "platform_pair_angle"),
}
#: The unit of each design dimension (a model field), by name.
DIMENSION_UNITS = {
    "base_radius": "m", "platform_radius": "m", "link_length": "m", "column_height": "m",
    "rail_spacing": "rad", "base_pair_angle": "deg", "platform_pair_angle": "deg",
}
#: Weight of the constraint violation in the structure optimisation's loss.
CONSTRAINT_WEIGHT = 100.0


def design_dimensions(manipulator) -> tuple:
    """The names of the design dimensions of ``manipulator`` (see :data:`DESIGN_DIMENSIONS`)."""
    if manipulator.name not in DESIGN_DIMENSIONS:
        raise JaxcalInputError(
            f"no design dimensions are known for model {manipulator.name!r}; "
            f"known: {', '.join(DESIGN_DIMENSIONS)}"
        )
    return DESIGN_DIMENSIONS[manipulator.name]


def with_dimensions(manipulator, names: tuple, values):
    """``manipulator`` with the fields ``names`` set to ``values`` (n,) (tracers allowed)."""
    return eqx.tree_at(lambda m: tuple(getattr(m, n) for n in names), manipulator,
                       tuple(values[i] for i in range(len(names))))


def structure_loss(problem: DesignProblem, tasks, names: tuple, values):
    """The predicted mean position error (m) after calibration with the plan ``tasks`` at the
    geometry whose dimensions ``names`` are ``values`` (see the module docstring)."""
    changed = with_geometry(problem, with_dimensions(problem.manipulator, names, values))
    return predicted_error(changed, tasks).mean_position


def workspace_margins(problem: DesignProblem, names: tuple, values):
    """``(condition (M,), stroke_violation (M,) m^2, reached (M,))`` at the targets of the
    geometry with the dimensions ``values``: the loop-closure Jacobian's condition number, the
    squared distance of the commands outside the stroke, and whether the inverse kinematics
    converged inside it."""
    manipulator = with_dimensions(problem.manipulator, names, values)
    params = nominal_parameters_of(manipulator)
    ik = inverse_kinematics(manipulator, params, problem.targets)
    phi_x = jax.vmap(lambda x, q: jax.jacfwd(manipulator.constraint, argnums=0)(x, q, params))(
        ik.configuration, ik.actuators)
    s = jnp.linalg.svd(phi_x, compute_uv=False)
    return s[:, 0] / s[:, -1], stroke_violation(manipulator, ik.actuators), ik.converged & ik.within_stroke


class StructureGradient(eqx.Module):
    """Result of :func:`structure_gradient`: `names` (static), `values` (n,) the dimensions,
    `loss` (m), `gradient` (n,) by automatic differentiation (m per m or rad), `differences`
    (n,) by central differences of relative step `step`, and `relative_error` (n,) between
    them."""

    names: tuple = eqx.field(static=True)
    values: jax.Array
    loss: jax.Array
    gradient: jax.Array
    differences: jax.Array
    relative_error: jax.Array
    step: float = eqx.field(static=True)


@program
def _loss_and_gradient(problem, tasks, names, values):
    loss = lambda v: structure_loss(problem, tasks, names, v)
    return loss(values), jax.jacfwd(loss)(values)


@program
def _losses(problem, tasks, names, batch):
    return jax.vmap(lambda v: structure_loss(problem, tasks, names, v))(batch)


def structure_gradient(problem: DesignProblem, tasks, names: tuple = None, step: float = 1e-5) -> StructureGradient:
    """The gradient of :func:`structure_loss` at the nominal dimensions with respect to each
    of ``names`` (the model's :data:`DESIGN_DIMENSIONS` by default), and its central-difference
    check (relative step ``step``, all 2 n evaluations in one vmapped call)."""
    names = design_dimensions(problem.manipulator) if names is None else tuple(names)
    values = jnp.asarray([float(getattr(problem.manipulator, n)) for n in names])
    loss, gradient = _loss_and_gradient(problem, tasks, names, values)
    h = step * jnp.abs(values)
    shifts = jnp.diag(h)
    both = _losses(problem, tasks, names, jnp.concatenate([values + shifts, values - shifts]))
    differences = (both[: len(names)] - both[len(names):]) / (2 * h)
    error = jnp.abs(gradient - differences) / jnp.maximum(jnp.abs(differences), 1e-30)
    return StructureGradient(names, values, loss, gradient, differences, error, step)


class DesignMap(eqx.Module):
    """Result of :func:`design_map`: the structure loss (m) on a grid of two dimensions.

    **Fields:** `names` (static, the two dimensions); `first`, `second` (P,), (Q,) their
    values; `loss` (P, Q) m (NaN where the workspace constraint fails); `condition` (P, Q) the
    worst loop-closure condition number over the targets; `reached` (P, Q) every target
    reached inside the stroke."""

    names: tuple = eqx.field(static=True)
    first: jax.Array
    second: jax.Array
    loss: jax.Array
    condition: jax.Array
    reached: jax.Array


@program
def _map(problem, tasks, names, batch):
    def one(v):
        condition, _, reached = workspace_margins(problem, names, v)
        return structure_loss(problem, tasks, names, v), jnp.max(condition), jnp.all(reached)

    return jax.vmap(one)(batch)


def design_map(problem: DesignProblem, tasks, names: tuple, first, second) -> DesignMap:
    """The structure loss with the plan ``tasks`` over the grid ``first`` x ``second`` of the
    two dimensions ``names`` (the others nominal), in one vmapped call."""
    all_names = design_dimensions(problem.manipulator)
    names = tuple(names)
    if len(names) != 2 or not set(names) <= set(all_names):
        raise JaxcalInputError(f"a design map takes two of {all_names}, got {names}")
    nominal = np.asarray([float(getattr(problem.manipulator, n)) for n in all_names])
    first, second = np.asarray(first, float), np.asarray(second, float)
    grid = np.tile(nominal, (first.size, second.size, 1))
    grid[..., all_names.index(names[0])] = first[:, None]
    grid[..., all_names.index(names[1])] = second[None, :]
    loss, condition, reached = _map(problem, tasks, all_names, jnp.asarray(grid.reshape(-1, len(all_names))))
    shape = (first.size, second.size)
    loss = jnp.where(reached, loss, jnp.nan).reshape(shape)
    return DesignMap(names, jnp.asarray(first), jnp.asarray(second), loss, condition.reshape(shape), reached.reshape(shape))


class StructureOptimisation(eqx.Module):
    """Result of :func:`optimise_structure`.

    **Fields:** `names` (static); `nominal`, `optimised` (n,) the dimensions (m, rad or deg:
    :data:`DIMENSION_UNITS`); `nominal_loss` the predicted mean position error (m) of the
    nominal geometry with the given plan, `optimised_loss` that of the optimised geometry with
    `tasks`; `condition_bound`; `nominal_condition`, `optimised_condition` the worst loop-closure
    condition number over the targets; `history` (steps + 1,) the structure loss of every
    iterate (m); `tasks` (N, n_task) the plan of the optimised geometry (m, rad): the given
    plan, or where the plan moved with the structure (``move_plan=True``), the moved one;
    `plan_moved` (static) which of the two."""

    names: tuple = eqx.field(static=True)
    nominal: jax.Array
    optimised: jax.Array
    nominal_loss: jax.Array
    optimised_loss: jax.Array
    condition_bound: jax.Array
    nominal_condition: jax.Array
    optimised_condition: jax.Array
    history: jax.Array
    tasks: jax.Array
    plan_moved: bool = eqx.field(static=True, default=False)


def _plan_tasks(manipulator, fractions):
    lower, upper = manipulator.output_range_bounds
    return lower + (upper - lower) * fractions


@program
def _optimise_structure(problem, tasks, names, nominal, bound, steps, learning_rate, move_plan):
    # ``move_plan`` is data (one program for both modes): held fixed, the plan's fractions get
    # no gradient, so Adam never moves them, and the plan is ``tasks`` exactly.
    lower, upper = problem.manipulator.output_range_bounds

    def plan_of(x):
        return jnp.where(move_plan, _plan_tasks(problem.manipulator, x["fractions"]), tasks)

    def objective(x):
        values = jnp.exp(x["log_values"])
        plan = plan_of(x)
        loss = structure_loss(problem, plan, names, values)
        condition, violation, reached = workspace_margins(problem, names, values)
        # The plan's own poses, reached inside the stroke of the new geometry.
        manipulator = with_dimensions(problem.manipulator, names, values)
        ik = inverse_kinematics(manipulator, nominal_parameters_of(manipulator), plan)
        violation = jnp.sum(violation) + jnp.sum(stroke_violation(manipulator, ik.actuators))
        excess = jnp.sum(jax.nn.relu(jnp.log(condition / bound)) ** 2) + violation / 1e-6
        feasible = jnp.all(reached) & jnp.all(condition <= bound) & jnp.all(ik.converged & ik.within_stroke)
        return jnp.log(loss) + CONSTRAINT_WEIGHT * excess, (loss, feasible)

    optimiser = optax.adam(learning_rate)
    value_and_grad = jax.value_and_grad(objective, has_aux=True)
    start = {"log_values": jnp.log(nominal), "fractions": jnp.clip((tasks - lower) / (upper - lower), 0.0, 1.0)}

    def select(condition, a, b):
        return jax.tree_util.tree_map(lambda u, v: jnp.where(condition, u, v), a, b)

    def step(carry, _):
        x, state, best_x, best_loss = carry
        (_, (loss, feasible)), grad = value_and_grad(x)
        grad = dict(grad, fractions=jnp.where(move_plan, grad["fractions"], 0.0))
        usable = jnp.isfinite(loss) & jnp.all(jnp.isfinite(grad["log_values"])) & jnp.all(jnp.isfinite(grad["fractions"]))
        better = feasible & usable & (loss < best_loss)
        best_x, best_loss = select(better, x, best_x), jnp.where(better, loss, best_loss)
        grad = jax.tree_util.tree_map(lambda g: jnp.where(usable, g, 0.0), grad)
        updates, state = optimiser.update(grad, state, x)
        moved = optax.apply_updates(x, updates)
        # Back onto the output range, where a pose may sit on its limits.
        return (dict(moved, fractions=jnp.clip(moved["fractions"], 0.0, 1.0)), state, best_x, best_loss), loss

    (_, (loss0, _)), _ = value_and_grad(start)
    (x, _, best_x, best_loss), history = jax.lax.scan(
        step, (start, optimiser.init(start), start, loss0), None, length=steps)
    (_, (loss, feasible)), _ = value_and_grad(x)
    best_x = select(feasible & (loss < best_loss), x, best_x)
    return jnp.exp(best_x["log_values"]), plan_of(best_x), jnp.concatenate([history, loss[None]])


def optimise_structure(
    problem: DesignProblem, tasks, names: tuple = None, steps: int = 100, learning_rate: float = 0.02,
    condition_bound: float = None, *, move_plan: bool = False,
) -> StructureOptimisation:
    """Optimise the design dimensions ``names`` (the model's :data:`DESIGN_DIMENSIONS`) for the
    structure loss with the plan ``tasks`` (N, n_task) under the workspace constraint (see the
    module docstring).

    - `condition_bound`: the bound on the loop-closure Jacobian's condition number over the
      targets (1.5 times the nominal geometry's worst by default).
    - `learning_rate`: Adam's step in the logarithms of the dimensions (0.02: 2 % per step at
      most, about), and with ``move_plan`` in the plan's fractions of the output range.
    - `move_plan`: optimise the plan and the structure jointly: the poses move with the same
      Adam steps (fractions of the output range, projected back onto it after each step, as
      :func:`jaxcal.design.optimise_plan` does); ``tasks`` is the starting plan. Held fixed or
      moved, an iterate counts only where every pose of its plan is reached inside the stroke
      of its geometry. Both modes are one compiled program.

    The result is the best feasible iterate (the nominal geometry and ``tasks`` when none is
    better), so ``optimised_loss <= nominal_loss``.
    """
    names = design_dimensions(problem.manipulator) if names is None else tuple(names)
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or not 0 <= steps <= MAX_STEPS:
        raise JaxcalInputError(f"steps must be a whole number in [0, {MAX_STEPS}], got {steps!r}")
    if isinstance(learning_rate, bool) or not isinstance(learning_rate, (int, float)) or not learning_rate > 0:
        raise JaxcalInputError(f"learning_rate must be a positive number, got {learning_rate!r}")
    if not isinstance(move_plan, bool):
        raise JaxcalInputError(f"move_plan must be True or False, got {move_plan!r}")
    tasks = np.asarray(tasks, dtype=np.float64)
    n_task = len(problem.manipulator.task_components)
    if tasks.ndim != 2 or tasks.shape[1] != n_task:
        raise JaxcalInputError(f"tasks must have shape (N, {n_task}), got {tuple(tasks.shape)}")
    nominal = device_array(np.array([float(getattr(problem.manipulator, n)) for n in names]), jnp.float64)
    condition, _, reached = workspace_margins(problem, names, nominal)
    if not bool(jnp.all(reached)):
        raise JaxcalInputError("the nominal geometry does not reach its whole output range")
    ik = inverse_kinematics(problem.manipulator, problem.params, device_array(tasks, jnp.float64))
    missed = np.flatnonzero(~np.asarray(ik.converged & ik.within_stroke))
    if missed.size:
        raise JaxcalInputError(f"pose {int(missed[0]) + 1} of the plan ({missed.size} in all) is not reached inside "
                               "the stroke of the nominal geometry")
    worst = jnp.max(condition)
    bound = 1.5 * worst if condition_bound is None else jnp.asarray(float(condition_bound))
    if not bool(worst <= bound):
        raise JaxcalInputError(f"the nominal geometry's condition number {float(worst):.4g} exceeds the bound {float(bound):.4g}")
    optimised, plan, history = _optimise_structure(problem, device_array(tasks, jnp.float64), names, nominal, bound, int(steps),
                                                   device_array(learning_rate, jnp.float64), device_array(move_plan))
    condition_after, _, _ = workspace_margins(problem, names, optimised)
    return StructureOptimisation(
        names, nominal, optimised, history[0], structure_loss(problem, plan, names, optimised), bound, worst,
        jnp.max(condition_after), history, plan, move_plan,
    )
