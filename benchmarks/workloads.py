"""The workloads of issue 5, each timed for jaxcal and for the NumPy/SciPy baseline.

All on the 3-PRS (36 complete parameters; the 33 of the complete model's 6-DOF base set are
identified, as jaxcal does by default), poses drawn uniformly over the output range and
reached by the nominal inverse kinematics, measurements of a "real" machine (nominal + 0.1 mm
/ 1 mrad errors, 5 um / 2e-5 rad noise) simulated by jaxcal and handed to both sides as
arrays. Times in s, memory in bytes.

- W1: the identification Jacobian (6-DOF at the spindle nose, all 36 columns) at N poses:
  ``jax.jacfwd`` (jaxcal) against central finite differences, and their largest deviation
  relative to ``max |J|``.
- W2: one identification, TSVD, exactly ``iterations`` updates, N poses, 5-DOF.
- W3: a sweep over ``grid`` log-spaced ridge parameters in ``[1e-14, 1e2]``, exactly
  ``iterations`` updates each, N poses, 5-DOF: jaxcal's vmapped ``sweep`` against the baseline
  looping over the grid, and the floor, ``grid * iterations`` LAPACK SVDs of the same
  (N * 5, 33) shape in NumPy.
- W4: scaling: W1 against N, W3 against the grid size.
- W5: design studies (issue 12; jaxcal only, no baseline computes them): a measurement plan
  optimised with optax (``design_poses`` poses, ``design_steps`` projected Adam steps from the
  exchange plan and ``design_starts`` random starts in one compiled call, 5-DOF, the 343
  targets of the output range), and the cost of the gradient of an index with respect to the poses (and of the
  predicted error with respect to the design dimensions) against the index itself.

"Exactly ``iterations`` updates": ``step_tolerance=0`` and ``divergence_factor=inf``, so no
run stops early; the results record that every one made them.
"""

import dataclasses
import hashlib
import importlib.metadata
import inspect
import math
import os
import platform
import statistics
import subprocess
import time

import jax
import jax.numpy as jnp
import numpy as np
import scipy

import jaxcal
from jaxcal._calibration import solvers as solvers_module

# float64, and one XLA pool thread as jaxcal.internal.limit_threads() sets it (jaxlib 0.10.2's
# batched LAPACK kernels deadlock on a larger pool); the OpenBLAS threads are --blas-threads'.
os.environ.setdefault("NPROC", "1")
jaxcal.configure()

from . import baseline, blas_threads
from .timing import compiled_memory, measure, python_allocation_peak

MODEL = "3prs"


@dataclasses.dataclass(frozen=True)
class Settings:
    """Sizes of the workloads (the default run; :data:`QUICK` is the small one).

    - `jacobian_poses`: N of W1.
    - `poses`: N of W2 and W3.
    - `iterations`: updates per identification (W2, W3).
    - `truncation_rank`: k of W2's TSVD.
    - `grid`: number of ridge parameters of W3.
    - `scaling_poses`, `scaling_grid`: the extra points of W4 (W1's and W3's are reused).
    - `repeats`: timed calls per measurement after the first; `sweep_repeats` for W3/W4's;
      `min_timed_s`: more timed calls, up to 200, until they add up to this many seconds.
    - `baseline_budget_s`: the most W3's baseline may take; beyond, it runs an evenly spaced
      subset of the grid and the total is extrapolated (every grid point does the same work).
    - `profile`: also time the pieces (forward kinematics, batched Jacobian, batched SVD) that
      say where the time goes.
    - `design_poses`, `design_steps`, `design_starts`: W5's plan optimisation;
      `design_criteria` the criteria it is timed for, `gradient_criteria` those whose gradient
      is timed against their value; `design_points_per_axis` the target grid (None: the
      default, 7 per axis).
    - `seed`: of the poses, errors and noise.
    """

    jacobian_poses: tuple = (50, 200, 1000)
    poses: int = 200
    iterations: int = 10
    truncation_rank: int = 26
    grid: int = 64
    scaling_poses: tuple = (50, 100, 200, 500, 1000)
    scaling_grid: tuple = (1, 4, 16, 64)
    repeats: int = 5
    sweep_repeats: int = 3
    min_timed_s: float = 0.5
    baseline_budget_s: float = 120.0
    profile: bool = True
    design_poses: int = 30
    design_steps: int = 200
    design_starts: int = 8
    design_criteria: tuple = ("o1", "error")
    gradient_criteria: tuple = ("o1", "d", "error")
    design_points_per_axis: int = None
    seed: int = 0


