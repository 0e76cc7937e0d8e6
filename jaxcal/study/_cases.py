"""One case of the study: a manipulator under one measurement, identified by LS, RE and TSVD."""

import zlib

import jax
import jax.numpy as jnp
import numpy as np

from .._calibration import compare_methods, default_grid, resolve_base
from .._identifiability import identifiability
from .._identification import STATUS_NAMES
from .._jacobian import identification_jacobian
from .._kinematics import inverse_kinematics, sample_tasks, task_grid
from .._manipulator import parameter_names
from .._measurement import Measurement
from .._parameter_choice import RULES
from .._simulation import perturb_parameters, simulate_measurements

#: The rule whose choice a case reports as "the" RE / TSVD result.
DEFAULT_RULE = "gcv"


def case_key(seed: int, model: str):
    """The PRNG key of a model's case: one real machine per model, measured under 6 and 5 DOF."""
    return jax.random.fold_in(jax.random.PRNGKey(seed), zlib.crc32(model.encode()))


def _without_ok(statistics: dict) -> dict:
    return {k: v for k, v in statistics.items() if k != "all_targets_ok"}


def run_case(manipulator, dof: int, settings, progress=lambda message: None) -> dict:
    """Simulate, identify (LS, RE and TSVD over their grids) and evaluate one case."""
    measurement = Measurement(
        dof=dof,
        position_std=settings.position_std,
        orientation_std=settings.orientation_std,
        tool_point=manipulator.measurement_point,
    )
    error_key, data_key = jax.random.split(case_key(settings.seed, manipulator.name))
    nominal = manipulator.nominal_parameters()
    true = perturb_parameters(nominal, error_key, settings.length_error, settings.angle_error)
    data, ok = simulate_measurements(
        manipulator, true, measurement, jax.random.fold_in(data_key, dof), settings.n_poses
    )
    if not bool(ok):
        raise RuntimeError(f"{manipulator.name}: the simulated machine missed a pose")
    targets = task_grid(manipulator, settings.points_for(manipulator.name))
    base = resolve_base(manipulator, measurement, "complete")
    grids = {m: np.asarray(default_grid(m, len(base), settings.ridge_grid_size)) for m in ("re", "tsvd")}
    progress(
        f"{manipulator.name}, {dof}-DOF: LS, RE over {grids['re'].size} mu and TSVD over "
        f"{grids['tsvd'].size} k (each also on the holdout poses), one vmapped identification"
    )
    comparison = compare_methods(
        manipulator, measurement, data, true, base, targets, grids, max_iterations=settings.max_iterations
    )
    results = {"ls": {**comparison["ls"], "parameter": None, "errors": _without_ok(comparison["ls"]["errors"])}}
    for method in ("re", "tsvd"):
        report = comparison[method]
        index = report[DEFAULT_RULE]["index"]
        results[method] = {
            "identification": jax.tree_util.tree_map(lambda a: a[index], report["sweep"]),
            "parameter": report[DEFAULT_RULE]["value"],
            "errors": {k: float(v[index]) for k, v in _without_ok(report["errors"]).items()},
            "comparison": report,
        }

    # Singular values of the identification Jacobian at the nominal geometry (complete set),
    # under this measurement and under 6-DOF measurement of the same poses.
    progress(f"{manipulator.name}, {dof}-DOF: singular value spectra")
    tasks = sample_tasks(manipulator, jax.random.fold_in(data_key, 99), settings.n_poses)
    q = inverse_kinematics(manipulator, nominal, tasks).actuators
    six = Measurement(dof=6, tool_point=manipulator.measurement_point)
    jac6 = identification_jacobian(manipulator, nominal, q, six)
    report6 = identifiability(jac6.weighted(six), parameter_names(nominal))
    components = list(six.components.index(c) for c in measurement.components)
    rows = jac6.jacobian[:, jnp.asarray(components), :] * measurement.weights[None, :, None]
    report = identifiability(rows.reshape(-1, rows.shape[-1]), parameter_names(nominal))
    return {
        "model": manipulator.name,
        "dof": dof,
        "measurement": measurement,
        "true": true,
        "data": data,
        "targets": targets,
        "base": base,
        "before": _without_ok(comparison["before"]),
        "results": results,
        "identifiability": report,
        "six_dof_identifiability": report6,
        "status": {m: STATUS_NAMES[int(r["identification"].status)] for m, r in results.items()},
        "rules": {
            m: {rule: results[m]["comparison"][rule] for rule in RULES} for m in ("re", "tsvd")
        },
    }


def chosen_solver_result(case: dict, method: str):
    """The identification the case reports for ``method``."""
    return case["results"][method]["identification"]


def acceptable_range(case: dict, method: str, tolerance: float = 1.5) -> dict:
    """How wide the acceptable range of the method's parameter is: the grid values whose true
    maximum position error is within ``tolerance`` times the optimum."""
    comparison = case["results"][method]["comparison"]
    errors, grid = comparison["max_position_error"], comparison["grid"]
    good = errors <= tolerance * comparison["optimum"]["error"]
    values = grid[good]
    if method == "re":
        width = float(np.log10(values.max()) - np.log10(values.min())) if values.size else 0.0
        return {"count": int(good.sum()), "of": int(grid.size), "decades": width,
                "lowest": float(values.min()), "highest": float(values.max())}
    return {"count": int(good.sum()), "of": int(grid.size),
            "lowest": int(values.min()), "highest": int(values.max())}


