"""Indices of a measurement plan, on the singular values of its design Jacobian.

``J`` (m, n) is the weighted, column-scaled identification Jacobian of a plan of N poses
(m = N * dof rows, n identified parameters; :func:`jaxcal.design.plan_jacobian`), with
singular values ``s_1 >= ... >= s_n``. The observability indices of the calibration
literature (higher is better), and the two classical optimal-design criteria:

- O1 (Borm & Menq 1991): ``(s_1 s_2 ... s_n)^(1/n) / sqrt(m)``, the volume of the
  hyper-ellipsoid of the parameter sensitivities, per row (a D-optimality in disguise);
- O2 (Driels & Pathre 1990): ``s_n / s_1``, the inverse condition number;
- O3 (Nahvi, Hollerbach & Hayward 1994): ``s_n``, the minimum singular value (E-optimality);
- O4 (Nahvi & Hollerbach 1996): ``s_n^2 / s_1``, the noise amplification index;
- O5 (Sun & Hollerbach 2008): ``1 / (1/s_1 + ... + 1/s_n)``;
- D-optimality: ``log det(J^T J) = 2 sum log s_i`` (higher is better);
- A-optimality: ``trace((J^T J)^-1) = sum 1 / s_i^2``, the summed variance of the scaled
  parameter estimates (lower is better).

And the one a user cares about, :func:`predicted_error`: with rows weighted by ``1 / std`` the
noise on the weighted rows has unit variance, so the least-squares estimate of the scaled
parameters has covariance ``C = (J^T J)^-1 = V diag(1 / s^2) V^T``; propagated through the task
Jacobian ``G_t`` (6, n) of each target ``t`` (tool point position and tool axis, per scaled
parameter), the pose error the identified parameters leave at ``t`` has covariance
``G_t C G_t^T``. Its position block gives the root mean square of the position error vector,
``sqrt(trace)`` (m); its tool-axis block the root mean square of the tilt, the angle between
the achieved and the intended tool axis (rad, to first order). Means and maxima over the
targets summarise it.

Every function here is pure and differentiable (singular values by ``jnp.linalg.svd``, whose
derivative is defined where they are distinct and nonzero), so the indices can be
differentiated with respect to the plan's poses and to the geometry through the design
Jacobian (second derivatives through the implicit kinematics).
"""

from typing import Callable, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp

from .._core.errors import JaxcalInputError
from ._design_problem import DesignProblem, plan_jacobian
from .._core.programs import program


def observability_o1(singular_values, n_rows):
    """O1 = ``(s_1 ... s_n)^(1/n) / sqrt(m)`` (Borm & Menq, *Int. J. Robotics Research* 10(1),
    1991), ``n_rows`` = m. Higher is better."""
    return jnp.exp(jnp.mean(jnp.log(singular_values))) / jnp.sqrt(n_rows)


def observability_o2(singular_values):
    """O2 = ``s_n / s_1``, the inverse condition number (Driels & Pathre, *IEEE Trans. Robotics
    and Automation* 6(6), 1990, who minimise the condition number). Higher is better."""
    return jnp.min(singular_values) / jnp.max(singular_values)


def observability_o3(singular_values):
    """O3 = ``s_n``, the minimum singular value (Nahvi, Hollerbach & Hayward, *IEEE ICRA* 1994):
    E-optimality. Higher is better."""
    return jnp.min(singular_values)


def observability_o4(singular_values):
    """O4 = ``s_n^2 / s_1``, the noise amplification index (Nahvi & Hollerbach, *IEEE ICRA*
    1996). Higher is better."""
    return jnp.min(singular_values) ** 2 / jnp.max(singular_values)


def observability_o5(singular_values):
    """O5 = ``1 / (1/s_1 + ... + 1/s_n)`` (Sun & Hollerbach, *IEEE ICRA* 2008, as compared by
    Joubair & Bonev, *Mech. Mach. Theory* 70, 2013). Higher is better."""
    return 1.0 / jnp.sum(1.0 / singular_values)


def d_optimality(singular_values):
    """D-optimality ``log det(J^T J) = 2 sum log s_i`` (Kiefer 1959; the log of the inverse
    volume of the confidence ellipsoid of the estimate). Higher is better."""
    return 2.0 * jnp.sum(jnp.log(singular_values))


