"""Which geometric parameters the measurements can identify, found numerically.

The reference study removes redundant error parameters by hand, until the identification
matrix is nonsingular. jaxcal does it from the stacked, weighted identification Jacobian ``J``
(rows: measured components / std; columns: flat parameters):

1. Columns are scaled to unit norm (``Jn = J D^-1``), so that the answer does not depend on the
   units of the parameters (m against rad). A column whose norm is below ``rtol`` times the
   largest column norm is a parameter with no effect on the measurements: it is set to zero
   first (normalising it would blow rounding noise up to a unit column).
2. The numerical rank is the number of singular values of ``Jn`` above
   ``rtol * sigma_max``. Exact redundancies sit at the level of rounding (about 1e-14 relative
   here) and the weakest identifiable direction orders of magnitude above the default
   ``rtol = 1e-8``; both are reported (``singular_values``) so the gap can be checked.
3. A base (identifiable) parameter set is chosen by QR with column pivoting of ``Jn``
   (Businger-Golub: at each step the column with the largest norm orthogonal to those already
   chosen): the first ``rank`` pivots. Ties (equal norms to 1e-9 relative, as for two columns
   with the same effect) go to the parameter that comes first in the flat order, so models list
   the parameters they would rather keep (actuator offsets, link lengths) first; where three or
   more combine with unequal norms the pivoting, not the order, decides. Every other parameter ``j`` is written as the combination of base
   columns that reproduces its effect, ``J_j = sum_k c_jk J_k``: a change of ``p_j`` is
   indistinguishable from changes ``c_jk p_j`` of the base parameters, so what is identified
   is the combination ``p_k + sum_j c_jk p_j``.
"""

import dataclasses
import functools
from typing import NamedTuple

import jax
import numpy as np

from .._measurement.contact import touches, touching_actuators
from .._core.errors import JaxcalInputError
from .jacobian import identification_jacobian
from .._kinematics.kinematics import inverse_kinematics, sample_tasks, within_stroke
from .._kinematics.manipulator import AbstractManipulator, nominal_parameters_of
from .._measurement.measurement import AbstractMeasurement, Measurement
from .._kinematics.parameters import parameter_indices, parameter_names
from .._core.programs import program
from .._core.seeds import key_from_seed
from .._core.sizes import check_memory, jacobian_bytes

#: Default relative tolerance on singular values for the numerical rank.
RANK_RTOL = 1e-8

#: Coefficients of an absorbing combination below this (relative to the largest) are dropped.
_COEFFICIENT_CUTOFF = 1e-8


class EliminatedParameter(NamedTuple):
    """A parameter the measurements cannot tell apart from others.

    - `name`: the parameter.
    - `absorbed_by`: ``{base parameter name: coefficient}``: a change of this parameter has the
      effect of these changes of the base parameters (base unit per eliminated unit); empty
      when it has no effect on the measured components at all.
    """

    name: str
    absorbed_by: dict

    @property
    def reason(self) -> str:
        if self.absorbed_by:
            return "same effect as a combination of identifiable parameters"
        return "no effect on the measured components"


@dataclasses.dataclass(frozen=True, eq=False)
class IdentifiabilityReport:
    """Result of :func:`identifiability`, on the host (a plain dataclass: no pytree).

    **Fields:**

    - `n_params`: number of parameters in the complete set.
    - `rank`: numerical rank of the identification Jacobian.
    - `base_indices`: (rank,) flat indices of the identifiable (base) parameters, ascending.
    - `eliminated_indices`: (n_params - rank,) flat indices of the eliminated ones.
    - `absorbed_by`: for each eliminated parameter, ``((base_index, coefficient), ...)``: its
      effect equals the base parameters' with these coefficients (units: base unit per
      eliminated unit); empty for a parameter with no effect on the measurements at all.
    - `singular_values`: (n_params,) of the column-normalised Jacobian, descending.
    - `condition_number`: ``sigma_1 / sigma_rank`` of the column-normalised Jacobian.
    - `rtol`: the tolerance used for the rank.
    - `names`: names of all parameters (flat order).
    - `n_rows`: rows of the Jacobian (measured components). Fewer rows than parameters cap
      the rank at ``n_rows`` whatever the geometry: see :attr:`limited_by_rows`.
    """

    n_params: int
    rank: int
    base_indices: tuple
    eliminated_indices: tuple
    absorbed_by: tuple
    singular_values: np.ndarray
    condition_number: float
    rtol: float
    names: tuple
    n_rows: int

    @property
    def limited_by_rows(self) -> bool:
        """Whether there are fewer measured rows than parameters (the rank cannot exceed them)."""
        return self.n_rows < self.n_params

    @property
    def identifiable(self) -> list:
        """Names of the base parameters."""
        return [self.names[i] for i in self.base_indices]

    @property
    def unidentifiable(self) -> list:
        """One :class:`EliminatedParameter` per eliminated parameter, in flat order."""
        return [
            EliminatedParameter(self.names[j], {self.names[k]: c for k, c in combination})
            for j, combination in zip(self.eliminated_indices, self.absorbed_by)
        ]

    def as_dict(self) -> dict:
        """JSON-ready summary."""
        return {
            "n_params": self.n_params,
            "n_rows": self.n_rows,
            "rank": self.rank,
            "limited_by_rows": self.limited_by_rows,
            "identifiable": self.identifiable,
            "unidentifiable": [
                {"name": e.name, "absorbed_by": e.absorbed_by, "reason": e.reason} for e in self.unidentifiable
            ],
            "singular_values": [float(s) for s in self.singular_values],
            "condition_number": self.condition_number,
            "rank_rtol": self.rtol,
        }


