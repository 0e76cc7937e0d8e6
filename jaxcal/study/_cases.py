"""One case of the study: a manipulator under one measurement, identified by LS, RE and TSVD."""

import zlib
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._evaluation import OutputErrorStatistics
from .._identifiability import IdentifiabilityReport, identifiability
from .._identification import IdentificationResult, status_names
from .._jacobian import identification_jacobian
from .._kinematics import inverse_kinematics, sample_tasks, task_grid
from .._measurement import Measurement
from .._methods import DEFAULT_RULE, default_grid
from .._parameters import AbstractParameters, parameter_names
from .._problem import CalibrationProblem
from .._simulation import perturb_parameters, simulate_measurements
from ._comparison import MethodComparison, compare_methods


def case_key(seed: int, model: str):
    """The PRNG key of a model's case: one real machine per model, measured under 6 and 5 DOF."""
    return jax.random.fold_in(jax.random.PRNGKey(seed), zlib.crc32(model.encode()))


class MethodResult(eqx.Module):
    """The result a case reports for one method: the identification (for RE and TSVD, the
    grid entry the default rule chose), its parameter and its output errors."""

    method: str = eqx.field(static=True)
    parameter: object = eqx.field(static=True)
    identification: IdentificationResult
    errors: OutputErrorStatistics

    @property
    def status(self) -> str:
        return str(status_names(self.identification.status))


class StudyCase(eqx.Module):
    """Everything one case produced (see :func:`run_case`)."""

    model: str = eqx.field(static=True)
    dof: int = eqx.field(static=True)
    measurement: Measurement
    true: AbstractParameters
    problem: CalibrationProblem
    targets: jax.Array
    comparison: MethodComparison
    results: dict
    identifiability: IdentifiabilityReport
    six_dof_identifiability: IdentifiabilityReport

    @property
    def before(self) -> OutputErrorStatistics:
        return self.comparison.before

    @property
    def identified(self) -> tuple:
        return self.problem.identified

    def status(self, method: str) -> str:
        return self.results[method].status


def run_case(manipulator, dof: int, settings, progress=None) -> StudyCase:
    """Simulate, identify (LS, RE and TSVD over their grids) and evaluate one case;
    ``progress`` (a function of one message) hears of each stage."""
    progress = progress or (lambda message: None)
    measurement = Measurement(
        dof=dof,
        position_std=settings.position_std,
        orientation_std=settings.orientation_std,
        tool_point=manipulator.measurement_point,
    )
    error_key, data_key = jax.random.split(case_key(settings.seed, manipulator.name))
    nominal = manipulator.nominal_parameters()
    true = perturb_parameters(nominal, error_key, settings.length_error, settings.angle_error)
    data, ok = simulate_measurements(manipulator, true, measurement, jax.random.fold_in(data_key, dof), settings.n_poses)
    if not bool(ok):
        raise RuntimeError(f"{manipulator.name}: the simulated machine missed a pose")
    targets = task_grid(manipulator, settings.points_for(manipulator.name))
    problem = CalibrationProblem(manipulator, measurement, data, "complete")
    grids = {m: np.asarray(default_grid(m, problem.n_identified, settings.ridge_grid_size)) for m in ("re", "tsvd")}
    progress(
        f"{manipulator.name}, {dof}-DOF: LS, RE over {grids['re'].size} mu and TSVD over "
        f"{grids['tsvd'].size} k (each also on the holdout poses), one vmapped identification"
    )
    comparison = compare_methods(problem, true, targets, grids, max_iterations=settings.max_iterations)
    results = {"ls": MethodResult("ls", None, comparison.least_squares, comparison.least_squares_errors)}
    for method in ("re", "tsvd"):
        grid = comparison.grids[method]
        outcome = grid.rules[DEFAULT_RULE]
        identification, errors = grid.at(outcome.index)
        results[method] = MethodResult(method, outcome.value, identification, errors)

    # Singular values of the identification Jacobian at the nominal geometry (complete set),
    # under this measurement and under 6-DOF measurement of the same poses.
    progress(f"{manipulator.name}, {dof}-DOF: singular value spectra")
    tasks = sample_tasks(manipulator, jax.random.fold_in(data_key, 99), settings.n_poses)
    q = inverse_kinematics(manipulator, nominal, tasks).actuators
    six = Measurement(dof=6, tool_point=manipulator.measurement_point)
    jac6 = identification_jacobian(manipulator, nominal, q, six)
    report6 = identifiability(jac6.weighted(six), parameter_names(nominal))
    components = [six.components.index(c) for c in measurement.components]
    rows = jac6.jacobian[:, jnp.asarray(components), :] * measurement.weights[None, :, None]
    report = identifiability(rows.reshape(-1, rows.shape[-1]), parameter_names(nominal))
    return StudyCase(
        model=manipulator.name,
        dof=dof,
        measurement=measurement,
        true=true,
        problem=problem,
        targets=targets,
        comparison=comparison,
        results=results,
        identifiability=report,
        six_dof_identifiability=report6,
    )


class AcceptableRange(NamedTuple):
    """The grid values of a method whose true maximum position error is within a tolerance
    of the grid optimum: how many (``count`` of ``of``), the lowest and highest, and for ridge
    the width in decades of mu."""

    count: int
    of: int
    lowest: object
    highest: object
    decades: object = None


def acceptable_range(case: StudyCase, method: str, tolerance: float = 1.5) -> AcceptableRange:
    """How wide the acceptable range of the method's parameter is (see :class:`AcceptableRange`)."""
    grid = case.comparison.grids[method]
    good = grid.max_position_error <= tolerance * grid.optimum_error
    values = grid.grid[good]
    if method == "re":
        width = float(np.log10(values.max()) - np.log10(values.min())) if values.size else 0.0
        return AcceptableRange(int(good.sum()), int(grid.grid.size), float(values.min()), float(values.max()), width)
    return AcceptableRange(int(good.sum()), int(grid.grid.size), int(values.min()), int(values.max()))

