"""One case of the study: a manipulator under one measurement, identified by LS, RE and TSVD."""

import zlib
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._evaluation.output_errors import OutputErrorStatistics
from .._identification.identifiability import IdentifiabilityReport, identifiability
from .._calibration.identify import IdentificationResult, status_names
from .._identification.jacobian import identification_jacobian
from .._kinematics.kinematics import inverse_kinematics, sample_tasks, task_grid
from .._kinematics.manipulator import nominal_parameters_of
from .._measurement.measurement import Measurement
from .._calibration.methods import DEFAULT_RULE
from .._kinematics.parameters import AbstractParameters, parameter_names
from .._identification.problem import CalibrationProblem
from .._measurement.simulation import perturb_parameters, simulate_measurements
from ._comparison import MethodComparison, compare_methods
from .._core.seeds import key_from_seed


def case_key(seed: int, model: str):
    """The PRNG key of a model's first realisation: one real machine per model and
    realisation, measured under 6 and 5 DOF."""
    return jax.random.fold_in(key_from_seed(seed), zlib.crc32(model.encode()))


def trial_keys(seed: int, model: str, trials: int):
    """(trials, 2) PRNG keys of a model's realisations; the first is :func:`case_key`'s."""
    key = case_key(seed, model)
    return jnp.stack([key] + [jax.random.fold_in(key, t) for t in range(1, trials)])


def study_measurement(manipulator, dof: int, settings) -> Measurement:
    """The measurement of a case: ``dof`` components at the model's measurement point, with the
    settings' noise."""
    return Measurement(
        dof=dof, position_std=settings.position_std, orientation_std=settings.orientation_std,
        tool_point=manipulator.measurement_point,
    )


def realisation(manipulator, measurement, settings, key):
    """``(true parameters, data, ok)`` of the realisation ``key``: the real machine (the key's
    errors, the same for every DOF) and its noisy measurements under ``measurement`` (the
    poses and noise depend on the DOF). Jit- and vmap-compatible."""
    error_key, data_key = jax.random.split(key)
    true = perturb_parameters(nominal_parameters_of(manipulator), error_key, settings.length_error, settings.angle_error)
    data, ok = simulate_measurements(
        manipulator, true, measurement, jax.random.fold_in(data_key, measurement.dof), settings.n_poses
    )
    return true, data, ok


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

    def has_result(self, method: str) -> bool:
        """The method's identification converged and its model reached every target: its
        errors are a result (a failed run's best iterate, or a maximum over the targets
        reached, is not)."""
        return self.status(method) == "converged" and int(self.results[method].errors.n_failed) == 0


def run_case(manipulator, dof: int, settings, progress=None, key=None, spectra: bool = True) -> StudyCase:
    """Simulate, identify (LS, RE and TSVD over their grids) and evaluate one case: the
    realisation ``key`` (the model's first, :func:`case_key`, by default); ``progress`` (a
    function of one message) hears of each stage; ``spectra``: also the singular values of
    the nominal model's Jacobian (for the figures)."""
    progress = progress or (lambda message: None)
    measurement = study_measurement(manipulator, dof, settings)
    key = case_key(settings.seed, manipulator.name) if key is None else key
    nominal = nominal_parameters_of(manipulator)
    true, data, ok = realisation(manipulator, measurement, settings, key)
    if not bool(ok):
        raise RuntimeError(f"{manipulator.name}: the simulated machine missed a pose")
    targets = task_grid(manipulator, settings.points_for(manipulator))
    problem = CalibrationProblem(manipulator, measurement, data, "complete")
    stages = f" (first stage on {problem.n_identified}, then {len(problem.second_stage)})" if problem.second_stage else ""
    progress(
        f"{manipulator.name}, {dof}-DOF: LS, RE over {settings.ridge_grid_size} mu and TSVD over every k"
        f"{stages} (each also on the holdout poses), one vmapped identification"
    )
    comparison = compare_methods(
        problem, true, targets, ridge_grid_size=settings.ridge_grid_size, chunk_size=settings.chunk_size,
        max_iterations=settings.max_iterations,
    )
    results = {"ls": MethodResult("ls", None, comparison.least_squares, comparison.least_squares_errors)}
    for method in ("re", "tsvd"):
        grid = comparison.grids[method]
        outcome = grid.rules[DEFAULT_RULE]
        identification, errors = grid.at(outcome.index)
        results[method] = MethodResult(method, outcome.value, identification, errors)

    if not spectra:
        return StudyCase(manipulator.name, dof, measurement, true, comparison.problem, targets, comparison, results,
                         None, None)
    # Singular values of the identification Jacobian at the nominal geometry (complete set),
    # under this measurement and under 6-DOF measurement of the same poses.
    progress(f"{manipulator.name}, {dof}-DOF: singular value spectra")
    tasks = sample_tasks(manipulator, jax.random.fold_in(key, 99), settings.n_poses)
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
        problem=comparison.problem,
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

