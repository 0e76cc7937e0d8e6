"""Many identifications in one compiled call: a grid of solvers, a batch of problems.

- :func:`sweep`: one problem, a stack of solvers (a grid of ``mu`` or ``k``, or any mix of
  methods, see :func:`jaxcal.stack_solvers`), vmapped over the solvers. The problem's first
  linearisation is shared by the whole grid.
- :func:`identify_batch`: problems and solvers both with a leading axis B (data sets, error
  draws, masks), vmapped over both.
- :func:`problem_batch` builds a batch of problems from a batch of data in one compiled call;
  :func:`stack_problems` stacks problems built separately.

Every result has a leading axis; failures are flags in it, never exceptions.
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from ._data import CalibrationData
from ._errors import JaxcalInputError
from ._identification import IdentificationOptions, IdentificationResult, identification_loop
from ._methods import DEFAULT_DIVERGENCE_FACTOR, DEFAULT_MAX_ITERATIONS, DEFAULT_STEP_TOLERANCE
from ._problem import CalibrationProblem
from ._solvers import stack_size, stack_solvers


_options = IdentificationOptions.checked


@eqx.filter_jit
def _sweep(problem, solvers, options):
    return eqx.filter_vmap(lambda solver: identification_loop(problem, solver, options))(solvers)


@eqx.filter_jit
def _identify_batch(problems, solvers, options):
    return eqx.filter_vmap(lambda problem, solver: identification_loop(problem, solver, options))(problems, solvers)


def sweep(
    problem: CalibrationProblem,
    solvers,
    *,
    max_iterations: int = DEFAULT_MAX_ITERATIONS,
    step_tolerance: float = DEFAULT_STEP_TOLERANCE,
    divergence_factor: float = DEFAULT_DIVERGENCE_FACTOR,
) -> IdentificationResult:
    """The identification of ``problem`` for every solver of a stack (leading axis G).

    ``solvers`` is for example ``Ridge(jnp.logspace(-14, 2, 64))``,
    ``TruncatedSVD(jnp.arange(1, 34))`` or a :func:`jaxcal.stack_solvers` mix; the result has a
    leading axis G. Options as in :func:`jaxcal.identify`.
    """
    return _sweep(problem, stack_solvers([solvers]), _options(max_iterations, step_tolerance, divergence_factor))


def identify_batch(
    problems: CalibrationProblem,
    solvers,
    *,
    max_iterations: int = DEFAULT_MAX_ITERATIONS,
    step_tolerance: float = DEFAULT_STEP_TOLERANCE,
    divergence_factor: float = DEFAULT_DIVERGENCE_FACTOR,
) -> IdentificationResult:
    """B identifications at once: ``problems`` (from :func:`problem_batch` or
    :func:`stack_problems`) and a stack of B ``solvers``, entry by entry."""
    stacked = stack_solvers([solvers])
    size = _batch_size(problems)
    if stack_size(stacked) != size:
        raise JaxcalInputError(f"{stack_size(stacked)} solvers for a batch of {size} problems")
    return _identify_batch(problems, stacked, _options(max_iterations, step_tolerance, divergence_factor))


def _batch_size(problems: CalibrationProblem) -> int:
    shape = problems.data.actuators.shape
    if len(shape) != 3:
        raise JaxcalInputError("identify_batch needs a batch of problems (data with a leading batch axis)")
    return shape[0]


@eqx.filter_jit
def _problem_batch(manipulator, measurement, data, identified, second_stage, start, reference, robust, prior):
    return eqx.filter_vmap(
        lambda d: CalibrationProblem(manipulator, measurement, d, identified, start, reference, second_stage, robust, prior)
    )(data)


def problem_batch(
    manipulator, measurement, data: CalibrationData, identified="complete", start=None, reference=None,
    second_stage="auto", robust=None, prior=None,
):
    """A batch of problems, one per data set of ``data`` (leading axis B on every field), in one
    compiled call; the arguments as in :class:`jaxcal.CalibrationProblem`."""
    from ._identifiability import resolve_identified, resolve_second_stage

    if isinstance(second_stage, str) and second_stage == "auto":
        second_stage = resolve_second_stage(manipulator, measurement, identified)
    identified = resolve_identified(manipulator, measurement, identified)
    if isinstance(prior, dict):
        from ._prior import prior_standard_deviations

        prior = prior_standard_deviations(reference or manipulator.nominal_parameters(), parameters=prior)
    return _problem_batch(
        manipulator, measurement, data, identified, tuple(second_stage), start, reference, robust, prior
    )


def stack_problems(problems) -> CalibrationProblem:
    """One batch from a sequence of problems of the same model, measurement and identified set
    (their arrays stacked along a new leading axis)."""
    problems = list(problems)
    if not problems:
        raise JaxcalInputError("stack_problems needs at least one problem")
    dynamic, static = zip(*(eqx.partition(p, eqx.is_array) for p in problems))
    if any(jax.tree_util.tree_structure(s) != jax.tree_util.tree_structure(static[0]) for s in static):
        raise JaxcalInputError("stack_problems needs problems of the same model, measurement and identified set")
    stacked = jax.tree_util.tree_map(lambda *leaves: jnp.stack(leaves), *dynamic)
    return eqx.combine(stacked, static[0])


def repeat_problem(problem: CalibrationProblem, count: int) -> CalibrationProblem:
    """``problem`` repeated ``count`` times as a batch (the arrays broadcast, not copied)."""
    dynamic, static = eqx.partition(problem, eqx.is_array)
    return eqx.combine(jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (count, *a.shape)), dynamic), static)


def concatenate_problems(batches) -> CalibrationProblem:
    """Batches of problems joined along their leading axis."""
    dynamic, static = zip(*(eqx.partition(p, eqx.is_array) for p in batches))
    joined = jax.tree_util.tree_map(lambda *leaves: jnp.concatenate(leaves), *dynamic)
    return eqx.combine(joined, static[0])
