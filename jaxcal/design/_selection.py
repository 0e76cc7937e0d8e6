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

Where the criterion is D-optimality (and in the greedy build-up) the candidates are ranked by
the matrix determinant lemma, ``log det(W + B_c^T B_c) = log det W + log det(I + B_c W^-1
B_c^T)`` (``W``: the plan's information without the pose being exchanged, plus ``eps I``): a
Cholesky factor of ``W`` and a dof x dof determinant per candidate, not an n x n
eigen-decomposition (the hexapod's 729 candidates and 42 parameters: seconds, not tens of
seconds); the predicted error ranks them by the Woodbury identity likewise (a dof x dof
system per candidate for every target); the other criteria evaluate every candidate's
spectrum.

A candidate enters a plan at most once. Each pass is one compiled loop.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._core.errors import JaxcalInputError
from .._core.sizes import check_memory
from .._kinematics.kinematics import check_batch_shape, task_grid
from ._design_problem import DesignProblem, check_plan_size, pose_rows
from ._indices import CRITERIA, PlanIndices, check_criterion, indices_of_rows, spectral_indices
from .._core.programs import program


class PlanSelection(eqx.Module):
    """Result of :func:`exchange_plan`.

    **Fields:** `criterion` (static); `tasks` (N, n_task) the selected plan (the included
    poses first); `value` its criterion value; `greedy_value` the value of the greedy plan
    before the exchanges; `indices` (N,) of the selected poses among the included poses and
    the candidates, in that order; `passes` exchange passes run; `swaps` exchanges
    made; `actuators` (N, n_act) the nominal inverse kinematics' commands of the plan (m or
    rad); `plan_indices` its :class:`jaxcal.design.PlanIndices`.
    """

    criterion: str = eqx.field(static=True)
    tasks: jax.Array
    value: jax.Array
    greedy_value: jax.Array
    indices: jax.Array
    passes: jax.Array
    swaps: jax.Array
    actuators: jax.Array
    plan_indices: PlanIndices


def _indices_of_information(problem, information, n_rows):
    eigenvalues, vectors = jnp.linalg.eigh(information)
    s = jnp.sqrt(jnp.maximum(eigenvalues[::-1], 0.0))
    return spectral_indices(problem, s, vectors[:, ::-1].T, n_rows)


@program
def _select(problem, criterion, blocks, n_poses, fixed, excluded, near, max_passes):
    # Candidates 0 .. fixed - 1 are the poses the plan must include: placed first, never
    # exchanged. ``excluded`` (C,) are never placed; ``near`` (C, C) marks the pairs closer than
    # the minimum separation: a candidate is placed only where no pose of the plan is near it.
    count = blocks.shape[0]
    information = jnp.einsum("cri,crj->cij", blocks, blocks)
    n = information.shape[-1]
    eps = 1e-9 * jnp.mean(jnp.trace(information, axis1=1, axis2=2)) / n
    n_rows = n_poses * problem.measurement.dof
    loss = CRITERIA[criterion].loss
    closeness_of = near.astype(jnp.int32)

    def log_det_gains(base):
        # log det(base + eps I + B_c^T B_c) - log det(base + eps I) of every candidate c, by
        # the matrix determinant lemma: log det(I + B_c (base + eps I)^-1 B_c^T), a dof x dof
        # determinant per candidate instead of an n x n one.
        factor = jnp.linalg.cholesky(base + eps * jnp.eye(n))
        dof = blocks.shape[1]
        solved = jax.scipy.linalg.solve_triangular(factor, blocks.reshape(-1, n).T, lower=True)
        solved = solved.reshape(n, count, dof)
        return jnp.linalg.slogdet(jnp.eye(dof) + jnp.einsum("ncd,nce->cde", solved, solved))[1]

    def place(carry, k, best):
        total, chosen, taken, closeness = carry
        return (total + information[best], chosen.at[k].set(best), taken.at[best].set(True),
                closeness + closeness_of[best])

    def add(k, carry):
        total, chosen, taken, closeness, complete = carry
        blocked = taken | excluded | (closeness > 0)
        placed = (total, chosen, taken, closeness)
        best = jnp.where(k < fixed, k, jnp.argmax(jnp.where(blocked, -jnp.inf, log_det_gains(total))))
        return (*place(placed, k, best), complete & ((k < fixed) | ~blocked[best]))

    start = (jnp.zeros((n, n)), jnp.zeros(n_poses, jnp.asarray(0).dtype), jnp.zeros(count, bool),
             jnp.zeros(count, jnp.int32), jnp.asarray(True))
    total, chosen, taken, closeness, complete = jax.lax.fori_loop(0, n_poses, add, start)

    def plan_loss(m):
        return loss(_indices_of_information(problem, m, n_rows))

    if criterion == "d":
        # The candidate that most increases log det, found by the lemma; its exact loss
        # checked below like any other criterion's.
        def best_replacement(without, blocked):
            best = jnp.argmax(jnp.where(blocked, -jnp.inf, log_det_gains(without)))
            return best, jnp.where(blocked[best], jnp.inf, plan_loss(without + information[best]))
    elif criterion == "error":
        # The max over the targets of the position error's RMS after each candidate joins,
        # by the Woodbury identity: (W + B_c^T B_c)^-1 = W^-1 - W^-1 B_c^T S_c^-1 B_c W^-1,
        # S_c = I + B_c W^-1 B_c^T, so each target's power drops by a dof x dof form; no
        # n x n decomposition per candidate.
        position = (problem.target_jacobian / problem.column_scale)[:, :3]  # (M, 3, n)
        targets, dof = position.shape[0], blocks.shape[1]

        def best_replacement(without, blocked):
            factor = jnp.linalg.cholesky(without + eps * jnp.eye(n))
            x = jax.scipy.linalg.solve_triangular(factor, position.reshape(-1, n).T, lower=True)  # (n, 3M)
            y = jax.scipy.linalg.solve_triangular(factor, blocks.reshape(-1, n).T, lower=True)  # (n, C dof)
            base = jnp.sum(x**2, axis=0).reshape(targets, 3).sum(axis=1)  # (M,)
            z = (x.T @ y).reshape(targets * 3, count, dof).transpose(1, 0, 2)  # (C, 3M, dof)
            y = y.reshape(n, count, dof)
            small = jnp.eye(dof) + jnp.einsum("ncd,nce->cde", y, y)  # S_c (C, dof, dof)
            root = jnp.linalg.cholesky(small)
            q = jax.vmap(lambda r, zc: jax.scipy.linalg.solve_triangular(r, zc.T, lower=True))(root, z)  # (C, dof, 3M)
            drop = jnp.sum(q**2, axis=1).reshape(count, targets, 3).sum(axis=-1)  # (C, M)
            worst = jnp.max(base[None] - drop, axis=1)
            best = jnp.argmin(jnp.where(blocked, jnp.inf, worst))
            return best, jnp.where(blocked[best], jnp.inf, plan_loss(without + information[best]))
    else:
        scores = jax.vmap(lambda m: plan_loss(m))

        def best_replacement(without, blocked):
            candidate = jnp.where(blocked, jnp.inf, scores(without[None] + information))
            best = jnp.argmin(candidate)
            return best, candidate[best]

    def exchange(i, carry):
        total, chosen, taken, closeness, current, swaps = carry
        old = chosen[i]
        without = total - information[old]
        blocked = taken | excluded | (closeness - closeness_of[old] > 0)
        best, value = best_replacement(without, blocked)
        improves = (i >= fixed) & (value < current - 1e-12 * jnp.abs(current))
        new = jnp.where(improves, best, old)
        taken = taken.at[old].set(~improves).at[new].set(True)
        return (without + information[new], chosen.at[i].set(new), taken,
                closeness - closeness_of[old] + closeness_of[new], jnp.where(improves, value, current),
                swaps + improves)

    def one_pass(carry):
        total, chosen, taken, closeness, current, swaps, passes, _ = carry
        before = swaps
        total, chosen, taken, closeness, current, swaps = jax.lax.fori_loop(
            0, n_poses, exchange, (total, chosen, taken, closeness, current, swaps))
        return total, chosen, taken, closeness, current, swaps, passes + 1, swaps > before

    greedy = chosen
    init = (total, chosen, taken, closeness, plan_loss(total), jnp.asarray(0), jnp.asarray(0), complete)
    _, chosen, _, _, _, swaps, passes, _ = jax.lax.while_loop(
        lambda c: c[7] & (c[6] < max_passes), one_pass, init)
    return chosen, greedy, swaps, passes, complete


#: Bytes per candidate pair of an exchange plan: the (C, C) closeness matrix, a bool on the host
#: and an int32 in the selection program.
_BYTES_PER_PAIR = 5
_NEAR_ROWS = 1024


def _near_pairs(fractions, min_separation):
    """(C, C) bool: candidate pairs closer than ``min_separation`` in every task coordinate
    (fractions of the output range), not a candidate with itself; built in row blocks, after
    checking the matrix fits."""
    count = fractions.shape[0]
    check_memory(_BYTES_PER_PAIR * float(count) ** 2, f"an exchange plan over {count} candidate poses",
                 "fewer candidates (a coarser target grid, --points-per-axis, or candidates=)")
    near = np.empty((count, count), bool)
    for start in range(0, count, _NEAR_ROWS):
        block = fractions[start:start + _NEAR_ROWS]
        near[start:start + _NEAR_ROWS] = np.max(np.abs(block[:, None] - fractions[None]), axis=-1) < min_separation
    np.fill_diagonal(near, False)
    return near


def default_candidates(problem: DesignProblem, n_poses: int):
    """The candidate poses of an exchange plan of ``n_poses`` poses: the problem's targets, or,
    where they are fewer than ``2 * n_poses``, the coarsest grid of the output range with at
    least that many points (``k`` points per task axis)."""
    if problem.targets.shape[0] >= 2 * n_poses:
        return problem.targets
    n_task = len(problem.manipulator.task_components)
    per_axis = 2
    while per_axis**n_task < 2 * n_poses:
        per_axis += 1
    return task_grid(problem.manipulator, per_axis)


def _visible(visible, poses, count):
    try:
        seen = visible(np.array(poses))
    except Exception as error:  # the user's function: its failure named as theirs
        raise JaxcalInputError(f"the visibility function {getattr(visible, '__name__', visible)!r} raised "
                               f"{type(error).__name__}: {error}") from error
    seen = np.asarray(seen)
    if seen.shape != (count,) or seen.dtype != bool:
        raise JaxcalInputError(f"the visibility function must return a boolean array of shape ({count},) for poses "
                               f"of shape ({count}, 6), got {seen.dtype} {seen.shape}")
    return seen


def admissible(manipulator, actuators, poses, stroke_margin: float = 0.0, visible=None):
    """(P,) which poses, with nominal commands ``actuators`` (P, n_act) and platform poses
    ``poses`` (P, 6), keep the stroke margin (m or rad) and are ``visible`` (a function of the
    platform poses, or None)."""
    lower, upper = (np.asarray(b) for b in manipulator.stroke_bounds)
    inside = ~np.any((actuators < lower + stroke_margin) | (actuators > upper - stroke_margin), axis=-1)
    if visible is not None:
        inside &= _visible(visible, poses, len(inside))
    return inside


def exchange_plan(
    problem: DesignProblem,
    n_poses: int,
    criterion: str = "d",
    candidates=None,
    max_passes: int = 20,
    *,
    include=None,
    stroke_margin: float = 0.0,
    min_separation: float = 0.0,
    visible=None,
) -> PlanSelection:
    """A plan of ``n_poses`` poses chosen from ``candidates`` (C, n_task) for ``criterion`` by
    greedy construction and exchange (see the module docstring), under a real campaign's
    constraints.

    **Arguments:**

    - `candidates`: (C, n_task) candidate poses (m, rad); :func:`default_candidates` by default.
    - `max_passes`: exchange passes at most (20).
    - `include`: (F, n_task) poses the plan must contain (home, fixtures), counted in
      ``n_poses``; they must be reached, and are never exchanged.
    - `stroke_margin`: candidates whose nominal commands come closer than this to a limit of
      the stroke (m, or rad for a rotary actuator) are not used (0).
    - `min_separation`: every two poses of the plan differ, in some task coordinate, by at
      least this fraction of its output range (0; 0.1: a tenth of the range).
    - `visible`: a function of the nominal machine's platform poses (C, 6: x, y, z in m,
      alpha, beta, gamma in rad) returning (C,) booleans, whether the instrument sees (reaches)
      each; candidates it refuses are not used. For instance a laser tracker's line of sight
      and the reflector's maximum incidence angle.

    Raises :class:`jaxcal.JaxcalInputError` for bad arguments, an included pose that is not
    reached, and constraints that leave fewer admissible poses than the plan needs.
    """
    check_criterion(criterion)
    n_poses = check_plan_size(problem, n_poses)
    manipulator = problem.manipulator
    n_task = len(manipulator.task_components)
    candidates = default_candidates(problem, n_poses) if candidates is None else candidates
    candidates = np.asarray(check_batch_shape(candidates, n_task, "candidates", manipulator))
    include = np.zeros((0, n_task)) if include is None else np.asarray(
        check_batch_shape(include, n_task, "include", manipulator)).reshape(-1, n_task)
    fixed = include.shape[0]
    if candidates.ndim != 2 or candidates.shape[0] + fixed < n_poses:
        raise JaxcalInputError(f"need a batch of at least {n_poses - fixed} candidate poses, "
                               f"got shape {tuple(candidates.shape)}")
    if fixed > n_poses:
        raise JaxcalInputError(f"{fixed} poses to include do not fit in a plan of {n_poses}")
    if isinstance(max_passes, bool) or not isinstance(max_passes, (int, np.integer)) or max_passes < 0:
        raise JaxcalInputError(f"max_passes must be a whole number >= 0, got {max_passes!r}")
    for name, value, high in (("stroke_margin", stroke_margin, np.inf), ("min_separation", min_separation, 1.0)):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)) or not 0 <= value <= high:
            raise JaxcalInputError(f"{name} must be a number in [0, {high}], got {value!r}")
    tasks = np.concatenate([include, candidates])
    rows = pose_rows(problem, tasks)
    usable = rows.reached & np.all(np.isfinite(rows.blocks), axis=(-2, -1))
    if not np.all(usable[:fixed]):
        bad = int(np.flatnonzero(~usable[:fixed])[0])
        raise JaxcalInputError(f"included pose {bad} ({include[bad].tolist()}) is not reached by the nominal "
                               f"{manipulator.name} (inverse kinematics outside the stroke or the working mode)")
    if not np.all(usable[fixed:]):
        bad = np.flatnonzero(~usable[fixed:])
        raise JaxcalInputError(
            f"{len(bad)} of the {len(candidates)} candidate poses are not reached by the nominal {manipulator.name} "
            f"(inverse kinematics outside the stroke or the working mode, or forward kinematics not converged), "
            f"first row {int(bad[0])}: {candidates[bad[0]].tolist()}"
        )
    excluded = np.zeros(len(tasks), bool)
    excluded[fixed:] = ~admissible(manipulator, rows.actuators[fixed:], rows.poses[fixed:], stroke_margin, visible)
    low, high = (np.asarray(b) for b in manipulator.output_range_bounds)
    fractions = (tasks - low) / (high - low)
    near = _near_pairs(fractions, min_separation)
    excluded[fixed:] |= np.any(near[:fixed, fixed:], axis=0)  # too close to an included pose
    if np.count_nonzero(~excluded[fixed:]) < n_poses - fixed:
        raise JaxcalInputError(
            f"the constraints leave {np.count_nonzero(~excluded[fixed:])} of the {len(candidates)} candidate poses, "
            f"fewer than the {n_poses - fixed} the plan needs: relax the stroke margin or the visibility, or give "
            "more candidates"
        )
    chosen, greedy, swaps, passes, complete = jax.device_get(_select(
        problem, criterion, rows.blocks, n_poses, fixed, excluded, near, np.asarray(max_passes)))
    if not complete:
        raise JaxcalInputError(
            f"no plan of {n_poses} poses {min_separation:g} of the output range apart fits among the admissible "
            "candidates: lower min_separation or the number of poses"
        )
    indices = jax.device_get(indices_of_rows(problem, rows.blocks[np.stack([chosen, greedy])]))
    values = CRITERIA[criterion].pick(indices)
    return PlanSelection(criterion, tasks[chosen], values[0], values[1], chosen, passes, swaps,
                         rows.actuators[chosen], jax.tree_util.tree_map(lambda a: a[0], indices))