QUICK = Settings(
    jacobian_poses=(20,),
    poses=20,
    iterations=3,
    truncation_rank=20,
    grid=4,
    scaling_poses=(10, 20),
    scaling_grid=(2, 4),
    repeats=2,
    sweep_repeats=2,
    min_timed_s=0.0,
    baseline_budget_s=2.0,
    profile=False,
    design_poses=8,
    design_steps=3,
    design_starts=2,
    design_criteria=("o1",),
    gradient_criteria=("o1",),
    design_points_per_axis=2,
)


def fixed_iterations(iterations: int) -> dict:
    """Options of ``jaxcal.identify`` that make it run exactly ``iterations`` updates."""
    return {"max_iterations": iterations, "step_tolerance": 0.0, "divergence_factor": math.inf}


def jaxcal_source() -> dict:
    """The git commit of the jaxcal measured and whether (and how: a hash of the diff) its
    working tree differs from it; empty where git cannot tell."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(jaxcal.__file__)))

    def git(*args):
        done = subprocess.run(
            ["git", "-C", root, *args], capture_output=True, text=True, check=True
        )
        return done.stdout

    try:
        commit, diff = git("rev-parse", "HEAD").strip(), git("diff", "HEAD", "--", "jaxcal")
    except (OSError, subprocess.SubprocessError):
        return {}
    return {
        "commit": commit,
        "jaxcal_modified": bool(diff),
        "jaxcal_diff_sha1": hashlib.sha1(diff.encode()).hexdigest() if diff else None,
    }


def machine() -> dict:
    """The machine and software the run used."""
    model = None
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            model = next(
                (
                    line.split(":", 1)[1].strip()
                    for line in cpuinfo
                    if line.startswith("model name")
                ),
                None,
            )
    except OSError:
        pass
    return {
        "cpu_count": os.cpu_count(),
        "cpu_model": model or platform.processor(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "jaxlib": importlib.metadata.version("jaxlib"),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "jax_devices": [str(d) for d in jax.devices()],
        "openblas_threads": blas_threads.report(),
        "load_average_at_start": os.getloadavg(),
        "jaxcal_source": jaxcal_source(),
    }


# The problems, built once per size.


def _robot():
    return jaxcal.get_model(MODEL)


def _measurement(robot, dof):
    return jaxcal.Measurement(dof=dof, tool_point=robot.measurement_point)


def _baseline_measurement(measurement):
    return baseline.MeasurementModel(
        measurement.dof,
        measurement.tool_point,
        measurement.position_std,
        measurement.orientation_std,
    )


def jacobian_poses(n_poses: int, seed: int):
    """Actuator inputs (N, 3) of N poses over the output range (nominal inverse kinematics)."""
    robot = _robot()
    tasks = jaxcal.sample_tasks(robot, jax.random.PRNGKey(seed), n_poses)
    ik = jaxcal.inverse_kinematics(robot, robot.nominal_parameters(), tasks)
    assert bool(jnp.all(ik.converged & ik.within_stroke)), "inverse kinematics failed"
    return ik.actuators


def calibration_problem(n_poses: int, dof: int, seed: int):
    """``(measurement, data, true_params)``: simulated measurements of a perturbed machine."""
    robot = _robot()
    measurement = _measurement(robot, dof)
    true = jaxcal.perturb_parameters(robot.nominal_parameters(), jax.random.PRNGKey(seed + 1))
    data, ok = jaxcal.simulate_measurements(
        robot, true, measurement, jax.random.PRNGKey(seed + 2), n_poses
    )
    assert bool(ok), "simulation failed"
    return measurement, data, true


def _time(fn, settings: Settings, kind: str, repeats: int | None = None) -> dict:
    """:func:`benchmarks.timing.measure` with the repeats of ``settings``."""
    return measure(fn, repeats or settings.repeats, kind, settings.min_timed_s)


def _numbers(timing: dict) -> dict:
    """A timing without its output, for JSON."""
    return {k: v for k, v in timing.items() if k != "output"}


def _flat(params):
    return np.asarray(jaxcal.internal.flatten_parameters(params)[0])


# W1


def jacobian_case(n_poses: int, settings: Settings) -> dict:
    """W1 at one N: jacfwd and finite differences, timed, and their deviation."""
    robot = _robot()
    params = robot.nominal_parameters()
    measurement = _measurement(robot, 6)
    actuators = jacobian_poses(n_poses, settings.seed)
    q = np.asarray(actuators)
    flat = _flat(params)
    model = _baseline_measurement(measurement)
    ours = _time(
        lambda: jaxcal.identification_jacobian(robot, params, actuators, measurement),
        settings,
        "jax",
    )
    theirs = _time(lambda: baseline.finite_difference_jacobian(flat, q, model), settings, "numpy")
    exact = np.asarray(ours["output"].jacobian)
    approximate = theirs["output"][0]
    if settings.profile:
        ours["xla_memory"] = compiled_memory(
            lambda p, a: jaxcal.identification_jacobian(robot, p, a, measurement), params, actuators
        )
    case = {
        "n_poses": n_poses,
        "n_params": int(exact.shape[-1]),
        "jaxcal": _numbers(ours),
        "baseline": _numbers(theirs),
        "speedup": theirs["median_s"] / ours["median_s"],
        "fd_deviation_relative": float(np.max(np.abs(approximate - exact)) / np.max(np.abs(exact))),
        "all_converged": bool(np.all(ours["output"].converged))
        and bool(np.all(theirs["output"][2])),
    }
    if settings.profile:
        # How much of each is the forward kinematics alone (the Newton solves of the poses).
        fk = _time(lambda: jaxcal.forward_kinematics(robot, params, actuators), settings, "jax")
        fk_baseline = _time(lambda: baseline.forward_kinematics(flat, q), settings, "numpy")
        case["forward_kinematics"] = {"jaxcal": _numbers(fk), "baseline": _numbers(fk_baseline)}
    return case


def jacobian_workload(settings: Settings) -> dict:
    return {
        "description": "identification Jacobian, 3-PRS, 36 parameters, 6-DOF: jacfwd vs central FD",
        "cases": [jacobian_case(n, settings) for n in settings.jacobian_poses],
    }


# W2


def _identify(robot, measurement, data, solver, base, **options):
    """One identification as a user runs it: the problem (its first Jacobian) and the loop."""
    problem = jaxcal.CalibrationProblem(robot, measurement, data, base)
    return jaxcal.identify(problem, solver, **options)


def _sweep(robot, measurement, data, solvers, base, **options):
    """A sweep as a user runs it: the problem (its first Jacobian, shared by the grid) and the
    vmapped identifications."""
    return jaxcal.sweep(jaxcal.CalibrationProblem(robot, measurement, data, base), solvers, **options)


def identification_workload(settings: Settings) -> dict:
    """W2: one TSVD identification, exactly ``iterations`` updates."""
    robot = _robot()
    measurement, data, _ = calibration_problem(settings.poses, 5, settings.seed)
    base = jaxcal.internal.resolve_identified(robot, measurement, "complete")
    options = fixed_iterations(settings.iterations)
    solver = jaxcal.internal.make_solver("tsvd", settings.truncation_rank)
    flat0 = _flat(robot.nominal_parameters())
    q, measured = np.asarray(data.actuators), np.asarray(data.measured)
    model = _baseline_measurement(measurement)
    ours = _time(lambda: _identify(robot, measurement, data, solver, base, **options), settings, "jax")
    theirs = _time(
        lambda: baseline.identify(
            flat0, q, measured, model, "tsvd", settings.truncation_rank, base, **options
        ),
        settings,
        "numpy",
    )
    if settings.profile:
        ours["xla_memory"] = compiled_memory(
            lambda d, s: _identify(robot, measurement, d, s, base, **options), data, solver
        )
    identified, reference = _flat(ours["output"].params), theirs["output"].params
    return {
        "least_squares": least_squares_case(settings),
        "description": (
            f"one identification, TSVD k={settings.truncation_rank}, "
            f"{settings.iterations} iterations, "
            f"N={settings.poses}, 5-DOF, {len(base)} base parameters"
        ),
        "n_poses": settings.poses,
        "iterations": settings.iterations,
        "truncation_rank": settings.truncation_rank,
        "n_base": len(base),
        "jaxcal": _numbers(ours),
        "baseline": _numbers(theirs),
        "speedup": theirs["median_s"] / ours["median_s"],
        "jaxcal_iterations": int(ours["output"].iterations),
        "baseline_iterations": theirs["output"].iterations,
        "max_parameter_difference": float(np.max(np.abs(identified - reference))),
    }


def least_squares_case(settings: Settings) -> dict:
    """W2's companion: LS under 6-DOF, jaxcal's identify (its default stopping rules) against
    ``scipy.optimize.least_squares`` (Levenberg-Marquardt, finite-difference Jacobian)."""
    robot = _robot()
    measurement, data, _ = calibration_problem(settings.poses, 6, settings.seed)
    base = jaxcal.internal.resolve_identified(robot, measurement, "complete")
    flat0 = _flat(robot.nominal_parameters())
    q, measured = np.asarray(data.actuators), np.asarray(data.measured)
    model = _baseline_measurement(measurement)
    solver = jaxcal.internal.make_solver("ls")
    ours = _time(lambda: _identify(robot, measurement, data, solver, base), settings, "jax")
    theirs = _time(
        lambda: baseline.least_squares_lm(flat0, q, measured, model, base), settings, "numpy"
    )
    if settings.profile:
        ours["xla_memory"] = compiled_memory(lambda d: _identify(robot, measurement, d, solver, base), data)
    identified = _flat(ours["output"].params)
    params, result = theirs["output"]
    predicted = baseline.predict(identified, q, model)[0]
    return {
        "description": (
            f"LS, N={settings.poses}, 6-DOF: jaxcal identify vs scipy least_squares "
            "(LM, FD Jacobian)"
        ),
        "n_poses": settings.poses,
        "jaxcal": _numbers(ours),
        "baseline": _numbers(theirs),
        "speedup": theirs["median_s"] / ours["median_s"],
        "jaxcal_status": str(jaxcal.internal.status_names(ours["output"].status)),
        "jaxcal_iterations": int(ours["output"].iterations),
        "scipy_status": int(result.status),
        "scipy_residual_evaluations": int(result.residual_evaluations),
        "jaxcal_residual_norm": float(ours["output"].final_residual_norm),
        "scipy_residual_norm": float(np.linalg.norm(result.fun)),
        "max_parameter_difference": float(np.max(np.abs(params - identified))),
        "max_output_difference_m": float(
            np.max(np.abs(baseline.predict(params, q, model)[0] - predicted))
        ),
    }


# W3


def _sweep_problem(settings: Settings, grid_size: int):
    robot = _robot()
    measurement, data, _ = calibration_problem(settings.poses, 5, settings.seed)
    base = jaxcal.internal.resolve_identified(robot, measurement, "complete")
    mus = np.logspace(-14.0, 2.0, grid_size)
    return robot, measurement, data, base, mus


def time_sweep(settings: Settings, grid_size: int) -> dict:
    """jaxcal's vmapped sweep over ``grid_size`` ridge parameters, timed."""
    robot, measurement, data, base, mus = _sweep_problem(settings, grid_size)
    solvers = jaxcal.internal.Ridge(jnp.asarray(mus))
    options = fixed_iterations(settings.iterations)
    timing = _time(
        lambda: _sweep(robot, measurement, data, solvers, base, **options),
        settings,
        "jax",
        settings.sweep_repeats,
    )
    result = timing.pop("output")
    if settings.profile and grid_size == settings.grid:
        timing["xla_memory"] = compiled_memory(
            lambda d, s: _sweep(robot, measurement, d, s, base, **options), data, solvers
        )
    timing["all_ran_all_iterations"] = bool(
        np.all(np.asarray(result.iterations) == settings.iterations)
    )
    timing["statuses"] = sorted(set(jaxcal.internal.status_names(result.status).tolist()))
    return timing, result