def _pivot_order(columns, count):
    """First ``count`` pivots of QR with column pivoting, ties to the lowest index."""
    residual = np.array(columns, dtype=np.float64)
    chosen = []
    for _ in range(count):
        norms = np.linalg.norm(residual, axis=0)
        norms[chosen] = -1.0
        best = int(np.flatnonzero(norms >= norms.max() * (1.0 - 1e-9))[0])
        direction = residual[:, best] / norms[best]
        for _ in range(2):  # Gram-Schmidt twice keeps the columns orthogonal to rounding
            residual -= np.outer(direction, direction @ residual)
        chosen.append(best)
    return chosen


def identifiability(jacobian, names=None, rtol: float = RANK_RTOL) -> IdentifiabilityReport:
    """Numerical rank, base parameter set and absorbed combinations of a Jacobian.

    **Arguments:**

    - `jacobian`: (n_rows, n_params) stacked, weighted identification Jacobian (for example
      :meth:`jaxcal.internal.IdentificationJacobian.weighted`).
    - `names`: n_params parameter names; ``p0, p1, ...`` by default.
    - `rtol`: singular values below ``rtol * sigma_max`` count as zero.

    Runs on the host (NumPy/SciPy): it is an analysis of concrete numbers, done once per design.
    """
    jac = np.asarray(jax.device_get(jacobian), dtype=np.float64)
    if jac.ndim != 2:
        raise JaxcalInputError(f"jacobian must be 2-D (n_rows, n_params), got shape {jac.shape}")
    n_rows, n_params = jac.shape
    if names is None:
        names = [f"p{i}" for i in range(n_params)]
    if len(names) != n_params:
        raise JaxcalInputError(f"got {len(names)} names for {n_params} Jacobian columns")
    if not np.all(np.isfinite(jac)):
        bad_row, bad_col = np.argwhere(~np.isfinite(jac))[0]
        raise JaxcalInputError(
            f"jacobian has non-finite entries (first at row {bad_row}, column {bad_col}: "
            f"{names[bad_col]}); did forward kinematics fail at some pose?"
        )
    if not 0.0 < rtol < 1.0:
        raise JaxcalInputError(f"rtol must lie in (0, 1), got {rtol}")

    scale = np.linalg.norm(jac, axis=0)
    no_effect = scale <= rtol * max(float(np.max(scale, initial=0.0)), 1e-300)
    scale = np.where(no_effect, 1.0, scale)
    normalised = np.where(no_effect, 0.0, jac / scale)
    singular_values = np.linalg.svd(normalised, compute_uv=False)
    full = np.zeros(n_params)
    full[: singular_values.size] = singular_values
    sigma_max = full[0] if full[0] > 0 else 1.0
    rank = int(np.sum(full > rtol * sigma_max))

    pivots = _pivot_order(normalised, rank)
    base = tuple(sorted(pivots))
    eliminated = tuple(j for j in range(n_params) if j not in set(pivots))

    absorbed = []
    if eliminated and rank > 0:
        coefficients, *_ = np.linalg.lstsq(
            normalised[:, list(base)], normalised[:, list(eliminated)], rcond=None
        )
        for column, j in enumerate(eliminated):
            c = coefficients[:, column]
            keep = np.abs(c) > _COEFFICIENT_CUTOFF * max(np.max(np.abs(c)), 1e-300)
            absorbed.append(
                tuple(
                    (base[k], float(c[k] * scale[j] / scale[base[k]]))
                    for k in np.flatnonzero(keep)
                )
            )
    else:
        absorbed = [() for _ in eliminated]

    condition = float(full[0] / full[rank - 1]) if rank > 0 else float("inf")
    return IdentifiabilityReport(
        n_params=n_params,
        rank=rank,
        base_indices=base,
        eliminated_indices=eliminated,
        absorbed_by=tuple(absorbed),
        singular_values=full,
        condition_number=condition,
        rtol=rtol,
        names=tuple(names),
        n_rows=n_rows,
    )


