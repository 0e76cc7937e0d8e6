"""The discrete baseline: a plan chosen from a grid of candidate poses, greedily and by exchange.

As in the calibration literature's pose selection (DETMAX-style exchange, Mitchell 1974; the
D-optimal selection from a candidate set of FIGAROH), the plan is a subset of a fixed set of
candidate poses (by default the grid of the output range the problem's targets are on). With
the design Jacobian block ``B_c`` (dof, n) of each candidate, a plan's information matrix is
``M = sum_c B_c^T B_c = J^T J`` and every index follows from its eigen-decomposition
(``s_i^2`` are its eigenvalues):

1. greedy construction: N times, add the candidate that maximises ``log det(M + eps I)``
   (``eps``: 1e-9 of the mean diagonal of one candidate's information, so that the first
   picks, before ``M`` has full rank, are defined); D-optimality for the build-up whatever the
   criterion, because the other indices are all zero until ``M`` has full rank;
2. exchange: for each pose of the plan in turn, the candidate (not in the plan) that most
   improves the criterion when it replaces that pose takes its place; passes over the plan
   repeat until one changes nothing (or ``max_passes``).

A candidate enters a plan at most once. Each pass is one compiled loop.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._errors import JaxcalInputError
from .._kinematics import check_batch_shape
from ._design_problem import DesignProblem, plan_jacobian
from ._indices import CRITERIA, check_criterion, plan_indices, spectral_indices
from ._plans import check_plan_size


class PlanSelection(eqx.Module):
    """Result of :func:`exchange_plan`.

    **Fields:** `criterion` (static); `tasks` (N, n_task) the selected plan; `value` its
    criterion value; `greedy_value` the value of the greedy plan before the exchanges;
    `indices` (N,) of the selected candidates; `passes` exchange passes run; `swaps` exchanges
    made.
    """

    criterion: str = eqx.field(static=True)
    tasks: jax.Array
    value: jax.Array
    greedy_value: jax.Array
    indices: jax.Array
    passes: jax.Array
    swaps: jax.Array


def _indices_of_information(problem, information, n_rows):
    eigenvalues, vectors = jnp.linalg.eigh(information)
    s = jnp.sqrt(jnp.maximum(eigenvalues[::-1], 0.0))
    return spectral_indices(problem, s, vectors[:, ::-1].T, n_rows)


@eqx.filter_jit
def _select(problem, criterion, blocks, n_poses, max_passes):
    count = blocks.shape[0]
    information = jnp.einsum("cri,crj->cij", blocks, blocks)
    n = information.shape[-1]
    eps = 1e-9 * jnp.mean(jnp.trace(information, axis1=1, axis2=2)) / n
    n_rows = n_poses * problem.measurement.dof
    loss = CRITERIA[criterion].loss

    def add(k, carry):
        total, chosen, taken = carry
        _, logdet = jnp.linalg.slogdet(total + information + eps * jnp.eye(n))
        best = jnp.argmax(jnp.where(taken, -jnp.inf, logdet))
        return total + information[best], chosen.at[k].set(best), taken.at[best].set(True)

    start = (jnp.zeros((n, n)), jnp.zeros(n_poses, jnp.asarray(0).dtype), jnp.zeros(count, bool))
    total, chosen, taken = jax.lax.fori_loop(0, n_poses, add, start)
    scores = jax.vmap(lambda m: loss(_indices_of_information(problem, m, n_rows)))

    def exchange(i, carry):
        total, chosen, taken, current, swaps = carry
        without = total - information[chosen[i]]
        candidate = scores(without[None] + information)
        candidate = jnp.where(taken, jnp.inf, candidate)
        best = jnp.argmin(candidate)
        improves = candidate[best] < current - 1e-12 * jnp.abs(current)
        new = jnp.where(improves, best, chosen[i])
        taken = taken.at[chosen[i]].set(~improves).at[new].set(True)
        return (without + information[new], chosen.at[i].set(new), taken,
                jnp.where(improves, candidate[best], current), swaps + improves)

    def one_pass(carry):
        total, chosen, taken, current, swaps, passes, _ = carry
        before = swaps
        total, chosen, taken, current, swaps = jax.lax.fori_loop(
            0, n_poses, exchange, (total, chosen, taken, current, swaps))
        return total, chosen, taken, current, swaps, passes + 1, swaps > before

    greedy = chosen
    init = (total, chosen, taken, loss(_indices_of_information(problem, total, n_rows)), jnp.asarray(0),
            jnp.asarray(0), jnp.asarray(True))
    _, chosen, _, _, swaps, passes, _ = jax.lax.while_loop(
        lambda c: c[6] & (c[5] < max_passes), one_pass, init)
    return chosen, greedy, swaps, passes


def exchange_plan(
    problem: DesignProblem, n_poses: int, criterion: str = "d", candidates=None, max_passes: int = 20
) -> PlanSelection:
    """A plan of ``n_poses`` poses chosen from ``candidates`` (C, n_task) for ``criterion`` by
    greedy construction and exchange (see the module docstring); the candidates are the
    problem's targets by default."""
    check_criterion(criterion)
    n_poses = check_plan_size(problem, n_poses)
    manipulator = problem.manipulator
    candidates = problem.targets if candidates is None else candidates
    candidates = check_batch_shape(candidates, len(manipulator.task_components), "candidates", manipulator)
    if candidates.ndim != 2 or candidates.shape[0] < n_poses:
        raise JaxcalInputError(f"need a batch of at least {n_poses} candidate poses, got shape {tuple(candidates.shape)}")
    if isinstance(max_passes, bool) or not isinstance(max_passes, (int, np.integer)) or max_passes < 0:
        raise JaxcalInputError(f"max_passes must be a whole number >= 0, got {max_passes!r}")
    dof = problem.measurement.dof
    blocks = plan_jacobian(problem, candidates).reshape(candidates.shape[0], dof, problem.n_identified)
    if not bool(jnp.all(jnp.isfinite(blocks))):
        raise JaxcalInputError("the kinematics fail at some candidate pose")
    chosen, greedy, swaps, passes = _select(problem, criterion, blocks, n_poses, jnp.asarray(max_passes))
    pick = CRITERIA[criterion].pick
    tasks = candidates[chosen]
    return PlanSelection(criterion, tasks, pick(plan_indices(problem, tasks)),
                         pick(plan_indices(problem, candidates[greedy])), chosen, passes, swaps)