def svd_floor(settings: Settings, grid_size: int, matrix) -> dict:
    """``grid_size * iterations`` NumPy SVDs of ``matrix``: the LAPACK work of the sweep."""
    count = grid_size * settings.iterations

    def svds():
        for _ in range(count):
            np.linalg.svd(matrix, full_matrices=False)

    timing = _numbers(_time(svds, settings, "numpy"))
    timing["svd_count"] = count
    timing["shape"] = list(matrix.shape)
    return timing


def qr_floor(settings: Settings, grid_size: int, matrix) -> dict:
    """``grid_size * iterations`` times what jaxcal's linear step now asks of LAPACK for
    ``matrix`` (m, n), in NumPy: a QR of ``[J | r]`` without Q (``mode="r"``) and the SVD of its
    (n, n) triangle. It gives the same singular values, ``V`` and ``U^T r`` as the SVD of
    ``J`` (which runs the same QR first and then forms ``U``); kept beside :func:`svd_floor`,
    which stays the target's floor."""
    count = grid_size * settings.iterations
    augmented = np.concatenate([matrix, np.ones((matrix.shape[0], 1))], axis=1)
    n = matrix.shape[1]

    def factorisations():
        for _ in range(count):
            triangle = np.linalg.qr(augmented, mode="r")
            np.linalg.svd(triangle[:n, :n])

    timing = _numbers(_time(factorisations, settings, "numpy"))
    timing["count"] = count
    timing["shape"] = list(augmented.shape)
    return timing