def model_identifiability(
    manipulator: AbstractManipulator,
    measurement: Measurement,
    n_poses: int = 50,
    seed: int = 0,
    rtol: float = RANK_RTOL,
    params=None,
) -> IdentifiabilityReport:
    """The :func:`identifiability` of the complete parameter set of ``manipulator`` under
    ``measurement``, from ``n_poses`` poses drawn uniformly over the output range with ``seed``,
    at ``params`` (the nominal geometry by default). Raises :class:`jaxcal.JaxcalError` when the
    kinematics fail at a drawn pose."""
    from .._core.errors import JaxcalError

    if isinstance(n_poses, bool) or not isinstance(n_poses, (int, np.integer)) or n_poses < 1:
        raise JaxcalInputError(f"the number of poses must be a positive integer, got {n_poses!r}")
    if params is None:
        params = nominal_parameters_of(manipulator)
    n_params = len(parameter_names(params))
    # The Jacobian, and the SVD of its (n_poses * dof, n_params) copy.
    check_memory(jacobian_bytes(manipulator, n_poses, measurement.dof, n_params)
                 + 16.0 * n_poses * measurement.dof * n_params,
                 f"the identifiability of {manipulator.name} from {n_poses} poses", "lower n_poses (--poses)")
    tasks = sample_tasks(manipulator, key_from_seed(seed), int(n_poses))
    commanded = manipulator.commanded
    ik = inverse_kinematics(commanded, params if commanded is manipulator else nominal_parameters_of(commanded), tasks)
    if not bool((ik.converged & ik.within_stroke).all()):
        raise JaxcalError(f"inverse kinematics of {manipulator.name} failed at some drawn pose")
    jac = identification_jacobian(manipulator, params, ik.actuators, measurement)
    if not bool(jac.converged.all()):
        raise JaxcalError(f"forward kinematics of {manipulator.name} failed at some drawn pose")
    return identifiability(jac.weighted(measurement), parameter_names(params), rtol=rtol)


#: The generic geometry of a model: its nominal parameters plus one fixed draw (this seed) of
#: the default errors (0.1 mm, 1 mrad), a typical real machine. A design can be a special
#: point of its parameterisation (the tracker's three RU axes meet exactly in the U centre, so
#: its axis directions have no effect at all there); at a generic geometry every parameter has
#: the effects it has on a real machine.
GENERIC_SEED = 2016


def _base_set_poses(manipulator: AbstractManipulator, n_poses: int, seed: int, generic: bool):
    """``(params, actuators)``: the nominal or generic geometry, and the commands of
    ``n_poses`` random poses, from which base sets are found (one compiled program)."""
    return _base_set_program(manipulator, n_poses, seed, generic)


@program
def _base_set_program(manipulator, n_poses: int, seed: int, generic: bool):
    from .._measurement.simulation import perturb_parameters

    params = nominal_parameters_of(manipulator)
    if generic:
        params = perturb_parameters(params, jax.random.PRNGKey(GENERIC_SEED))
    tasks = sample_tasks(manipulator, key_from_seed(seed), n_poses)
    commanded = manipulator.commanded
    q = inverse_kinematics(commanded, nominal_parameters_of(commanded), tasks).actuators
    return params, q


@functools.lru_cache(maxsize=32)
def _six_dof_jacobian(manipulator: AbstractManipulator, n_poses: int, seed: int, generic: bool):
    """The 6-DOF identification Jacobian of all parameters at ``n_poses`` random poses, at the
    nominal or the generic geometry (one compiled Jacobian serves every measurement)."""
    params, q = _base_set_poses(manipulator, n_poses, seed, generic)
    six = Measurement(dof=6, tool_point=manipulator.measurement_point)
    return identification_jacobian(manipulator, params, q, six)


