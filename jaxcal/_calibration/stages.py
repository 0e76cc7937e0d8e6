"""Identification in two stages, where the nominal geometry hides what a real machine shows.

A design can be a special point of its parameterisation. The tracker's three RU axes meet
exactly in the U centre, so at the nominal geometry the chain is a spherical joint: the axis
directions have no effect, and the column tilt has the effect of a shift of its foot point.
The identification Jacobian there has rank 29; on a real machine (axes that miss each other
by 0.1 mm) the same parameters give rank 35. A set chosen at the nominal geometry then leaves,
even with exact data, micrometres of error that no solver can remove; a set chosen at a
generic geometry cannot be identified from the nominal start (its Jacobian is singular
there, and least squares breaks down).

So, where a problem has a ``second_stage`` set (:func:`jaxcal.internal.resolve_second_stage`):

1. **first stage**: from the start, the set the start can see (the nominal base set), by TSVD
   at its numerical rank there (the pilot identification of the parameter-choice rules): it
   moves the model to a generic geometry near the real machine;
2. **second stage**: the problem is built again at that result with the larger set (the
   generic base set that keeps the first), the same reference (what regularisation pulls
   towards) and data, and the requested method runs on it.

The second stage keeps the first stage's parameters and, of the generic set's further ones,
only those the data resolves (:func:`resolved_mask`): a parameter whose standard error there
(least squares, the stated noise, the poses measured) exceeds :data:`RESOLVABLE` times the
datum unit of its kind (0.1 mm, 1 mrad: the tolerances a machine is built to, and the errors
jaxcal simulates) is held at the first stage's value (its column masked). On the tracker at 50
poses all six further directions are held (standard errors of 2-21 mrad at 6-DOF); a finer
instrument, or many more poses, keeps them.

The first stage is posed in the second stage's coordinates, the parameters it leaves out
masked (``column_mask``: their Jacobian columns zero, so TSVD keeps them at their reference
values): the same identification, equal in exact arithmetic to the one on the smaller set. The
problem that has a second stage linearises its start over the second stage's set too
(:attr:`jaxcal.CalibrationProblem.jacobian_columns`), so that its start, both stages and all
their updates run one compiled Jacobian program (the tracker's most expensive to compile: 4-5 s
on a 2-core machine), not one per set.

The second stage's problem is an ordinary :class:`jaxcal.CalibrationProblem`: its rules,
identification, uncertainty and batches are those of any problem. Models whose nominal
geometry hides nothing (the 3-PRS, the hexapod) have no second stage.
"""

from typing import NamedTuple

import equinox as eqx
import numpy as np

from .._core.arrays import array_namespace, device_array
from .batch import identify_batch
from .._identification.identifiability import RANK_RTOL
from .identify import IdentificationResult, identify
from .._kinematics.manipulator import nominal_parameters_of
from .._kinematics.parameters import AbstractParameters, parameter_units
from .._identification.datum import DATUM_ANGLE_UNIT, DATUM_LENGTH_UNIT
from .._identification.problem import CalibrationProblem
from .solvers import TruncatedSVD
from .._core.programs import program

#: A further parameter of the second stage is identified where its standard error at the first
#: stage's result is at most this many datum units (0.1 mm, 1 mrad); see the module docstring.
RESOLVABLE = 1.0


class Staged(NamedTuple):
    """A problem ready for the requested identification: ``problem`` (the second stage's, or
    the given one when it has none) and ``first_stage`` (its first-stage
    :class:`jaxcal.IdentificationResult`, or None)."""

    problem: CalibrationProblem
    first_stage: object


def refined_problem(problem: CalibrationProblem, params: AbstractParameters, column_mask=None) -> CalibrationProblem:
    """The second stage's problem: ``problem``'s data, measurement, reference, robust loss and
    prior, its ``second_stage`` set identified, starting at ``params``; ``column_mask`` as in
    :class:`jaxcal.CalibrationProblem` (all columns by default). Vmaps over problems and
    params."""
    return CalibrationProblem(
        problem.manipulator, problem.measurement, problem.data, problem.second_stage,
        start=params, reference=problem.reference, second_stage=(), robust=problem.robust, prior=problem.prior_std,
        column_mask=column_mask,
    )


def first_stage_mask(problem: CalibrationProblem) -> np.ndarray:
    """(n_second,) 1 for the second stage's parameters that ``problem`` identifies, 0 for the
    others: the first stage posed in the second stage's coordinates (see the module
    docstring)."""
    first = set(problem.identified)
    return np.asarray([1.0 if i in first else 0.0 for i in problem.second_stage])