def _takes_warm_start() -> bool:
    """Whether this jaxcal's identification Jacobian takes Newton warm starts (newer ones do,
    and their identification warm-starts each iteration at the previous iterate's poses)."""
    return "initial_configurations" in inspect.signature(jaxcal.identification_jacobian).parameters


def _profile_sweep(settings, robot, measurement, data, base, matrix, grid_size) -> dict:
    """The two pieces of one pass of the vmapped sweep, for ``grid_size`` parameter sets at
    once (perturbed like iterates): the identification Jacobian of all poses, Newton started
    from the home pose (``batched_jacobian``) and, where jaxcal can, from the poses of the
    nominal machine (``batched_jacobian_warm``, as the identification's later iterations do);
    and the SVD of the (N * 5, n_base) matrix."""
    nominal = robot.nominal_parameters()
    flat0, unflatten = jaxcal.internal.flatten_parameters(nominal)
    keys = jax.random.split(jax.random.PRNGKey(settings.seed + 3), grid_size)
    flats = jax.vmap(
        lambda k: jaxcal.internal.flatten_parameters(jaxcal.perturb_parameters(unflatten(flat0), k))[0]
    )(keys)
    actuators = data.actuators

    def batched(**warm):
        def one(f):
            jac = jaxcal.identification_jacobian(
                robot, unflatten(f), actuators, measurement, base, **warm
            )
            return jac.jacobian

        return jax.jit(jax.vmap(one))

    cold = batched()
    profile = {"batched_jacobian": _numbers(_time(lambda: cold(flats), settings, "jax"))}
    jacobian = profile["batched_jacobian"]["median_s"]
    if _takes_warm_start():
        poses = jaxcal.forward_kinematics(robot, nominal, actuators).configuration
        warm = batched(initial_configurations=poses)
        profile["batched_jacobian_warm"] = _numbers(_time(lambda: warm(flats), settings, "jax"))
        jacobian = profile["batched_jacobian_warm"]["median_s"]
    svds = jax.jit(jax.vmap(lambda a: jnp.linalg.svd(a, full_matrices=False)))
    stacked = jnp.broadcast_to(jnp.asarray(matrix), (grid_size,) + matrix.shape)
    profile["batched_svd"] = _numbers(_time(lambda: svds(stacked), settings, "jax"))
    projection = getattr(solvers_module, "_singular_projection", None)
    if projection is not None:
        residuals = jnp.ones(stacked.shape[:2])
        projections = jax.jit(jax.vmap(projection))
        profile["batched_projection"] = _numbers(
            _time(lambda: projections(stacked, residuals), settings, "jax")
        )
    one = jnp.asarray(matrix)
    profile["single_svd_jax"] = _numbers(
        _time(lambda: jnp.linalg.svd(one, full_matrices=False), settings, "jax")
    )
    profile["pass_jacobian_s"] = jacobian
    step = profile.get("batched_projection", profile["batched_svd"])["median_s"]
    profile["pass_step_s"] = step
    profile["pass_s"] = jacobian + step
    profile["grid_size"] = grid_size
    return profile


