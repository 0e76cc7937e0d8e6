"""A calibration problem: what is identified, from which data, in which coordinates.

:class:`CalibrationProblem` puts together everything an identification, its parameter-choice
rules and its uncertainty need: the manipulator, the measurement model, the data, the
identified parameter set, and the coordinates in which the solvers work. It is the one place
where the parameters pytree and a flat vector meet:

    x = D (p_I - p_ref,I),        p = reference with p_I = p_ref,I + x / D,

with ``I`` the identified flat indices, ``p_ref`` the reference parameters (the nominal ones
by default: what regularisation pulls towards, and the value of every parameter that is not
identified) and ``D`` (n,) the column scale: the norms of the weighted Jacobian's columns at
the starting point. In these coordinates the Jacobian ``dr/dx`` has unit columns at the start,
so a ridge parameter is dimensionless and the same for lengths and angles, and ``x`` is the
regularised deviation. Every function of jaxcal that identifies takes a problem; the pytree
crosses to ``x`` and back only through :meth:`CalibrationProblem.coordinates` and
:meth:`CalibrationProblem.parameters`.

Two options change the problem solved. A prior (``prior=``, :mod:`jaxcal._identification.prior`) appends one
row ``x_j / (D_j sigma_j)`` per identified parameter to every linearisation (MAP), so every
algorithm that reads one (identification, rules, uncertainty, batches) solves the MAP problem
without knowing of it. A robust loss (``robust=``, :mod:`jaxcal._identification.robust`) is carried by the
problem and applied by the identification loop, which re-weights the poses (IRLS). The column
scale is that of the data rows alone, without robust weights.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._core.arrays import device_array
from .._core.config import require_float64
from .._measurement.data import CalibrationData
from .._core.errors import JaxcalInputError
from .datum import datum_constraints
from .identifiability import RANK_RTOL, resolve_identified, resolve_second_stage
from .jacobian import identification_jacobian
from .._kinematics.manipulator import AbstractManipulator, nominal_parameters_of
from .._measurement.instrumented import check_instrument
from .._measurement.measurement import AbstractMeasurement, Measurement
from .._kinematics.parameters import AbstractParameters, flatten_parameters, host_flat, parameter_names, parameter_units
from .prior import prior_precision
from .._kinematics.root import NewtonOptions
from .robust import RobustLoss, check_robust
from .._core.programs import program


class Linearisation(eqx.Module):
    """The weighted problem linearised at one point ``x`` of a :class:`CalibrationProblem`.

    **Fields:**

    - `jacobian`: (m, n) ``dr/dx`` for the m = N * dof weighted rows (dimensionless), and
      n prior rows below them where the problem has a prior.
    - `residual`: (m,) weighted residual, measured minus predicted, divided by the noise std
      and multiplied by the row weight (dimensionless); then ``-x / (D sigma)`` where the
      problem has a prior. (Robust weights are applied by the identification loop.)
    - `converged`: whether forward kinematics converged at every pose.
    - `configurations`: (N, n_configuration) the forward-kinematic solutions (a warm start for
      the next point).
    """

    jacobian: jax.Array
    residual: jax.Array
    converged: jax.Array
    configurations: jax.Array

    @property
    def residual_norm(self):
        return jnp.linalg.norm(self.residual)


def _described(measurement) -> str:
    """``"5-DOF measurement"``, or the instrument's class and components."""
    if isinstance(measurement, Measurement):
        return f"{measurement.dof}-DOF measurement"
    return f"{type(measurement).__name__} ({', '.join(measurement.component_names)})"


def _check_data(manipulator, measurement, data):
    if data.actuators.ndim != 2 or data.actuators.shape[1] != manipulator.n_actuators:
        raise JaxcalInputError(
            f"data.actuators must have shape (N, {manipulator.n_actuators}) for model "
            f"{manipulator.name!r}, got {tuple(data.actuators.shape)}"
        )
    if data.measured.shape != (data.actuators.shape[0], measurement.dof):
        raise JaxcalInputError(
            f"data.measured must have shape ({data.actuators.shape[0]}, {measurement.dof}) for "
            f"{_described(measurement)}, got {tuple(data.measured.shape)}"
        )
    if data.row_weights.shape != (data.actuators.shape[0],):
        raise JaxcalInputError(
            f"data.row_weights must have shape ({data.actuators.shape[0]},), got {tuple(data.row_weights.shape)}"
        )