@functools.lru_cache(maxsize=32)
def _instrument_jacobian(manipulator, instrument, n_poses: int, seed: int, generic: bool):
    """As :func:`_six_dof_jacobian`, for an instrument other than the pose; for a contact, at
    the poses nearest the random ones where the machine touches (those it reaches)."""
    params, q = _base_set_poses(manipulator, n_poses, seed, generic)
    if touches(instrument):
        q, touching = touching_actuators(manipulator, params, instrument, q)
        touching = np.asarray(touching & within_stroke(manipulator.commanded, q))
        if touching.sum() == 0:
            raise JaxcalInputError(
                f"{manipulator.name} makes the contact {type(instrument).__name__} from none of {n_poses} poses of "
                "its output range (inside the stroke): no contact campaign of it can be simulated or judged"
            )
        q = q[np.flatnonzero(touching)]
    return identification_jacobian(manipulator, params, q, instrument)


def _measured_rows(manipulator, dof, n_poses, seed, generic):
    """The weighted rows (rows, n_params) of the measurement ``dof`` (see
    :func:`base_parameter_indices`), NumPy."""
    if isinstance(dof, AbstractMeasurement) and not isinstance(dof, Measurement):
        jac = _instrument_jacobian(manipulator, dof, n_poses, seed, generic)
        return np.asarray(jac.weighted(dof))
    measurement = Measurement(dof=pose_dof(dof), tool_point=manipulator.measurement_point)
    six = _six_dof_jacobian(manipulator, n_poses, seed, generic)
    rows = six.jacobian[:, np.asarray(measurement.components), :] * measurement.weights[None, :, None]
    return np.asarray(rows.reshape(-1, rows.shape[-1]))


def pose_dof(measured):
    """The number of pose components of ``measured`` (6, 5 or 3, or a :class:`Measurement`);
    None for an instrument other than the pose."""
    if isinstance(measured, Measurement):
        return measured.dof
    if isinstance(measured, AbstractMeasurement):
        return None
    return int(measured)


#: The poses (count, seed) from which the base sets are found by default.
BASE_SET_POSES, BASE_SET_SEED = 50, 0


def shipped_base_set(manipulator: AbstractManipulator, geometry: str, dof: int, n_poses: int, seed: int):
    """The base set the model ships (:attr:`~jaxcal.AbstractManipulator.base_set_exclusions`)
    for its ``"nominal"`` or ``"generic"`` geometry under ``dof``-DOF measurement from the
    default poses, or None where it ships none for this manipulator."""
    table = type(manipulator).__dict__.get("base_set_exclusions") or {}
    dof = pose_dof(dof)
    excluded = table.get(geometry, {}).get(dof) if dof is not None else None
    if excluded is None or (n_poses, seed) != (BASE_SET_POSES, BASE_SET_SEED):
        return None
    try:
        is_default = manipulator == type(manipulator)()
    except Exception:  # a model that has no default instance, or whose fields do not compare
        return None
    if not is_default:
        return None
    n_params = len(parameter_names(nominal_parameters_of(manipulator)))
    return tuple(i for i in range(n_params) if i not in set(excluded))


@functools.lru_cache(maxsize=32)
def base_parameter_indices(
    manipulator: AbstractManipulator, dof: int = 6, n_poses: int = BASE_SET_POSES, seed: int = BASE_SET_SEED
) -> tuple:
    """Flat indices of the base (identifiable) parameter set of the complete model.

    Computed at the nominal geometry from ``n_poses`` random poses under ``dof``-DOF
    measurement at the model's ``measurement_point`` (see :func:`identifiability`), or under
    the instrument ``dof`` (an :class:`jaxcal.AbstractMeasurement` other than the pose), among the
    parameters that are not :attr:`~jaxcal.AbstractManipulator.gauge_parameters`, which are
    then added (their duplicated freedoms are the datum's to fix). The
    reference study identifies the 6-DOF base set whatever is measured; pass the ``dof``
    actually measured for that measurement's own base set.
    """
    shipped = shipped_base_set(manipulator, "nominal", dof, n_poses, seed)
    if shipped is not None:
        return shipped
    rows = _measured_rows(manipulator, dof, n_poses, seed, generic=False)
    names = parameter_names(nominal_parameters_of(manipulator))
    gauge = tuple(manipulator.gauge_parameters)
    others = [j for j in range(len(names)) if j not in gauge]
    report = identifiability(rows[:, others], [names[j] for j in others])
    return tuple(sorted({others[k] for k in report.base_indices} | set(gauge)))