def standard_errors_at_start(problem: CalibrationProblem):
    """(..., n) standard error of each identified parameter (m or rad) of a least-squares
    fit of ``problem``'s linearisation at its start, with the stated noise (its rows are
    weighted by ``1 / std``), over the directions the data sees (singular values above
    ``RANK_RTOL`` times the largest; a direction it cannot see at all, as 5-DOF's spin, is the
    rank warnings' to report, not a standard error's). Large where the data hardly sees a
    parameter. On the host (NumPy) for concrete problems, a batch of them included: no
    compiled program."""
    xp = array_namespace(problem.initial.jacobian)
    jacobian = xp.asarray(problem.initial.jacobian)
    _, s, vt = xp.linalg.svd(jacobian, full_matrices=False)
    seen = s > RANK_RTOL * s[..., :1]
    inverse = xp.where(seen, 1.0 / xp.where(seen, s, 1.0), 0.0)
    variance = xp.sum((vt * inverse[..., :, None]) ** 2, axis=-2)
    return xp.sqrt(variance) / xp.asarray(problem.column_scale)


def resolved_mask(problem: CalibrationProblem, first_mask):
    """(..., n) the second stage's ``column_mask``: 1 for the first stage's parameters
    (``first_mask``, (n,)) and for each further one whose :func:`standard_errors_at_start` in
    ``problem`` (the second stage built at the first stage's result) is at most
    :data:`RESOLVABLE` datum units; 0 (held) for the others."""
    xp = array_namespace(problem.initial.jacobian)
    units = np.asarray(parameter_units(nominal_parameters_of(problem.manipulator)))[list(problem.identified)]
    unit = np.where(units == "m", DATUM_LENGTH_UNIT, DATUM_ANGLE_UNIT)
    resolved = standard_errors_at_start(problem) <= RESOLVABLE * unit
    return xp.where(xp.asarray(first_mask) > 0, 1.0, xp.where(resolved, 1.0, 0.0))


def held_names(problem: CalibrationProblem) -> list:
    """Names of the parameters ``problem`` holds at their start (``column_mask`` 0): in a
    second stage, those the data does not resolve (:func:`resolved_mask`)."""
    mask = np.asarray(problem.column_mask)
    return [name for name, m in zip(problem.identified_names, mask) if m == 0]


def first_stage_solver(problem: CalibrationProblem) -> TruncatedSVD:
    """TSVD at the problem's numerical rank at its start (a batch of them for a batch)."""
    return TruncatedSVD(problem.numerical_rank())


def second_stage(problem: CalibrationProblem, **options) -> Staged:
    """Run the first stage of ``problem`` and build its second (see the module docstring);
    ``options`` go to :func:`jaxcal.identify`. A problem without a second stage is returned
    as it is."""
    if not problem.second_stage:
        return Staged(problem, None)
    first_mask = first_stage_mask(problem)
    posed = refined_problem(problem, problem.parameters(problem.start), first_mask)
    first = identify(posed, first_stage_solver(posed), **options)
    mask = resolved_mask(refined_problem(problem, first.params), first_mask)
    return Staged(refined_problem(problem, first.params, mask), first)


@program
def _refined_batch(problems, params, masks):
    """The batch's second-stage problems at ``params``, each with its own ``column_mask``
    (``masks``: (B, n)): one program for the posed first stage and the second stage."""
    return eqx.filter_vmap(refined_problem)(problems, params, masks)


@program
def _start_parameters(problems):
    return eqx.filter_vmap(lambda problem: problem.parameters(problem.start))(problems)


def second_stage_batch(problems: CalibrationProblem, **options) -> Staged:
    """:func:`second_stage` for a batch of problems (leading axis B): the first stage posed
    and the second built by one compiled program, the first stage run by the batch's."""
    if not problems.second_stage:
        return Staged(problems, None)
    first_mask = first_stage_mask(problems)
    each = lambda mask: device_array(np.broadcast_to(mask, (problems.start.shape[0], mask.size)))  # noqa: E731
    posed = _refined_batch(problems, _start_parameters(problems), each(first_mask))
    first: IdentificationResult = identify_batch(posed, first_stage_solver(posed), **options)
    everything = _refined_batch(problems, first.params, each(np.ones(first_mask.shape)))
    masks = device_array(resolved_mask(everything, first_mask))
    return Staged(_refined_batch(problems, first.params, masks), first)
