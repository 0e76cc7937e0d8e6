"""Measurement plans: the exchange plan, refined by projected gradient steps in task space.

A plan of N poses is given by task coordinates (N, n_task) inside the output range. The
optimiser moves their *fractions* of the range,

    f = (tasks - lower) / (upper - lower)        in [0, 1],

and after every step clips ``f`` back onto ``[0, 1]``: a projection onto the box, so that a
pose may sit on a limit of the output range (where most coordinates of a D-optimal plan are:
70-100 % of those of the built-in models' exchange plans). The stroke and the working mode are
not boxes in task space; they are handled by a penalty and a check:

- the loss adds ``STROKE_PENALTY * sum(violation^2)``, the squared distance (m) of each
  actuator command outside the stroke (zero inside), and a step whose loss is not finite (a
  pose the kinematics do not reach) is not taken;
- every iterate is checked (inverse kinematics converged inside the stroke, in the working
  mode, and forward kinematics converged from those commands): the best *feasible* iterate of
  each start is what it returns, and the starting plans are checked before anything runs.
  (On the built-in models the whole output range lies inside the stroke and the working mode,
  so the penalty stays zero and the check only confirms it.)

The starts: the greedy + exchange plan for the same criterion over the candidate poses (the
problem's targets by default; :func:`jaxcal.design.exchange_plan`), and ``starts`` random plans
drawn uniformly over the output range. Each start keeps the best feasible iterate it met, so
the result is never worse than the exchange plan on its own criterion.

The steps: Adam (Kingma & Ba 2015; ``optax.adam``) with a cosine-decaying step size on the
loss of :class:`jaxcal.design.Criterion` (the logarithm of the criterion), every start at once
(``jax.vmap`` inside one ``lax.scan``: one compiled program). Why Adam and not a quasi-Newton
method: (i) its per-coordinate normalisation makes one step size (a fraction of the range) fit
every criterion and model, where raw gradients differ by orders of magnitude; (ii) O2-O4 are
built on extreme singular values, not differentiable where two cross, and the predicted error
on a maximum over the targets: line searches and curvature pairs break down on such kinks;
(iii) a fixed number of steps vmaps over the starts without line-search loops. With
``steps=0`` no gradient program is built: the result is the best of the starts, the exchange
plan on the built-in models (what ``jaxcal design poses`` does unless ``--steps`` is given).

The gradient goes through the identification Jacobian (a second derivative through the
implicit kinematics): its program is the costliest a design study compiles (8-17 s of XLA
compilation on this project's 2-core machine), which the exchange plan does without.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from .._core.arrays import array_namespace, device_array
from .._core.errors import JaxcalError, JaxcalInputError
from .._kinematics.kinematics import inverse_kinematics, sample_tasks
from ._design_problem import DesignProblem, check_plan_size, plan_rows, pose_rows, stroke_violation
from ._indices import CRITERIA, PlanIndices, check_criterion, indices_of_rows, spectral_indices
from ._selection import exchange_plan
from .._core.programs import program
from .._core.sizes import check_memory, jacobian_bytes

#: The most optimiser steps a design study takes (a scan of that length: hours at most).
MAX_STEPS = 100_000
#: The gradient program's memory over its plans' rows (measured 2.2 on the 3-PRS), with a margin.
GRADIENT_MEMORY_FACTOR = 4
#: Weight of the squared stroke violation (m^2) in the loss.
STROKE_PENALTY = 1e6
#: Default step size of Adam, a fraction of the output range, at the start of the cosine decay.
LEARNING_RATE = 0.02
#: The step size decays to this fraction of its start.
FINAL_LEARNING_RATE_FRACTION = 0.02


def _tasks(manipulator, fractions):
    lower, upper = manipulator.output_range_bounds
    return lower + (upper - lower) * fractions


def plan_feasibility(manipulator, params, tasks):
    """``(ok (N,), stroke_violation (N,))``: whether each pose of ``tasks`` (N, n_task) is
    reached (inverse kinematics of ``params`` converged inside the stroke, in the working mode),
    and the squared distance (m^2) of its actuator commands outside the stroke."""
    ik = inverse_kinematics(manipulator, params, tasks)
    return ik.converged & ik.within_stroke, stroke_violation(manipulator, ik.actuators)


@program
def random_plans(manipulator, key, starts: int, n_poses: int):
    """``starts`` plans of ``n_poses`` poses drawn uniformly over the output range (what
    ``jaxcal simulate`` does), (starts, n_poses, n_task)."""
    return jax.vmap(lambda k: sample_tasks(manipulator, k, n_poses))(jax.random.split(key, starts))


def _loss_and_feasible(problem, criterion, fractions):
    # One inverse kinematics for the Jacobian and the stroke penalty, and the singular
    # vectors only for the criterion that needs them: the gradient program is the costliest
    # a design study compiles.
    tasks = _tasks(problem.manipulator, fractions)
    weighted, ok, actuators = plan_rows(problem.manipulator, problem.params, problem.measurement, problem.identified,
                                        tasks)
    jacobian = weighted / problem.column_scale
    if criterion == "error":
        _, s, vt = jnp.linalg.svd(jacobian, full_matrices=False)
    else:
        s, vt = jnp.linalg.svd(jacobian, compute_uv=False), None
    violation = jnp.sum(stroke_violation(problem.manipulator, actuators))
    loss = CRITERIA[criterion].loss(spectral_indices(problem, s, vt, jacobian.shape[0])) + STROKE_PENALTY * violation
    return loss, jnp.all(ok)


class PlanOptimisation(eqx.Module):
    """Result of :func:`optimise_plan` (K starts, N poses).

    **Fields:**

    - `criterion`: its name (static).
    - `tasks`: (N, n_task) the optimised plan: the best feasible plan over all starts and
      steps (m, rad); `actuators`: (N, n_act) its commands by the nominal inverse kinematics
      (m or rad).
    - `value`: its criterion value.
    - `start_tasks`: (K, N, n_task) the starting plans: the exchange plan first where
      ``exchange`` is true, then the random ones.
    - `start_values`: (K,) their criterion values.
    - `plans`: (K, N, n_task) the best feasible iterate of each start; `values`: (K,) theirs.
    - `history`: (steps + 1, K) the criterion value of every start at every step (NaN where a
      step was not feasible).
    - `best_start`: which start gave ``tasks``.
    - `indices`: the :class:`jaxcal.design.PlanIndices` of ``tasks``; `start_indices`: (K,)
      those of the starting plans.
    - `exchange`: whether start 0 is the exchange plan (static).
    """

    criterion: str = eqx.field(static=True)
    tasks: jax.Array
    actuators: jax.Array
    value: jax.Array
    start_tasks: jax.Array
    start_values: jax.Array
    plans: jax.Array
    values: jax.Array
    history: jax.Array
    best_start: jax.Array
    indices: PlanIndices
    start_indices: PlanIndices
    exchange: bool = eqx.field(static=True)

    @property
    def higher_is_better(self) -> bool:
        return CRITERIA[self.criterion].higher_is_better

    @property
    def random_values(self):
        """(K - 1 or K,) the criterion values of the random starting plans."""
        return self.start_values[1:] if self.exchange else self.start_values

    @property
    def exchange_value(self):
        """The criterion value of the exchange plan (start 0), or None without one."""
        return self.start_values[0] if self.exchange else None

    @property
    def random_best(self):
        """The best criterion value among the random starting plans."""
        xp = array_namespace(self.random_values)  # concrete: on the host
        return xp.max(self.random_values) if self.higher_is_better else xp.min(self.random_values)

    @property
    def random_median(self):
        """The median criterion value of the random starting plans: a typical random plan."""
        xp = array_namespace(self.random_values)
        return xp.median(self.random_values)


@program
def _optimise(problem, criterion, start_fractions, steps, learning_rate, fixed):
    schedule = optax.cosine_decay_schedule(learning_rate, max(steps, 1), FINAL_LEARNING_RATE_FRACTION)
    optimiser = optax.adam(schedule)
    value_and_grad = jax.vmap(jax.value_and_grad(lambda f: _loss_and_feasible(problem, criterion, f), has_aux=True))

    # One gradient evaluation in the whole program, inside the scan: its steps + 1 passes
    # evaluate the start (pass 0), each iterate, and the last iterate (pass ``steps``, whose
    # update is not taken). The indices of the results are computed outside, from the rows of
    # the one program that built the problem, not by a second Jacobian inside this one.
    def step(carry, index):
        fractions, state, best_fractions, best_loss = carry
        (loss, ok), grad = value_and_grad(fractions)
        usable = jnp.isfinite(loss) & jnp.all(jnp.isfinite(grad), axis=(-2, -1))
        grad = jnp.where(usable[:, None, None], grad, 0.0)
        grad = grad.at[:, :fixed].set(0.0)  # the included poses stay where they are
        updates, moved_state = optimiser.update(grad, state, fractions)
        last = index == steps
        projected = jnp.clip(optax.apply_updates(fractions, updates), 0.0, 1.0).at[:, :fixed].set(fractions[:, :fixed])
        moved = jnp.where(last, fractions, projected)
        state = jax.tree_util.tree_map(lambda new, old: jnp.where(last, old, new), moved_state, state)
        # The start and the last iterate count where their loss is finite; the iterates
        # between, where their gradient is too (a step is taken from them).
        counts = jnp.where((index == 0) | last, jnp.isfinite(loss), usable)
        better = ok & counts & (loss < best_loss)
        best_fractions = jnp.where(better[:, None, None], fractions, best_fractions)
        best_loss = jnp.where(better, loss, best_loss)
        return (moved, state, best_fractions, best_loss), jnp.where(ok & counts, loss, jnp.nan)

    init = (start_fractions, optimiser.init(start_fractions), start_fractions,
            jnp.full(start_fractions.shape[0], jnp.inf))
    (_, _, best_fractions, _), losses = jax.lax.scan(step, init, jnp.arange(steps + 1))
    return _tasks(problem.manipulator, best_fractions), losses


def _history_values(criterion, losses):
    """Criterion values from losses (the inverse of :attr:`Criterion.loss`)."""
    if criterion == "d":
        return -losses
    return np.exp(-losses) if CRITERIA[criterion].higher_is_better else np.exp(losses)


def _check_count(name, value, least, most=None):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < least:
        raise JaxcalInputError(f"{name} must be a whole number >= {least}, got {value!r}")
    if most is not None and value > most:
        raise JaxcalInputError(f"{name} must be at most {most} (each step runs the gradient program: milliseconds "
                               f"to a second per step), got {value!r}")
    return int(value)


def optimise_plan(
    problem: DesignProblem,
    n_poses: int,
    criterion: str = "d",
    steps: int = 200,
    starts: int = 8,
    key=None,
    learning_rate: float = LEARNING_RATE,
    start_tasks=None,
    exchange: bool = True,
    candidates=None,
    *,
    include=None,
    stroke_margin: float = 0.0,
    min_separation: float = 0.0,
    visible=None,
) -> PlanOptimisation:
    """Optimise a plan of ``n_poses`` poses for ``criterion`` (see the module docstring).

    **Arguments:**

    - `problem`: a :class:`jaxcal.design.DesignProblem`.
    - `n_poses`: N; at least ``problem.minimum_poses``.
    - `criterion`: a name of :data:`jaxcal.design.CRITERIA` (``"d"``).
    - `steps`: projected Adam steps (200); 0 builds no gradient program and returns the best
      start.
    - `starts`: random starting plans (8); `key`: the ``jax.random`` key they are drawn with
      (required where ``starts > 0`` and ``start_tasks`` is not given).
    - `learning_rate`: Adam's initial step size, a fraction of the output range (0.02),
      decayed by a cosine.
    - `start_tasks`: (K, N, n_task) starting plans instead of the exchange and random ones.
    - `exchange`: start from the greedy + exchange plan over `candidates` too (default).
    - `candidates`: (C, n_task) the exchange plan's candidate poses
      (:func:`jaxcal.design.default_candidates`).
    - `include`: (F, n_task) poses every plan contains (the first F of each start), never
      moved; `stroke_margin`, `min_separation`, `visible`: the exchange plan's constraints (see
      :func:`jaxcal.design.exchange_plan`), which the gradient steps cannot keep: with them,
      ``steps`` must be 0 (the exchange plan is the result, random plans only its comparison).

    Raises :class:`jaxcal.JaxcalInputError` for bad arguments and :class:`jaxcal.JaxcalError`
    when a starting plan is not feasible.
    """
    check_criterion(criterion)
    n_poses = check_plan_size(problem, n_poses)
    steps = _check_count("steps", steps, 0, MAX_STEPS)
    n_task = len(problem.manipulator.task_components)
    if not (isinstance(learning_rate, (int, float)) and not isinstance(learning_rate, bool) and learning_rate > 0):
        raise JaxcalInputError(f"learning_rate must be a positive number, got {learning_rate!r}")
    constrained = (stroke_margin != 0.0) or (min_separation != 0.0) or (visible is not None)
    if constrained and steps:
        raise JaxcalInputError(
            "stroke_margin, min_separation and visible constrain the exchange plan, which the gradient steps "
            "cannot keep: give steps=0 with them"
        )
    # The rows of every starting plan (the exchange plan's and the random ones) at once, and
    # with steps the gradient program's (XLA's analysis: 62 kB per pose and plan on the 3-PRS,
    # 6-DOF, 33 parameters, 2.2 times its rows' estimate).
    if start_tasks is None:
        plans = (1 if exchange else 0) + _check_count("starts", starts, 0 if exchange else 1)
    else:
        plans = int(np.shape(start_tasks)[0]) if np.ndim(start_tasks) == 3 else 1
    rows = plans * jacobian_bytes(problem.manipulator, n_poses, problem.measurement.dof, len(problem.identified))
    check_memory(rows * (GRADIENT_MEMORY_FACTOR if steps else 1),
                 f"{plans} plans of {n_poses} poses of {problem.manipulator.name}"
                 + (" and their gradient" if steps else ""),
                 "lower n_poses (--poses) or starts (--starts)" + (" or steps (--steps 0)" if steps else ""))
    include = np.zeros((0, n_task)) if include is None else np.asarray(include, dtype=np.float64).reshape(-1, n_task)
    fixed = include.shape[0]
    if start_tasks is None:
        starts = _check_count("starts", starts, 0 if exchange else 1)
        plans = []
        if exchange:
            chosen = exchange_plan(problem, n_poses, criterion, candidates, include=include,
                                   stroke_margin=stroke_margin, min_separation=min_separation, visible=visible)
            plans.append(np.asarray(chosen.tasks)[None])
        if starts:
            if key is None:
                raise JaxcalInputError("optimise_plan draws random starting plans: pass key=jax.random.PRNGKey(...)")
            plans.append(np.asarray(random_plans(problem.manipulator, key, starts, n_poses)))
        start_tasks = np.concatenate(plans)
    else:
        exchange = False
        start_tasks = np.array(start_tasks, dtype=np.float64)
        if start_tasks.ndim != 3 or start_tasks.shape[1:] != (n_poses, n_task):
            raise JaxcalInputError(
                f"start_tasks must have shape (K, {n_poses}, {n_task}), got {tuple(start_tasks.shape)}")
    if fixed > n_poses:
        raise JaxcalInputError(f"{fixed} poses to include do not fit in a plan of {n_poses}")
    start_tasks[:, :fixed] = include  # a random start contains them too (the exchange plan already does)
    start_rows = pose_rows(problem, start_tasks)
    if not bool(np.all(start_rows.reached)):
        raise JaxcalError(
            f"some starting plan of {problem.manipulator.name} has a pose outside the stroke or the working mode: "
            "its output range is not entirely reachable"
        )
    start_indices = jax.device_get(indices_of_rows(problem, start_rows.blocks))
    pick = CRITERIA[criterion].pick
    if steps == 0:
        plans, rows, indices = start_tasks, start_rows, start_indices
        history = pick(start_indices)[None]
    else:
        lower, upper = (np.asarray(bound) for bound in problem.manipulator.output_range_bounds)
        fractions = np.clip((start_tasks - lower) / (upper - lower), 0.0, 1.0)  # on the host: no glue programs
        plans, losses = jax.device_get(_optimise(
            problem, criterion, device_array(fractions, jnp.float64), steps, device_array(learning_rate, jnp.float64),
            fixed))
        plans = np.array(plans)
        plans[:, :fixed] = include  # exactly as given, not through their fractions of the range
        rows = pose_rows(problem, plans)
        if not bool(np.all(rows.reached)):
            raise JaxcalError(f"an optimised plan of {problem.manipulator.name} has a pose the nominal inverse "
                              "kinematics does not reach inside the stroke")
        indices = jax.device_get(indices_of_rows(problem, rows.blocks))
        history = _history_values(criterion, losses)
    values = pick(indices)
    best = int(np.argmax(values) if CRITERIA[criterion].higher_is_better else np.argmin(values))
    return PlanOptimisation(
        criterion, plans[best], rows.actuators[best], values[best], start_tasks, pick(start_indices), plans, values,
        history, best, jax.tree_util.tree_map(lambda a: a[best], indices), start_indices, exchange,
    )