@functools.lru_cache(maxsize=32)
def generic_base_indices(
    manipulator: AbstractManipulator, dof: int, first: tuple, n_poses: int = BASE_SET_POSES, seed: int = BASE_SET_SEED
) -> tuple:
    """The base set at the generic geometry (:data:`GENERIC_SEED`) that keeps ``first``.

    QR with column pivoting of the column-normalised ``dof``-DOF Jacobian at the generic
    geometry, with the columns ``first`` (for example the nominal base set) taken first and the
    others added by the pivoting up to the generic numerical rank. Equal to ``first`` when the
    nominal geometry is not special; larger where the design hides parameters that a real
    machine shows (the tracker: 29 at the nominal geometry, 35 at a generic one).
    """
    if tuple(first) == shipped_base_set(manipulator, "nominal", dof, n_poses, seed):
        shipped = shipped_base_set(manipulator, "generic", dof, n_poses, seed)
        if shipped is not None:
            return shipped
    gauge = tuple(manipulator.gauge_parameters)
    rows = np.array(_measured_rows(manipulator, dof, n_poses, seed, generic=True))
    rows[:, list(gauge)] = 0.0  # chosen among the others, then added (see base_parameter_indices)
    normalised = rows / np.where(np.linalg.norm(rows, axis=0) > 0, np.linalg.norm(rows, axis=0), 1.0)
    singular_values = np.linalg.svd(normalised, compute_uv=False)
    rank = int(np.sum(singular_values > RANK_RTOL * singular_values[0]))
    first = tuple(int(i) for i in first if i not in gauge)
    basis, _ = np.linalg.qr(normalised[:, list(first)])
    residual = normalised - basis @ (basis.T @ normalised)
    residual[:, list(first)] = 0.0
    extra = _pivot_order(residual, max(rank - len(first), 0))
    return tuple(sorted(set(first) | set(extra) | set(gauge)))


#: How :class:`jaxcal.CalibrationProblem` can be told which parameters to identify.
IDENTIFIED_SETS = ("complete", "measured")


def resolve_second_stage(manipulator: AbstractManipulator, measurement: Measurement, identified) -> tuple:
    """The set a second stage identifies from the first stage's result, for a named set
    (``"complete"``: the 6-DOF sets; ``"measured"``: those of the measurement): the generic
    base set that keeps the nominal one (:func:`generic_base_indices`); ``()`` when it is no
    larger, or for a set given by names or indices."""
    if not isinstance(identified, str):
        return ()
    first = resolve_identified(manipulator, measurement, identified)
    dof = 6 if identified == "complete" and isinstance(measurement, Measurement) else _measured_key(measurement)
    extended = generic_base_indices(manipulator, dof, first)
    return extended if len(extended) > len(first) else ()


def _measured_key(measurement: AbstractMeasurement):
    """What the base sets of ``measurement`` are found from, and cached by: the pose's dof,
    or the instrument itself."""
    return measurement.dof if isinstance(measurement, Measurement) else measurement


def resolve_identified(manipulator: AbstractManipulator, measurement: Measurement, identified) -> tuple:
    """Flat indices to identify (ascending tuple).

    ``"complete"``: the 6-DOF base set of the complete model, as in the reference study (for
    a pose measurement; for any other instrument, its own base set: a 6-DOF pose sees neither
    the instrument's unknowns nor the directions it loses, so there is no common set to
    compare on); ``"measured"``: the base set of the measurement used; or a sequence of
    parameter names or flat indices.
    """
    if isinstance(identified, str):
        if identified == "complete" and isinstance(measurement, Measurement):
            return base_parameter_indices(manipulator, 6)
        if identified in IDENTIFIED_SETS:
            return base_parameter_indices(manipulator, _measured_key(measurement))
        raise JaxcalInputError(
            f"identified must be one of {', '.join(map(repr, IDENTIFIED_SETS))} or parameter names, "
            f"got {identified!r}"
        )
    indices = parameter_indices(nominal_parameters_of(manipulator), identified)
    if not indices:
        raise JaxcalInputError("no parameter to identify")
    return indices