#: Forward kinematics warm-started from the previous iterate's configurations converges in a
#: few Newton steps (from the nominal configurations to a machine with the default errors, or
#: ten times them: 2-3 steps on the 3-PRS, 3-4 on the tracker, 200 poses); one that has not
#: converged in 20 has lost its assembly (a step of the identification that went too far) and
#: is reported as failed. Left at the cold start's 60, each lane of a vmapped batch that failed
#: so held the whole batch for 60 Newton steps (a grid of 200 on the tracker: 12.7 s against
#: 7.2 s). Both limits are data of one compiled program (:meth:`NewtonOptions.as_data`).
WARM_START_NEWTON = NewtonOptions(max_iterations=20).as_data()
COLD_START_NEWTON = NewtonOptions().as_data()


@program
def _home_configurations(manipulator, n_poses: int):
    return jnp.broadcast_to(manipulator.home_configuration(), (n_poses, manipulator.n_configuration))


@program
def _weighted_rows(manipulator, measurement, data, params, columns, configurations, newton):
    """``(jacobian (m, len(columns)), residual (m,), converged, configurations (N, n_conf))``:
    the weighted rows of the data at ``params`` (unscaled, unmasked).

    The one compiled Jacobian program of a problem (the largest it has): its start (from the
    home configurations, ``COLD_START_NEWTON``) and every linearisation (warm-started) call it
    with the same arguments, only their values differ."""
    jac = identification_jacobian(manipulator, params, data.actuators, measurement, columns, configurations, newton)
    weights = measurement.weights[None, :] * data.row_weights[:, None]
    residual = ((data.measured - jac.prediction) * weights).reshape(-1)
    jacobian = (jac.jacobian * weights[:, :, None]).reshape(residual.shape[0], -1)
    return jacobian, residual, jnp.all(jac.converged), jac.configuration


def _raw_rows(manipulator, measurement, data, columns, params, configurations):
    """The weighted rows of ``data`` at ``params`` over the flat indices ``columns``, forward
    kinematics from the home configurations (``configurations`` None, ``COLD_START_NEWTON``)
    or warm-started (``WARM_START_NEWTON``): the Jacobian program, called the same way by a
    problem's start and by every linearisation."""
    if configurations is None:
        configurations, newton = _home_configurations(manipulator, data.actuators.shape[-2]), COLD_START_NEWTON
    else:
        newton = WARM_START_NEWTON
    return _weighted_rows(manipulator, measurement, data, params, columns, configurations, newton)


def _identified_columns(jacobian, identified, columns, column_mask):
    """The identified columns of a Jacobian over ``columns`` (both ascending tuples), masked."""
    if identified != columns:
        jacobian = jacobian[:, np.searchsorted(np.asarray(columns), np.asarray(identified))]
    return jacobian * column_mask


def _with_prior_rows(jacobian, residual, x, prior_rows, datum_rows=None):
    """The linearisation with the prior's rows ``diag(prior_rows) x ~= 0`` and the datum's
    ``datum_rows x = 0`` appended (either may be None)."""
    if prior_rows is not None:
        jacobian, residual = jnp.concatenate([jacobian, jnp.diag(prior_rows)]), jnp.concatenate([residual, -prior_rows * x])
    if datum_rows is not None:
        jacobian, residual = jnp.concatenate([jacobian, datum_rows]), jnp.concatenate([residual, -datum_rows @ x])
    return jacobian, residual


def _start_of(manipulator, measurement, data, identified, columns, start, reference, prior_precision, column_mask):
    """``(x_start (n,), column scale D (n,), datum rows (k, n) or None, the Linearisation at
    the start)`` of a problem (see :class:`CalibrationProblem`): the Jacobian program, then one
    small program."""
    rows = _raw_rows(manipulator, measurement, data, columns, start, None)
    return _start_from_rows(manipulator, identified, columns, start, reference, prior_precision, column_mask, *rows)


