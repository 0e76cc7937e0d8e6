"""Many identifications in one compiled call: a grid of solvers, a batch of problems.

- :func:`sweep`: one problem, a stack of solvers (a grid of ``mu`` or ``k``, or any mix of
  methods, see :func:`jaxcal.internal.stack_solvers`), vmapped over the solvers. The problem's first
  linearisation is shared by the whole grid.
- :func:`identify_batch`: problems and solvers both with a leading axis B (data sets, error
  draws, masks), vmapped over both.
- :func:`problem_batch` builds a batch of problems from a batch of data in one compiled call;
  :func:`stack_problems` stacks problems built separately.

Every result has a leading axis; failures are flags in it, never exceptions.
"""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp

from .._measurement.data import CalibrationData
from .._core.errors import JaxcalInputError
from .identify import (
    IdentificationOptions, IdentificationResult, host_loop_identification, identification_loop, is_traced,
)
from .._kinematics.manipulator import nominal_parameters_of
from .methods import DEFAULT_DIVERGENCE_FACTOR, DEFAULT_MAX_ITERATIONS, DEFAULT_STEP_TOLERANCE, solver_for
from .._identification.problem import CalibrationProblem
from .solvers import stack_size, stack_solvers
from .._core.programs import program


_options = IdentificationOptions.checked


@program
def _sweep_program(problem, solvers, options):
    return eqx.filter_vmap(lambda solver: identification_loop(problem, solver, options))(solvers)


@program
def _identify_batch_program(problems, solvers, options):
    return eqx.filter_vmap(lambda problem, solver: identification_loop(problem, solver, options))(problems, solvers)


# Concrete batches loop on the host (see jaxcal._calibration.identify): their Jacobian is the
# problem's own compiled program, vmapped over the lanes.
def _sweep(problem, solvers, options):
    if is_traced(problem, solvers):
        return _sweep_program(problem, solvers, options)
    return host_loop_identification(problem, solvers, options, axes=(None, 0))


def _identify_batch(problems, solvers, options):
    if is_traced(problems, solvers):
        return _identify_batch_program(problems, solvers, options)
    return host_loop_identification(problems, solvers, options, axes=(0, 0))


def sweep(
    problem: CalibrationProblem,
    method,
    parameters=None,
    *,
    max_iterations: int = DEFAULT_MAX_ITERATIONS,
    step_tolerance: float = DEFAULT_STEP_TOLERANCE,
    divergence_factor: float = DEFAULT_DIVERGENCE_FACTOR,
) -> IdentificationResult:
    """The identification of ``problem`` for every parameter of a grid (leading axis G).

    ``method`` and ``parameters``: a method name and its grid, ``sweep(problem, "re",
    jnp.logspace(-14, 2, 64))`` or ``sweep(problem, "tsvd", jnp.arange(1, 34))``; or, for those
    who compose their own, a stack of solvers of :mod:`jaxcal.internal` alone
    (``Ridge(mus)``, a :func:`jaxcal.internal.stack_solvers` mix). The result has a leading
    axis G. Options as in :func:`jaxcal.identify`.
    """
    solvers = solver_for(method, parameters, stack=0)
    return _sweep(problem, stack_solvers([solvers]), _options(max_iterations, step_tolerance, divergence_factor))


def identify_batch(
    problems: CalibrationProblem,
    method,
    parameters=None,
    *,
    max_iterations: int = DEFAULT_MAX_ITERATIONS,
    step_tolerance: float = DEFAULT_STEP_TOLERANCE,
    divergence_factor: float = DEFAULT_DIVERGENCE_FACTOR,
    chunk_size: int = None,
) -> IdentificationResult:
    """B identifications at once: ``problems`` (from :func:`problem_batch` or
    :func:`stack_problems`), entry by entry, with ``method`` and its B ``parameters``
    (``identify_batch(problems, "tsvd", ks)``; ``"ls"`` takes none), or a stack of B solvers
    of :mod:`jaxcal.internal` alone.

    ``chunk_size``: run the batch that many entries at a time (the last chunk padded with
    copies of the last entry, whose results are dropped), each chunk one call of the same
    compiled program. Batches of every size then share one program instead of compiling
    one each, and each chunk stops when its own entries have (a vmapped loop runs until its
    slowest entry stops). Every chunk solves as if its stack held least squares (about 2 %
    of a pass; see :class:`jaxcal.internal.StackedSolver`), so that stacks with and without it share
    the program too. None: the whole batch in one call.
    """
    size = _batch_size(problems)
    stacked = stack_solvers([solver_for(method, parameters, stack=size)])
    if stack_size(stacked) != size:
        raise JaxcalInputError(f"{stack_size(stacked)} solvers for a batch of {size} problems")
    options = _options(max_iterations, step_tolerance, divergence_factor)
    if chunk_size is None:
        return _identify_batch(problems, stacked, options)
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
        raise JaxcalInputError(f"chunk_size must be a positive integer or None, got {chunk_size!r}")
    stacked = dataclasses.replace(stacked, has_least_squares=True)
    padded = (problems, stacked)
    if size % chunk_size:
        padded = _pad_with_last(padded, chunk_size - size % chunk_size)
    chunks = [
        _identify_batch(*_chunk(padded, jnp.asarray(start), chunk_size), options)
        for start in range(0, size, chunk_size)
    ]
    return _first(_concatenate(tuple(chunks)), size)


def _batch_size(problems: CalibrationProblem) -> int:
    shape = problems.data.actuators.shape
    if len(shape) != 3:
        raise JaxcalInputError("identify_batch needs a batch of problems (data with a leading batch axis)")
    return shape[0]


@program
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
    from .._identification.identifiability import resolve_identified, resolve_second_stage

    if isinstance(second_stage, str) and second_stage == "auto":
        second_stage = resolve_second_stage(manipulator, measurement, identified)
    identified = resolve_identified(manipulator, measurement, identified)
    if isinstance(prior, dict):
        from .._identification.prior import prior_standard_deviations

        prior = prior_standard_deviations(reference or nominal_parameters_of(manipulator), parameters=prior)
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


def map_arrays(fn, tree, *others):
    """``fn`` applied to the array leaves of ``tree`` (and the matching leaves of ``others``,
    trees of the same structure); every other leaf as in ``tree``."""
    dynamic, static = eqx.partition(tree, eqx.is_array)
    rest = [eqx.filter(other, eqx.is_array) for other in others]
    return eqx.combine(jax.tree_util.tree_map(fn, dynamic, *rest), static)


# The batch helpers are compiled as one program each: run op by op, every array of a problem
# (a few dozen) compiled a broadcast or a concatenation of its own shape.
@program
def _repeat(tree, count: int):
    return map_arrays(lambda a: jnp.broadcast_to(a, (count, *a.shape)), tree)


@program
def _concatenate(trees):
    return map_arrays(lambda *leaves: jnp.concatenate(leaves), *trees)


@program
def _pad_with_last(tree, count: int):
    return map_arrays(lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], count, axis=0)]), tree)


@program
def _chunk(tree, start, size: int):
    return map_arrays(lambda a: jax.lax.dynamic_slice_in_dim(a, start, size), tree)


@program
def _first(tree, size: int):
    return map_arrays(lambda a: a[:size], tree)


def repeat_problem(problem: CalibrationProblem, count: int) -> CalibrationProblem:
    """``problem`` repeated ``count`` times as a batch (any pytree of arrays, as well)."""
    return _repeat(problem, int(count))


def concatenate_problems(batches) -> CalibrationProblem:
    """Batches of problems joined along their leading axis (any pytrees of arrays of the same
    structure, as well)."""
    return _concatenate(tuple(batches))
