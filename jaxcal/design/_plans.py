"""Measurement plans optimised by gradient in continuous task space, with optax.

A plan of N poses is parameterised by unconstrained variables ``u`` (N, n_task) through a
sigmoid onto the output range,

    tasks = lower + (upper - lower) * sigmoid(u),

so that every iterate lies inside it, whatever the step. The stroke and the working mode are
not boxes in task space; they are handled by a penalty and a check:

- the loss adds ``STROKE_PENALTY * sum(violation^2)``, the squared distance (m) of each
  actuator command outside the stroke (zero inside), and a step whose loss is not finite (a
  pose the kinematics do not reach) is not taken;
- every iterate is checked (inverse kinematics converged inside the stroke, in the working
  mode, and forward kinematics converged from those commands): the best *feasible* iterate of
  each start is what it returns. The random starts are checked too, and an output range with
  unreachable poses is refused before anything runs, so no plan returned is infeasible. (On
  the built-in models the whole output range lies inside the stroke and the working mode, so
  the penalty stays zero and the check only confirms it.)

The method: Adam (Kingma & Ba 2015; ``optax.adam``) with a cosine-decaying step size, on the
loss of :class:`jaxcal.design.Criterion` (the logarithm of the criterion), from K random plans
at once (``jax.vmap`` over the starts inside one ``lax.scan`` over the steps: one compiled
call). Why Adam and not a quasi-Newton method (``optax.lbfgs``): (i) Adam's per-coordinate
normalisation makes one step size (in logits) fit every criterion and every model, where the
raw gradients differ by orders of magnitude; (ii) the observability indices O2-O4 are built on
the extreme singular values, which are not differentiable where two of them cross, and the
predicted error on a maximum over the targets: a line search and curvature pairs break down on
such kinks, Adam's averaged steps do not; (iii) a fixed number of steps vmaps over the starts
without the while loops of a line search, which under ``vmap`` all run as long as the slowest.
The cosine decay settles the iterate at the end. Each start keeps the best feasible iterate it
met, so a step that made things worse costs nothing.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from .._arrays import array_namespace, device_array
from .._errors import JaxcalError, JaxcalInputError
from .._kinematics import inverse_kinematics, sample_tasks
from ._design_problem import DesignProblem
from ._indices import CRITERIA, PlanIndices, check_criterion, plan_indices

#: Weight of the squared stroke violation (m^2) in the loss.
STROKE_PENALTY = 1e6
#: Default step size of Adam (in the logits ``u``) at the start of the cosine decay.
LEARNING_RATE = 0.1
#: The step size decays to this fraction of its start.
FINAL_LEARNING_RATE_FRACTION = 0.02


def tasks_from_logits(manipulator, logits):
    """The plan (..., N, n_task) of the unconstrained variables ``logits``: a sigmoid onto the
    output range."""
    lower, upper = manipulator.output_range_bounds
    return lower + (upper - lower) * jax.nn.sigmoid(logits)


@eqx.filter_jit
def logits_from_tasks(manipulator, tasks):
    """The inverse of :func:`tasks_from_logits` (tasks strictly inside the output range; those
    on a limit are moved 1e-9 of the range inside)."""
    lower, upper = manipulator.output_range_bounds
    fraction = jnp.clip((jnp.asarray(tasks) - lower) / (upper - lower), 1e-9, 1.0 - 1e-9)
    return jnp.log(fraction) - jnp.log1p(-fraction)


def plan_feasibility(manipulator, params, tasks):
    """``(ok (N,), stroke_violation (N,))``: whether each pose of ``tasks`` (N, n_task) is
    reached (inverse kinematics of ``params`` converged inside the stroke, in the working mode),
    and the squared distance (m^2) of its actuator commands outside the stroke."""
    ik = inverse_kinematics(manipulator, params, tasks)
    lower, upper = manipulator.stroke_bounds
    outside = jnp.maximum(lower - ik.actuators, 0.0) + jnp.maximum(ik.actuators - upper, 0.0)
    return ik.converged & ik.within_stroke, jnp.sum(outside**2, axis=-1)


@eqx.filter_jit
def random_plans(manipulator, key, starts: int, n_poses: int):
    """``starts`` plans of ``n_poses`` poses drawn uniformly over the output range (what
    ``jaxcal simulate`` does), (starts, n_poses, n_task)."""
    return jax.vmap(lambda k: sample_tasks(manipulator, k, n_poses))(jax.random.split(key, starts))


def check_plan_size(problem: DesignProblem, n_poses) -> int:
    """``n_poses`` as an int, or a clear error when its rows cannot determine the identified
    parameters (the message names the minimum)."""
    if isinstance(n_poses, bool) or not isinstance(n_poses, (int, np.integer)):
        raise JaxcalInputError(f"the number of poses must be a whole number, got {n_poses!r}")
    minimum = problem.minimum_poses
    if n_poses < minimum:
        dof = problem.measurement.dof
        raise JaxcalInputError(
            f"a plan of {n_poses} poses gives {n_poses * dof} measured rows ({dof}-DOF), fewer than the "
            f"{problem.n_identified} identified parameters of {problem.manipulator.name}: at least "
            f"{minimum} poses are needed"
        )
    return int(n_poses)


def _loss_and_feasible(problem, criterion, logits):
    tasks = tasks_from_logits(problem.manipulator, logits)
    ok, violation = plan_feasibility(problem.manipulator, problem.params, tasks)
    loss = CRITERIA[criterion].loss(plan_indices(problem, tasks)) + STROKE_PENALTY * jnp.sum(violation)
    return loss, jnp.all(ok)


class PlanOptimisation(eqx.Module):
    """Result of :func:`optimise_plan` (K starts, N poses).

    **Fields:**

    - `criterion`: its name (static).
    - `tasks`: (N, n_task) the optimised plan: the best feasible plan over all starts and
      steps (m, rad).
    - `value`: its criterion value.
    - `start_tasks`: (K, N, n_task) the random starting plans.
    - `start_values`: (K,) their criterion values.
    - `plans`: (K, N, n_task) the best feasible iterate of each start; `values`: (K,) theirs.
    - `history`: (steps + 1, K) the criterion value of every start at every step (NaN where a
      step was not feasible).
    - `best_start`: which start gave ``tasks``.
    - `indices`: the :class:`jaxcal.design.PlanIndices` of ``tasks``; `start_indices`: (K,)
      those of the random starting plans (from the same compiled call: no second evaluation).
    """

    criterion: str = eqx.field(static=True)
    tasks: jax.Array
    value: jax.Array
    start_tasks: jax.Array
    start_values: jax.Array
    plans: jax.Array
    values: jax.Array
    history: jax.Array
    best_start: jax.Array
    indices: PlanIndices
    start_indices: PlanIndices

    @property
    def higher_is_better(self) -> bool:
        return CRITERIA[self.criterion].higher_is_better

    @property
    def random_best(self):
        """The best criterion value among the K random starting plans."""
        xp = array_namespace(self.start_values)  # concrete: on the host
        return xp.max(self.start_values) if self.higher_is_better else xp.min(self.start_values)

    @property
    def random_median(self):
        """The median criterion value of the K random starting plans: a typical random plan."""
        xp = array_namespace(self.start_values)
        return xp.median(self.start_values)


@eqx.filter_jit
def _optimise(problem, criterion, start_logits, steps, learning_rate):
    schedule = optax.cosine_decay_schedule(learning_rate, max(steps, 1), FINAL_LEARNING_RATE_FRACTION)
    optimiser = optax.adam(schedule)
    value_and_grad = jax.vmap(jax.value_and_grad(lambda u: _loss_and_feasible(problem, criterion, u), has_aux=True))

    # One gradient evaluation in the whole program, inside the scan: its steps + 1 passes
    # evaluate the start (pass 0), each iterate, and the last iterate (pass ``steps``, whose
    # update is not taken). Evaluated before and after the scan as well, as it once was, the
    # gradient through the identification Jacobian was compiled three times (the tracker's plan
    # took minutes to compile).
    def step(carry, index):
        logits, state, best_logits, best_loss = carry
        (loss, ok), grad = value_and_grad(logits)
        usable = jnp.isfinite(loss) & jnp.all(jnp.isfinite(grad), axis=(-2, -1))
        grad = jnp.where(usable[:, None, None], grad, 0.0)
        updates, moved_state = optimiser.update(grad, state, logits)
        last = index == steps
        moved = jnp.where(last, logits, optax.apply_updates(logits, updates))
        state = jax.tree_util.tree_map(lambda new, old: jnp.where(last, old, new), moved_state, state)
        # The start and the last iterate count where their loss is finite; the iterates
        # between, where their gradient is too (a step is taken from them).
        counts = jnp.where((index == 0) | last, jnp.isfinite(loss), usable)
        better = ok & counts & (loss < best_loss)
        best_logits = jnp.where(better[:, None, None], logits, best_logits)
        best_loss = jnp.where(better, loss, best_loss)
        return (moved, state, best_logits, best_loss), (jnp.where(ok & counts, loss, jnp.nan), ok)

    init = (start_logits, optimiser.init(start_logits), start_logits, jnp.full(start_logits.shape[0], jnp.inf))
    (_, _, best_logits, _), (losses, feasible) = jax.lax.scan(step, init, jnp.arange(steps + 1))
    plans = tasks_from_logits(problem.manipulator, best_logits)
    starts = tasks_from_logits(problem.manipulator, start_logits)
    indices = jax.vmap(lambda t: plan_indices(problem, t))(jnp.concatenate([plans, starts]))
    count = start_logits.shape[0]
    best, first = jax.tree_util.tree_map(lambda a: a[:count], indices), jax.tree_util.tree_map(lambda a: a[count:], indices)
    return plans, losses, feasible[0], best, first


def _history_values(criterion, losses):
    """Criterion values from losses (the inverse of :attr:`Criterion.loss`)."""
    if criterion == "d":
        return -losses
    return jnp.exp(-losses) if CRITERIA[criterion].higher_is_better else jnp.exp(losses)


def optimise_plan(
    problem: DesignProblem,
    n_poses: int,
    criterion: str = "d",
    steps: int = 200,
    starts: int = 8,
    key=None,
    learning_rate: float = LEARNING_RATE,
    start_tasks=None,
) -> PlanOptimisation:
    """Optimise a plan of ``n_poses`` poses for ``criterion`` (see the module docstring).

    **Arguments:**

    - `problem`: a :class:`jaxcal.design.DesignProblem`.
    - `n_poses`: N; at least ``problem.minimum_poses``.
    - `criterion`: a name of :data:`jaxcal.design.CRITERIA` (``"d"``).
    - `steps`: Adam steps (200); `starts`: K random starts (8), all in one compiled call.
    - `key`: a ``jax.random`` key for the random starts (``PRNGKey(0)``).
    - `learning_rate`: Adam's initial step size in the logits (0.1), decayed by a cosine.
    - `start_tasks`: (K, N, n_task) starting plans instead of random ones.

    Raises :class:`jaxcal.JaxcalInputError` for bad arguments and :class:`jaxcal.JaxcalError`
    when a starting plan is not feasible.
    """
    check_criterion(criterion)
    n_poses = check_plan_size(problem, n_poses)
    for name, value in (("steps", steps), ("starts", starts)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < (0 if name == "steps" else 1):
            raise JaxcalInputError(f"{name} must be a whole number >= {0 if name == 'steps' else 1}, got {value!r}")
    if not (isinstance(learning_rate, (int, float)) and learning_rate > 0):
        raise JaxcalInputError(f"learning_rate must be a positive number, got {learning_rate!r}")
    if start_tasks is None:
        start_tasks = random_plans(problem.manipulator, jax.random.PRNGKey(0) if key is None else key, starts, n_poses)
    start_tasks = device_array(start_tasks, jnp.float64)
    n_task = len(problem.manipulator.task_components)
    if start_tasks.ndim != 3 or start_tasks.shape[1:] != (n_poses, n_task):
        raise JaxcalInputError(f"start_tasks must have shape (K, {n_poses}, {n_task}), got {tuple(start_tasks.shape)}")
    logits = logits_from_tasks(problem.manipulator, start_tasks)
    # Read on the host: picking the best plan and its indices needs no compiled slices.
    plans, losses, start_ok, indices, start_indices = jax.device_get(_optimise(
        problem, criterion, logits, int(steps), device_array(learning_rate, jnp.float64)
    ))
    values, start_values = CRITERIA[criterion].pick(indices), CRITERIA[criterion].pick(start_indices)
    if not bool(np.all(start_ok)):
        raise JaxcalError(
            f"some random starting plan of {problem.manipulator.name} has a pose outside the stroke or the "
            "working mode: its output range is not entirely reachable"
        )
    higher = CRITERIA[criterion].higher_is_better
    best = int(np.argmax(values) if higher else np.argmin(values))
    return PlanOptimisation(
        criterion, plans[best], values[best], start_tasks, start_values, plans, values,
        _history_values(criterion, losses), best, jax.tree_util.tree_map(lambda a: a[best], indices), start_indices,
    )