def sweep_workload(settings: Settings) -> dict:
    """W3: the vmapped ridge sweep, the baseline's loop over the grid, and the SVD floor."""
    robot, measurement, data, base, mus = _sweep_problem(settings, settings.grid)
    ours, result = time_sweep(settings, settings.grid)
    flat0 = _flat(robot.nominal_parameters())
    q, measured = np.asarray(data.actuators), np.asarray(data.measured)
    model = _baseline_measurement(measurement)
    options = fixed_iterations(settings.iterations)

    def run_baseline(mu):
        return baseline.identify(flat0, q, measured, model, "re", mu, base, **options)

    # One warm-up run, which also sizes the subset the budget allows.
    start = time.perf_counter()
    run_baseline(mus[0])
    estimate = time.perf_counter() - start
    affordable = max(2, int(settings.baseline_budget_s / max(estimate, 1e-9)))
    subset = np.unique(
        np.linspace(0, settings.grid - 1, min(settings.grid, affordable)).round().astype(int)
    )
    times, deviations = [], []
    identified = np.asarray(jax.vmap(lambda p: jaxcal.internal.flatten_parameters(p)[0])(result.params))
    for i in subset:
        start = time.perf_counter()
        run = run_baseline(mus[i])
        times.append(time.perf_counter() - start)
        deviations.append(
            {
                "mu": float(mus[i]),
                "max_parameter_difference": float(np.max(np.abs(run.params - identified[i]))),
            }
        )
    per_run = statistics.median(times)
    peak, method = python_allocation_peak(lambda: run_baseline(mus[-1]))
    theirs = {
        "median_s": per_run * settings.grid,
        "per_grid_point_median_s": per_run,
        "per_grid_point_times_s": times,
        "measured_grid_points": len(subset),
        "measured_total_s": float(sum(times)),
        "extrapolated": bool(len(subset) < settings.grid),
        "peak_memory_bytes": int(peak),
        "memory_method": method,
        "compile_s": None,
        "how": (
            f"{settings.grid} x the median time of one identification, measured at "
            f"{len(subset)} of the {settings.grid} grid points"
            + (
                " (extrapolated linearly: every grid point does the same work)"
                if len(subset) < settings.grid
                else ""
            )
        ),
    }
    jacobian, _, _ = baseline.weighted_problem(flat0, q, measured, model, base)
    matrix = jacobian / np.linalg.norm(jacobian, axis=0)
    floor = svd_floor(settings, settings.grid, matrix)
    floor_qr = qr_floor(settings, settings.grid, matrix)
    workload = {
        "description": (
            f"ridge sweep, {settings.grid} mu in [1e-14, 1e2] x {settings.iterations} iterations, "
            f"N={settings.poses}, 5-DOF, {len(base)} base parameters"
        ),
        "grid": settings.grid,
        "n_poses": settings.poses,
        "iterations": settings.iterations,
        "n_base": len(base),
        "jaxcal": ours,
        "baseline": theirs,
        "floor": floor,
        "speedup": theirs["median_s"] / ours["median_s"],
        "over_floor": ours["median_s"] / floor["median_s"],
        "qr_floor": floor_qr,
        "over_qr_floor": ours["median_s"] / floor_qr["median_s"],
        "max_parameter_difference": max(d["max_parameter_difference"] for d in deviations),
        # At the smallest mu the 5-DOF problem is nearly rank deficient (LS fails there, as
        # the reference study found) and rounding decides the weakest direction on both sides.
        "max_parameter_difference_mu_from_1e-6": max(
            (d["max_parameter_difference"] for d in deviations if d["mu"] >= 1e-6), default=None
        ),
        "parameter_difference_by_mu": deviations,
    }
    if settings.profile:
        profile = _profile_sweep(settings, robot, measurement, data, base, matrix, settings.grid)
        profile["equivalent_passes"] = ours["median_s"] / profile["pass_s"]
        workload["profile"] = profile
    return workload