@program
def _start_from_rows(manipulator, identified, columns, start, reference, prior_precision, column_mask, jacobian,
                     residual, ok, configurations):
    jacobian = _identified_columns(jacobian, identified, columns, column_mask)
    norms = jnp.linalg.norm(jacobian, axis=0)
    # A column with no effect at the start keeps the largest norm as its scale, so that it
    # stays at rounding level instead of being blown up to a unit column of noise.
    largest = jnp.max(norms)
    column_scale = jnp.where(norms > RANK_RTOL * largest, norms, largest)
    index = np.asarray(identified)
    start_flat, _ = flatten_parameters(start)
    reference_flat, _ = flatten_parameters(reference)
    x = column_scale * (start_flat[index] - reference_flat[index])
    datum_rows = datum_constraints(manipulator, identified, reference, jacobian / column_scale, column_scale)
    prior_rows = None if prior_precision is None else prior_precision[index] / column_scale
    jacobian, residual = _with_prior_rows(jacobian / column_scale, residual, x, prior_rows, datum_rows)
    return x, column_scale, datum_rows, Linearisation(jacobian * column_mask, residual, ok, configurations)


class CalibrationProblem(eqx.Module):
    """An identification problem (see the module docstring).

    **Arguments:**

    - `manipulator`, `measurement`: the model and what was measured.
    - `data`: a :class:`jaxcal.CalibrationData` with ``measurement.dof`` measured columns.
    - `identified`: ``"complete"`` (the 6-DOF base set of the complete model, as in the
      reference study; the default; for an instrument other than a pose measurement, its own
      base set), ``"measured"`` (the base set of this measurement), or a sequence of
      parameter names or flat indices.
    - `start`: where the iteration starts (parameters pytree); the reference by default.
    - `reference`: what regularisation pulls towards and the value of every parameter not
      identified; ``start`` by default, or the nominal parameters when neither is given.
      ``start`` may differ from it only in identified parameters.
    - `second_stage`: the larger set a second stage identifies, from the first stage's result
      (see :func:`jaxcal.second_stage`): ``"auto"`` (the default) takes, for a named
      ``identified``, the generic base set that keeps it
      (:func:`jaxcal.internal.resolve_second_stage`; none for models whose nominal geometry hides
      nothing), and none for a set given by names or indices; or a tuple of flat indices
      containing ``identified``, or ``()``.
    - `robust`: None (least squares, the default), ``"huber"``, ``"tukey"`` or a
      :class:`jaxcal.RobustLoss`: poses re-weighted from their residuals (see
      :mod:`jaxcal._identification.robust`).
    - `prior`: None (the default), a mapping parameter name -> standard deviation (SI units),
      or an (n_params,) array of stds (``inf``: no prior), e.g. from
      :func:`jaxcal.internal.prior_standard_deviations`: tolerances about the reference, MAP (see
      :mod:`jaxcal._identification.prior`).
    - `column_mask`: (n,) a 0 or 1 per identified parameter (all 1 by default). A 0 makes the
      data blind to that parameter (its Jacobian column is zero): TSVD and ridge keep it at its
      reference value. The first stage of :func:`jaxcal.second_stage` is posed this way in the
      second stage's coordinates, so that both stages share their compiled programs.

    The manipulator and the measurement are static (hashable design values), so a problem
    passes through ``jax.jit`` and ``jax.vmap`` as its arrays alone.

    Building a problem evaluates the Jacobian once, at the start (for the column scale); that
    linearisation is kept (``initial``) and is the first step of every identification of the
    problem, so a sweep over solvers computes it once for the whole grid.

    Where the identified set holds :attr:`~jaxcal.AbstractManipulator.gauge_parameters` (the
    instrument transform and target point of :class:`jaxcal.MeasurementFrames`), the freedoms
    they duplicate are fixed by datum rows appended to every linearisation (``datum_rows``; see
    :mod:`jaxcal._identification.frames`).

    **Fields:** `manipulator`, `measurement`, `data`, `identified` (ascending tuple of flat
    indices), `second_stage` (tuple, possibly empty), `reference`, `start` ((n,)
    coordinates), `column_scale` ((n,) D), `initial` (the :class:`Linearisation` at the start),
    `robust` (a :class:`jaxcal.RobustLoss` or None), `prior_precision` ((n_params,) ``1 /
    sigma`` of every flat parameter, 0 where it has no prior, or None), `datum_rows` ((k, n)
    or None), `column_mask` ((n,)).
    """

    manipulator: AbstractManipulator = eqx.field(static=True)
    measurement: AbstractMeasurement = eqx.field(static=True)
    data: CalibrationData
    identified: tuple = eqx.field(static=True)
    second_stage: tuple = eqx.field(static=True)
    reference: AbstractParameters
    start: jax.Array
    column_scale: jax.Array
    initial: Linearisation
    robust: RobustLoss = eqx.field(static=True)
    prior_precision: jax.Array
    datum_rows: jax.Array
    column_mask: jax.Array

    def __init__(
        self,
        manipulator: AbstractManipulator,
        measurement: AbstractMeasurement,
        data: CalibrationData,
        identified="complete",
        start: AbstractParameters = None,
        reference: AbstractParameters = None,
        second_stage="auto",
        robust=None,
        prior=None,
        column_mask=None,
    ):
        require_float64()
        if not isinstance(manipulator, AbstractManipulator):
            raise JaxcalInputError(f"manipulator must be an AbstractManipulator, got {type(manipulator).__name__}")
        check_instrument(manipulator, measurement)
        if not isinstance(data, CalibrationData):
            raise JaxcalInputError(f"data must be a jaxcal.CalibrationData, got {type(data).__name__}")
        _check_data(manipulator, measurement, data)
        self.identified = resolve_identified(manipulator, measurement, identified)
        if isinstance(second_stage, str):
            if second_stage != "auto":
                raise JaxcalInputError(f"second_stage must be 'auto', a tuple of flat indices or (), got {second_stage!r}")
            second_stage = resolve_second_stage(manipulator, measurement, identified)
        second_stage = tuple(int(i) for i in second_stage)
        if second_stage and not set(self.identified) < set(second_stage):
            raise JaxcalInputError("second_stage must contain every identified parameter, and more")
        self.second_stage = tuple(sorted(second_stage))
        if reference is None:
            reference = start if start is not None else nominal_parameters_of(manipulator)
        if start is None:
            start = reference
        start_flat, reference_flat = host_flat(start), host_flat(reference)
        if not isinstance(start_flat, jax.core.Tracer) and not isinstance(reference_flat, jax.core.Tracer):
            index = np.asarray(self.identified)
            outside = np.ones(reference_flat.shape[0], bool)
            outside[index] = False
            moved = np.flatnonzero(outside & (start_flat != reference_flat))
            if moved.size:
                name = parameter_names(reference)[int(moved[0])]
                raise JaxcalInputError(
                    f"start differs from the reference in {name!r}, which is not identified"
                )
        self.manipulator, self.measurement, self.data, self.reference = manipulator, measurement, data, reference
        self.robust = check_robust(robust)
        self.prior_precision = prior_precision(reference, prior)
        if column_mask is None:
            column_mask = np.ones(len(self.identified))
        if isinstance(column_mask, jax.core.Tracer):
            self.column_mask = column_mask
        else:
            column_mask = np.asarray(column_mask, dtype=np.float64)
            if column_mask.shape != (len(self.identified),) or not np.all((column_mask == 0) | (column_mask == 1)):
                raise JaxcalInputError(
                    f"column_mask must hold one 0 or 1 per identified parameter, shape ({len(self.identified)},)"
                )
            self.column_mask = device_array(column_mask)
        self.start, self.column_scale, self.datum_rows, self.initial = _start_of(
            manipulator, measurement, data, self.identified, self.jacobian_columns, start, reference,
            self.prior_precision, self.column_mask,
        )

    def _prior_rows(self):
        """(n,) ``1 / (D sigma)`` of the identified coordinates, or None without a prior."""
        if self.prior_precision is None:
            return None
        return self.prior_precision[jnp.asarray(self.identified)] / self.column_scale

    # The crossing between the parameters pytree and the identified coordinates.

    # Each is one compiled program where it is called outside jit (inlined inside one).
    @program
    def parameters(self, x) -> AbstractParameters:
        """The parameters pytree at the coordinates ``x`` (n,)."""
        flat, unflatten = flatten_parameters(self.reference)
        return unflatten(flat.at[jnp.asarray(self.identified)].add(x / self.column_scale))

    @program
    def coordinates(self, params: AbstractParameters):
        """The coordinates ``x`` (n,) of a parameters pytree (its identified entries)."""
        flat, _ = flatten_parameters(params)
        reference, _ = flatten_parameters(self.reference)
        index = jnp.asarray(self.identified)
        return self.column_scale * (flat[index] - reference[index])

    def linearise(self, x, configurations=None) -> Linearisation:
        """The weighted problem linearised at ``x``, forward kinematics warm-started from
        ``configurations`` (N, n_configuration) (the home configuration by default). Three
        compiled programs outside jit (the parameters at ``x``, the problem's Jacobian program
        that its start ran, the scaled rows), inlined inside one."""
        return self._linearisation(x, self.rows_at(self.parameters(x), configurations))

    def rows_at(self, params, configurations=None):
        """The raw weighted rows at ``params``: ``(jacobian (m, len(jacobian_columns)), residual
        (m,), converged, configurations)``, from the problem's Jacobian program (forward
        kinematics warm-started from ``configurations``, or from home)."""
        return _raw_rows(self.manipulator, self.measurement, self.data, self.jacobian_columns, params, configurations)

    def linearisation_from_rows(self, x, rows) -> Linearisation:
        """The :class:`Linearisation` at ``x`` from :meth:`rows_at` at ``parameters(x)``: the
        identified columns, masked and scaled, with the prior's and the datum's rows."""
        jacobian, residual, ok, solved = rows
        jacobian = _identified_columns(jacobian, self.identified, self.jacobian_columns, self.column_mask)
        jacobian, residual = _with_prior_rows(jacobian / self.column_scale, residual, x, self._prior_rows(), self.datum_rows)
        return Linearisation(jacobian * self.column_mask, residual, ok, solved)

    @program
    def _linearisation(self, x, rows) -> Linearisation:
        return self.linearisation_from_rows(x, rows)

    @property
    def jacobian_columns(self) -> tuple:
        """The flat indices the problem's Jacobian program differentiates with respect to: the
        second stage's set where there is one (both stages then share that program), the
        identified set otherwise."""
        return self.second_stage or self.identified

    # Bookkeeping.

    @property
    def n_identified(self) -> int:
        return len(self.identified)

    @property
    def identified_names(self) -> list:
        names = parameter_names(self.reference)
        return [names[i] for i in self.identified]

    @property
    def identified_units(self) -> list:
        units = parameter_units(self.reference)
        return [units[i] for i in self.identified]

    @property
    def n_rows(self):
        """Measured rows of nonzero weight, ``dof`` per pose of positive weight, and one per
        datum constraint (each fixes one freedom, as a measurement would)."""
        return _n_rows(self.measurement.dof, self.data.row_weights, self.datum_rows)

    def with_data(self, data: CalibrationData) -> "CalibrationProblem":
        """The same problem (identified sets, reference, start) on other data."""
        return CalibrationProblem(
            self.manipulator, self.measurement, data, self.identified, self.parameters(self.start), self.reference,
            self.second_stage, self.robust, self.prior_std, self.column_mask,
        )

    @property
    def prior_std(self):
        """(n_params,) prior std of every flat parameter (``inf``: none), or None."""
        return None if self.prior_precision is None else 1.0 / self.prior_precision

    def numerical_rank(self):
        """Rank of the first linearisation (singular values above ``RANK_RTOL`` times the
        largest): how many directions of the identified set the data can see from the start."""
        return _numerical_rank(self.initial.jacobian)


@program
def _n_rows(dof: int, row_weights, datum_rows):
    datum = 0 if datum_rows is None else datum_rows.shape[-2]
    return dof * jnp.sum(row_weights > 0, axis=-1) + datum


@program
def _numerical_rank(jacobian):
    s = jnp.linalg.svd(jacobian, compute_uv=False)
    return jnp.sum(s > RANK_RTOL * s[..., :1], axis=-1, dtype=jnp.int32)