def a_optimality(singular_values):
    """A-optimality ``trace((J^T J)^-1) = sum 1 / s_i^2`` (Kiefer 1959): the summed variance
    of the scaled parameter estimates, dimensionless. Lower is better."""
    return jnp.sum(1.0 / singular_values**2)


class PredictedError(eqx.Module):
    """Predicted error after calibration at the targets (see :func:`predicted_error`).

    **Fields:**

    - `position`: (M,) RMS of the tool point's position error at each target, m.
    - `tilt`: (M,) RMS of the tool axis's tilt error at each target, rad.
    - `mean_position`, `max_position`: over the targets, m.
    - `mean_tilt`, `max_tilt`: over the targets, rad.
    """

    position: jax.Array
    tilt: jax.Array
    mean_position: jax.Array
    max_position: jax.Array
    mean_tilt: jax.Array
    max_tilt: jax.Array

    def as_dict(self) -> dict:
        """JSON-ready floats (one plan), keys with their units."""
        return {
            "mean_position_m": float(self.mean_position),
            "max_position_m": float(self.max_position),
            "mean_tilt_rad": float(self.mean_tilt),
            "max_tilt_rad": float(self.max_tilt),
        }


def error_from_spectrum(singular_values, right_singular_vectors, target_jacobian, column_scale) -> PredictedError:
    """:class:`PredictedError` from the singular values ``s`` (n,) and right singular vectors
    ``V^T`` (n, n) of a design Jacobian, and the task Jacobian (M, 6, n) in SI units."""
    scaled = target_jacobian / column_scale  # per scaled parameter
    # G C G^T = (G V diag(1/s)) (G V diag(1/s))^T
    z = (scaled @ right_singular_vectors.T) / singular_values
    power = jnp.sum(z**2, axis=-1)  # (M, 6): the diagonal of G C G^T
    position = jnp.sqrt(jnp.sum(power[:, :3], axis=-1))
    tilt = jnp.sqrt(jnp.sum(power[:, 3:], axis=-1))
    return PredictedError(position, tilt, jnp.mean(position), jnp.max(position), jnp.mean(tilt), jnp.max(tilt))


@program
def predicted_error(problem: DesignProblem, tasks) -> PredictedError:
    """The predicted error after calibration with the plan ``tasks`` (N, n_task): the standard
    deviation the measurement noise leaves in the pose error at the targets of the output
    range, position and tool axis apart (see the module docstring). It assumes the identified
    set of ``problem`` is estimated by least squares from measurements at the plan's poses with
    the noise std of ``problem.measurement``; geometric errors outside the model and the bias
    of regularisation are not in it."""
    _, s, vt = jnp.linalg.svd(plan_jacobian(problem, tasks), full_matrices=False)
    return error_from_spectrum(s, vt, problem.target_jacobian, problem.column_scale)


class PlanIndices(eqx.Module):
    """Every index of one plan (see the module docstring).

    **Fields:** `o1` ... `o5`, `d_optimality`, `a_optimality` (dimensionless);
    `predicted`: the :class:`PredictedError`; `singular_values`: (n,) of the design Jacobian,
    descending; `condition_number`: ``s_1 / s_n``.
    """

    o1: jax.Array
    o2: jax.Array
    o3: jax.Array
    o4: jax.Array
    o5: jax.Array
    d_optimality: jax.Array
    a_optimality: jax.Array
    predicted: PredictedError
    singular_values: jax.Array
    condition_number: jax.Array

    def value(self, criterion: str):
        """The value of ``criterion`` (a name of :data:`CRITERIA`)."""
        return CRITERIA[check_criterion(criterion)].pick(self)


def spectral_indices(problem: DesignProblem, singular_values, right_singular_vectors, n_rows) -> PlanIndices:
    """Every index from the singular values ``s`` (n,, descending), the right singular
    vectors ``V^T`` (n, n) and the number of rows of a design Jacobian of ``problem``; without
    the vectors (None), every index but the predicted error (``predicted`` is None)."""
    s = singular_values
    predicted = (None if right_singular_vectors is None else
                 error_from_spectrum(s, right_singular_vectors, problem.target_jacobian, problem.column_scale))
    return PlanIndices(
        observability_o1(s, n_rows),
        observability_o2(s),
        observability_o3(s),
        observability_o4(s),
        observability_o5(s),
        d_optimality(s),
        a_optimality(s),
        predicted,
        s,
        s[0] / s[-1],
    )