# W4


def scaling_workload(settings: Settings, jacobians: dict, sweep: dict) -> dict:
    """W4: the identification Jacobian against N (W1's points and more) and the sweep against
    the grid size (W3's point and more; the baseline's time there is the grid size times W3's
    median time of one identification, the floor measured)."""
    done = {case["n_poses"]: case for case in jacobians["cases"]}
    poses = []
    for n in sorted(set(settings.scaling_poses) | set(done)):
        case = done.get(n) or jacobian_case(n, dataclasses.replace(settings, profile=False))
        poses.append(
            {
                "n_poses": n,
                "jaxcal_s": case["jaxcal"]["median_s"],
                "jaxcal_compile_s": case["jaxcal"]["compile_s"],
                "baseline_s": case["baseline"]["median_s"],
                "speedup": case["speedup"],
            }
        )
    per_run = sweep["baseline"]["per_grid_point_median_s"]
    _, measurement, data, base, _ = _sweep_problem(settings, 1)
    model = _baseline_measurement(measurement)
    flat0 = _flat(_robot().nominal_parameters())
    jacobian, _, _ = baseline.weighted_problem(
        flat0, np.asarray(data.actuators), np.asarray(data.measured), model, base
    )
    matrix = jacobian / np.linalg.norm(jacobian, axis=0)
    grid = []
    for g in sorted(set(settings.scaling_grid) | {settings.grid}):
        if g == settings.grid:
            ours, floor = sweep["jaxcal"], sweep["floor"]
        else:
            ours, _ = time_sweep(settings, g)
            floor = svd_floor(settings, g, matrix)
        grid.append(
            {
                "grid": g,
                "jaxcal_s": ours["median_s"],
                "jaxcal_compile_s": ours["compile_s"],
                "baseline_s": g * per_run,
                "floor_s": floor["median_s"],
            }
        )
    return {
        "description": (
            "scaling: identification Jacobian against N; ridge sweep against the grid size"
        ),
        "poses": poses,
        "grid": grid,
        "grid_baseline_note": (
            "baseline = grid size x W3's median time of one identification (linear by construction)"
        ),
    }