@program
def plan_indices(problem: DesignProblem, tasks) -> PlanIndices:
    """Every index of the plan ``tasks`` (N, n_task) in one evaluation of its Jacobian (an SVD
    of it); vmap over plans with :func:`jax.vmap` (wrapped in ``eqx.filter_jit``: the problem
    holds the model's static description as Python numbers)."""
    jacobian = plan_jacobian(problem, tasks)
    _, s, vt = jnp.linalg.svd(jacobian, full_matrices=False)
    return spectral_indices(problem, s, vt, jacobian.shape[0])


@program
def indices_of_rows(problem: DesignProblem, blocks) -> PlanIndices:
    """Every index of K plans from their design Jacobian rows ``blocks`` (K, N, dof, n) (those
    of :func:`jaxcal.design.pose_rows`): the same numbers as :func:`plan_indices`, with fields
    of leading axis K, without evaluating the kinematics again."""

    def one(rows):
        jacobian = rows.reshape(-1, rows.shape[-1])
        _, s, vt = jnp.linalg.svd(jacobian, full_matrices=False)
        return spectral_indices(problem, s, vt, jacobian.shape[0])

    return jax.vmap(one)(jnp.asarray(blocks))


class Criterion(NamedTuple):
    """A plan criterion: its name (the command line's ``--criterion``), what it is, whether
    higher is better, its unit, how to read it from :class:`PlanIndices`, and its *loss*: the
    value the optimiser minimises, a logarithm so that one step size suits every criterion
    (``-log`` of a positive index to maximise, ``log`` of one to minimise, ``-log det`` for
    D-optimality)."""

    name: str
    title: str
    higher_is_better: bool
    unit: str
    pick: Callable
    loss: Callable


def _log_loss(pick, higher):
    sign = -1.0 if higher else 1.0
    return lambda indices: sign * jnp.log(pick(indices))


def _criterion(name, title, higher, unit, pick):
    return Criterion(name, title, higher, unit, pick, _log_loss(pick, higher))


#: The criteria, by name.
CRITERIA = {
    "o1": _criterion("o1", "O1 (Borm & Menq): geometric mean of the singular values / sqrt(rows)", True, "",
                     lambda i: i.o1),
    "o2": _criterion("o2", "O2 (Driels & Pathre): inverse condition number", True, "", lambda i: i.o2),
    "o3": _criterion("o3", "O3 (Nahvi et al.): minimum singular value", True, "", lambda i: i.o3),
    "o4": _criterion("o4", "O4 (Nahvi & Hollerbach): noise amplification index", True, "", lambda i: i.o4),
    "o5": _criterion("o5", "O5 (Sun & Hollerbach): inverse sum of inverse singular values", True, "",
                     lambda i: i.o5),
    "d": Criterion("d", "D-optimality: log det(J^T J)", True, "", lambda i: i.d_optimality,
                   lambda i: -i.d_optimality),
    "a": _criterion("a", "A-optimality: trace((J^T J)^-1)", False, "", lambda i: i.a_optimality),
    "error": _criterion("error", "predicted error after calibration: max over the targets of the "
                        "position error's RMS at the tool point", False, "m",
                        lambda i: i.predicted.max_position),
}


def check_criterion(criterion: str) -> str:
    """``criterion`` if it is a name of :data:`CRITERIA`, else a clear error."""
    if criterion not in CRITERIA:
        raise JaxcalInputError(f"unknown criterion {criterion!r}; known criteria: {', '.join(CRITERIA)}")
    return criterion


def plan_criterion(problem: DesignProblem, criterion: str, tasks):
    """The value of ``criterion`` for the plan ``tasks`` (N, n_task) (see :data:`CRITERIA`)."""
    return CRITERIA[check_criterion(criterion)].pick(plan_indices(problem, tasks))


def plan_loss(problem: DesignProblem, criterion: str, tasks):
    """What plan optimisation minimises for ``criterion`` (see :class:`Criterion`);
    differentiable with respect to ``tasks`` and the geometry in ``problem``."""
    return CRITERIA[check_criterion(criterion)].loss(plan_indices(problem, tasks))