# W5


def _value_and_gradient(settings: Settings, label: str, value, tasks) -> dict:
    """The time of ``value(tasks)`` (a jitted scalar function) and of its gradient, and their
    ratio."""
    index = _time(lambda: value(tasks), settings, "jax")
    gradient_of = jax.jit(jax.grad(value))
    gradient = _time(lambda: gradient_of(tasks), settings, "jax")
    return {
        "index": label,
        "value": float(index["output"]),
        "index_timing": _numbers(index),
        "gradient_timing": _numbers(gradient),
        "gradient_norm": float(jnp.linalg.norm(gradient["output"])),
        "ratio": gradient["median_s"] / index["median_s"],
    }


def design_workload(settings: Settings) -> dict:
    """W5: plan optimisation, and the gradient of an index against the index."""
    from jaxcal import design

    robot = _robot()
    problem = design.design_problem(robot, dof=5, points_per_axis=settings.design_points_per_axis)
    key = jax.random.PRNGKey(settings.seed)
    n, steps, starts = settings.design_poses, settings.design_steps, settings.design_starts
    plans = []
    for criterion in settings.design_criteria:
        timing = _time(
            lambda c=criterion: design.optimise_plan(problem, n, c, steps, starts, key),
            settings,
            "jax",
            repeats=settings.sweep_repeats,
        )
        result = timing["output"]
        plans.append({
            "criterion": criterion,
            "higher_is_better": bool(result.higher_is_better),
            "random_best": float(result.random_best),
            "optimised": float(result.value),
            "jaxcal": _numbers(timing),
        })
    tasks = jaxcal.sample_tasks(robot, jax.random.PRNGKey(settings.seed + 1), n)
    gradients = [
        _value_and_gradient(settings, f"{c} wrt the {n} poses",
                            jax.jit(lambda t, c=c: design.plan_criterion(problem, c, t)), tasks)
        for c in settings.gradient_criteria
    ]
    if "error" in settings.gradient_criteria:
        names = design.design_dimensions(robot)
        values = jnp.asarray([float(getattr(robot, name)) for name in names])
        gradients.append(_value_and_gradient(
            settings, f"error wrt the {len(names)} design dimensions",
            jax.jit(lambda v: design.structure_loss(problem, tasks, names, v)), values))
    return {
        "description": (
            f"design studies: a plan of N={n} poses optimised with projected Adam, {steps} steps from the "
            f"exchange plan and {starts} random starts in one call (3-PRS, 5-DOF, {problem.targets.shape[0]} targets); the "
            "gradient of an index against the index (jitted, steady state)"
        ),
        "n_poses": n,
        "steps": steps,
        "starts": starts,
        "n_targets": int(problem.targets.shape[0]),
        "n_identified": problem.n_identified,
        "plans": plans,
        "gradients": gradients,
    }
