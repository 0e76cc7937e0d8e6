"""The baseline: 3-PRS calibration as a competent user writes it today in NumPy and SciPy.

Independent of jaxcal (nothing here imports it): the geometry, the loop-closure equations and
the flat parameter order are ported from ``jaxcal/models/_three_prs.py`` and written again,
vectorised over poses. Lengths in m, angles in rad.

- Forward kinematics: Newton's method on the six loop-closure equations with their analytic
  6 x 6 Jacobian, all poses at once (batched ``np.linalg.solve``), the same iteration rules as
  jaxcal (step clipped to 0.2, stop once ``max |dx| <= 1e-13``, 60 steps at most).
- Identification Jacobian: central finite differences, every parameter perturbed for all
  poses in one batched Newton solve (2 P parameter vectors x N poses), warm-started at the
  unperturbed solution.
- LS, RE and TSVD: the Gauss-Newton iteration of jaxcal's identify with ``numpy.linalg``
  (normal equations for LS, one SVD and filter factors for RE and TSVD).
- :func:`least_squares_lm`: ``scipy.optimize.least_squares`` (Levenberg-Marquardt, MINPACK,
  finite-difference Jacobian) on the same weighted residual, for LS.

Flat parameter vector (36,), chain-major within each group, as ``jaxcal.parameter_names``:
``actuator_offset (3), link_length (3), base_point (3 x 3: x, y, z), rail_tilt (3 x 2: about_x,
about_y), revolute_axis (3 x 2: azimuth, elevation), platform_joint (3 x 3: x, y, z)``.
Parameter arrays may carry leading batch axes that broadcast against the poses'.
"""

import dataclasses

import numpy as np
import scipy.optimize

N_PARAMS = 36
#: Newton's start, the middle of the output range: x, y, z (m), alpha, beta, gamma (rad).
HOME_POSE = np.array([0.0, 0.0, -0.23, 0.0, 0.0, 0.0])
#: Largest loop-closure residual (m) of a converged solution, as in jaxcal.
RESIDUAL_TOLERANCE = 1e-10
#: Central-difference step relative to max(1, |p|): the cube root of the machine epsilon.
RELATIVE_STEP = np.finfo(np.float64).eps ** (1.0 / 3.0)

_SLICES = {
    "actuator_offset": (slice(0, 3), (3,)),
    "link_length": (slice(3, 6), (3,)),
    "base_point": (slice(6, 15), (3, 3)),
    "rail_tilt": (slice(15, 21), (3, 2)),
    "revolute_axis": (slice(21, 27), (3, 2)),
    "platform_joint": (slice(27, 36), (3, 3)),
}


def nominal_parameters(base_radius=0.25, platform_radius=0.15, link_length=0.40):
    """The nominal flat parameter vector (36,): rails at 0, 120, 240 deg, tangential R axes."""
    azimuth = np.deg2rad([0.0, 120.0, 240.0])
    radial = np.stack([np.cos(azimuth), np.sin(azimuth), np.zeros(3)], axis=-1)
    return np.concatenate(
        [
            np.zeros(3),
            np.full(3, link_length),
            (base_radius * radial).ravel(),
            np.zeros(6),
            np.stack([azimuth + np.pi / 2, np.zeros(3)], axis=-1).ravel(),
            (platform_radius * radial).ravel(),
        ]
    )


def unpack(flat):
    """The named parameter arrays of a flat vector (..., 36), each with its leading axes."""
    flat = np.asarray(flat, dtype=np.float64)
    lead = flat.shape[:-1]
    return {name: flat[..., s].reshape(lead + shape) for name, (s, shape) in _SLICES.items()}


@dataclasses.dataclass(frozen=True)
class MeasurementModel:
    """What is measured: the first ``dof`` components of the tool frame's pose
    (x, y, z, alpha, beta[, gamma]) at ``tool_point`` (platform frame, m), and their std."""

    dof: int = 6
    tool_point: tuple = (0.0, 0.0, 0.0)
    position_std: float = 5e-6
    orientation_std: float = 2e-5

    @property
    def weights(self):
        """(dof,) 1 / std of each measured component."""
        std = np.array([self.position_std] * 3 + [self.orientation_std] * 3)[: self.dof]
        return 1.0 / std


# Rotations: R = Rx(alpha) Ry(beta) Rz(gamma).


def _matrix(rows):
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def _axis_rotation(angle, axis):
    """Rotation (..., 3, 3) about coordinate axis ``axis`` and its derivative by the angle."""
    c, s = np.cos(angle), np.sin(angle)
    one, zero = np.ones_like(c), np.zeros_like(c)
    if axis == 0:
        rotation = [[one, zero, zero], [zero, c, -s], [zero, s, c]]
        derivative = [[zero, zero, zero], [zero, -s, -c], [zero, c, -s]]
    elif axis == 1:
        rotation = [[c, zero, s], [zero, one, zero], [-s, zero, c]]
        derivative = [[-s, zero, c], [zero, zero, zero], [-c, zero, -s]]
    else:
        rotation = [[c, -s, zero], [s, c, zero], [zero, zero, one]]
        derivative = [[-s, -c, zero], [c, -s, zero], [zero, zero, zero]]
    return _matrix(rotation), _matrix(derivative)


def rotation(angles):
    """``Rx(alpha) Ry(beta) Rz(gamma)`` (..., 3, 3) for angles (..., 3), rad."""
    rx, _ = _axis_rotation(angles[..., 0], 0)
    ry, _ = _axis_rotation(angles[..., 1], 1)
    rz, _ = _axis_rotation(angles[..., 2], 2)
    return rx @ ry @ rz


def _rotation_and_derivatives(angles):
    """R (..., 3, 3) and (dR/dalpha, dR/dbeta, dR/dgamma)."""
    (rx, dx), (ry, dy), (rz, dz) = (_axis_rotation(angles[..., i], i) for i in range(3))
    return rx @ ry @ rz, (dx @ ry @ rz, rx @ dy @ rz, rx @ ry @ dz)


def _rail_directions(p):
    """Unit rail directions ``Rx(a) Ry(b) e_z`` (..., 3, 3), one row per chain."""
    a, b = p["rail_tilt"][..., 0], p["rail_tilt"][..., 1]
    return np.stack([np.sin(b), -np.sin(a) * np.cos(b), np.cos(a) * np.cos(b)], axis=-1)


def _revolute_axes(p):
    """Unit revolute-axis directions from azimuth and elevation (..., 3, 3)."""
    azimuth, elevation = p["revolute_axis"][..., 0], p["revolute_axis"][..., 1]
    return np.stack(
        [
            np.cos(elevation) * np.cos(azimuth),
            np.cos(elevation) * np.sin(azimuth),
            np.sin(elevation),
        ],
        axis=-1,
    )


def _links(pose, actuators, p):
    """Link vectors (..., 3, 3) from each revolute-axis point to its spherical joint, the
    rotation matrix with its derivatives, and the rail directions."""
    rot, derivatives = _rotation_and_derivatives(pose[..., 3:])
    rails = _rail_directions(p)
    sliders = p["base_point"] + (actuators + p["actuator_offset"])[..., None] * rails
    joints = p["platform_joint"] @ np.swapaxes(rot, -1, -2)  # rows R c_i
    links = pose[..., None, :3] + joints - sliders
    return links, p["platform_joint"], derivatives, rails


def loop_closure(pose, actuators, p, with_jacobian=True):
    """Loop-closure residual (..., 6) in m (per chain: ``|d| - L``, ``d . w``) and, with
    ``with_jacobian``, its Jacobian (..., 6, 6) with respect to the pose."""
    links, joints, derivatives, _ = _links(pose, actuators, p)
    axes = _revolute_axes(p)
    length = np.linalg.norm(links, axis=-1)
    residual = np.stack([length - p["link_length"], np.sum(links * axes, axis=-1)], axis=-1)
    residual = residual.reshape(residual.shape[:-2] + (6,))
    if not with_jacobian:
        return residual
    # d link_i = d position + dR c_i: per chain a (3, 6) block [I | dRa c_i | dRb c_i | dRg c_i].
    turns = np.stack([joints @ np.swapaxes(d, -1, -2) for d in derivatives], axis=-1)
    shifts = np.broadcast_to(np.eye(3), turns.shape[:-1] + (3,))
    link_jacobian = np.concatenate([shifts, turns], axis=-1)  # (..., 3 chains, 3, 6)
    rows = np.stack([links / length[..., None], np.broadcast_to(axes, links.shape)], axis=-2)
    jacobian = rows @ link_jacobian  # (..., 3 chains, 2, 6)
    return residual, jacobian.reshape(jacobian.shape[:-3] + (6, 6))


def _in_working_mode(pose, actuators, p):
    links, _, _, rails = _links(pose, actuators, p)
    hanging = np.all(np.sum(links * rails, axis=-1) < 0.0, axis=-1)
    return hanging & np.all(np.abs(pose[..., 3:]) < np.pi / 2, axis=-1)


def forward_kinematics(
    flat, actuators, initial=None, max_iterations=60, step_tolerance=1e-13, max_step=0.2
):
    """Platform poses for actuator inputs (N, 3), m, by Newton's method, all poses at once.

    ``flat`` is (36,) or a batch (..., 1, 36) broadcasting against the poses; ``initial`` a
    warm start broadcasting to the result (:data:`HOME_POSE` by default). Returns ``(pose
    (..., N, 6), converged (..., N))``: converged where the residual is below 1e-10 m in the
    working assembly mode (links hanging down, tilts below 90 deg).
    """
    actuators = np.asarray(actuators, dtype=np.float64)
    p = unpack(flat)
    shape = np.broadcast_shapes(np.shape(flat)[:-1] + (1,), actuators.shape[:-1] + (1,))
    pose = np.array(np.broadcast_to(HOME_POSE if initial is None else initial, shape[:-1] + (6,)))
    active = np.ones(pose.shape[:-1], bool)
    for _ in range(max_iterations):
        residual, jacobian = loop_closure(pose, actuators, p)
        step = np.linalg.solve(jacobian, residual[..., None])[..., 0]
        size = np.max(np.abs(step), axis=-1)
        with np.errstate(divide="ignore", invalid="ignore"):
            step *= np.minimum(1.0, max_step / size)[..., None]
        pose = np.where(active[..., None], pose - step, pose)
        active &= size > step_tolerance  # NaN stops too
        if not active.any():
            break
    size = np.max(np.abs(loop_closure(pose, actuators, p, with_jacobian=False)), axis=-1)
    converged = np.isfinite(size) & (size <= RESIDUAL_TOLERANCE)
    return pose, converged & _in_working_mode(pose, actuators, p)


def measure(pose, measurement: MeasurementModel):
    """Measured components (..., dof) of the tool frame for platform poses (..., 6)."""
    tool = pose[..., :3] + rotation(pose[..., 3:]) @ np.asarray(measurement.tool_point)
    return np.concatenate([tool, pose[..., 3:]], axis=-1)[..., : measurement.dof]


def predict(flat, actuators, measurement, initial=None):
    """``(prediction (N, dof), converged (N,), poses (N, 6))`` at parameters ``flat``."""
    pose, converged = forward_kinematics(flat, actuators, initial)
    return measure(pose, measurement), converged, pose


def finite_difference_jacobian(flat, actuators, measurement, columns=None):
    """Identification Jacobian by central differences: ``(jacobian (N, dof, P), prediction
    (N, dof), converged (N,))`` with respect to the flat entries ``columns`` (all by default).

    Steps ``RELATIVE_STEP * max(1, |p_j|)``; all 2 P perturbed parameter vectors and N poses go
    through one batched Newton solve, warm-started at the unperturbed poses.
    """
    flat = np.asarray(flat, dtype=np.float64)
    columns = np.arange(flat.shape[-1]) if columns is None else np.asarray(columns)
    prediction, converged, pose = predict(flat, actuators, measurement)
    n = columns.shape[0]
    steps = RELATIVE_STEP * np.maximum(1.0, np.abs(flat[columns]))
    shifted = np.repeat(flat[None, :], 2 * n, axis=0)
    shifted[np.arange(n), columns] += steps
    shifted[n + np.arange(n), columns] -= steps
    actual = shifted[np.arange(n), columns] - shifted[n + np.arange(n), columns]
    poses, ok = forward_kinematics(shifted[:, None, :], actuators, initial=pose[None])
    measured = measure(poses, measurement)  # (2 n, N, dof)
    jacobian = (measured[:n] - measured[n:]) / actual[:, None, None]
    return np.moveaxis(jacobian, 0, -1), prediction, converged & np.all(ok, axis=0)


# Identification.


def filtered_step(jacobian, residual, filter_factors, deviation):
    """``V diag(f / s) U^T r - V diag(1 - f) V^T x`` from one SVD (see jaxcal._calibration.solvers)."""
    u, s, vt = np.linalg.svd(jacobian, full_matrices=False)
    f = filter_factors(s)
    with np.errstate(divide="ignore", invalid="ignore"):
        coefficients = np.where(s > 0, f / s, 0.0)
    step = vt.T @ (coefficients * (u.T @ residual)) - vt.T @ ((1.0 - f) * (vt @ deviation))
    return step, s


def linear_step(method, parameter, jacobian, residual, deviation):
    """The update ``dp`` (n,) of LS (normal equations), RE (``mu``) or TSVD (``k``)."""
    if method == "ls":
        return np.linalg.solve(jacobian.T @ jacobian, jacobian.T @ residual)
    if method == "re":
        return filtered_step(jacobian, residual, lambda s: s**2 / (s**2 + parameter), deviation)[0]
    if method == "tsvd":
        return filtered_step(
            jacobian,
            residual,
            lambda s: (np.arange(s.shape[0]) < parameter).astype(float),
            deviation,
        )[0]
    raise ValueError(f"unknown method {method!r}")


@dataclasses.dataclass
class Identification:
    """Result of :func:`identify`: parameters (36,), status name, updates applied, and the
    weighted residual norm at each iterate."""

    params: np.ndarray
    status: str
    iterations: int
    residual_history: list


def weighted_problem(flat, actuators, measured, measurement, columns, row_weights=None):
    """Weighted Jacobian (N * dof, P), weighted residual (N * dof,), FK success."""
    jacobian, prediction, ok = finite_difference_jacobian(flat, actuators, measurement, columns)
    weights = measurement.weights[None, :] * (1.0 if row_weights is None else row_weights[:, None])
    residual = ((measured - prediction) * weights).reshape(-1)
    return (jacobian * weights[..., None]).reshape(residual.shape[0], -1), residual, bool(ok.all())


def identify(
    flat0,
    actuators,
    measured,
    measurement: MeasurementModel,
    method: str,
    parameter,
    base,
    row_weights=None,
    max_iterations=20,
    step_tolerance=1e-10,
    divergence_factor=1e3,
):
    """Iterative identification of the flat entries ``base`` from nominal ``flat0``.

    Gauss-Newton with the linear step of ``method`` (``"ls"``, ``"re"`` with ``parameter``
    mu, ``"tsvd"`` with ``parameter`` k) on the weighted problem, columns scaled to unit norm
    at the start, the total deviation from ``flat0`` regularised; the stopping rules of
    jaxcal's identify: converged when the next update would move no parameter by more than
    ``step_tolerance`` (the iterate it was computed at is returned), ``max_iterations``
    updates, residual growth beyond ``divergence_factor`` or kinematics failure (the update
    is rejected); on anything but convergence the iterate of smallest residual norm.
    """
    base = np.asarray(base)
    flat0 = np.asarray(flat0, dtype=np.float64)
    weights = measurement.weights[None, :] * (1.0 if row_weights is None else row_weights[:, None])

    def residual_norm(flat):
        prediction, converged, _ = predict(flat, actuators, measurement)
        return np.linalg.norm((measured - prediction) * weights), bool(converged.all())

    jacobian, residual, ok = weighted_problem(flat0, actuators, measured, measurement, base, row_weights)
    scale = np.linalg.norm(jacobian, axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    norm0 = np.linalg.norm(residual)
    flat, history = flat0.copy(), [norm0]
    best, best_norm = flat, norm0
    status = "running" if ok and np.isfinite(norm0) else "kinematics_failed"
    iterations = 0
    while status == "running":
        deviation = (flat[base] - flat0[base]) * scale
        dp = linear_step(method, parameter, jacobian / scale, residual, deviation) / scale
        size = np.max(np.abs(dp))
        if not np.isfinite(size):
            status = "diverged"
            break
        if size <= step_tolerance:
            status = "converged"
            break
        if iterations >= max_iterations:
            status = "max_iterations"
            break
        candidate = flat.copy()
        candidate[base] += dp
        if iterations + 1 < max_iterations:
            jacobian, residual, ok = weighted_problem(candidate, actuators, measured, measurement, base, row_weights)
            norm = np.linalg.norm(residual)
        else:  # the last update allowed: only its residual is needed
            norm, ok = residual_norm(candidate)
        if not ok:
            status = "kinematics_failed"
            break
        if not np.isfinite(norm) or norm > divergence_factor * norm0:
            status = "diverged"
            break
        flat, iterations = candidate, iterations + 1
        history.append(norm)
        if norm < best_norm:
            best, best_norm = flat, norm
        if iterations >= max_iterations:
            status = "max_iterations"
    return Identification(flat if status == "converged" else best, status, iterations, history)


def least_squares_lm(
    flat0, actuators, measured, measurement, base, row_weights=None, tolerance=1e-12
):
    """LS by ``scipy.optimize.least_squares(method="lm")``, its Jacobian by forward finite
    differences (MINPACK ``lmdif``), variables scaled by the Jacobian's column norms.

    Every residual evaluation solves forward kinematics for all poses, warm-started at the
    nominal solution. Returns ``(params (36,), scipy's OptimizeResult)``, the latter with
    ``residual_evaluations``, the number of those solves (finite-difference ones included).
    """
    base = np.asarray(base)
    flat0 = np.asarray(flat0, dtype=np.float64)
    weights = measurement.weights[None, :] * (1.0 if row_weights is None else row_weights[:, None])
    _, _, start = predict(flat0, actuators, measurement)

    calls = []

    def residual(values):
        calls.append(1)
        flat = flat0.copy()
        flat[base] = values
        pose, _ = forward_kinematics(flat, actuators, initial=start)
        return ((measured - measure(pose, measurement)) * weights).reshape(-1)

    result = scipy.optimize.least_squares(
        residual,
        flat0[base],
        method="lm",
        x_scale="jac",
        xtol=tolerance,
        ftol=tolerance,
        gtol=tolerance,
    )
    result.residual_evaluations = len(calls)  # finite-difference ones included
    flat = flat0.copy()
    flat[base] = result.x
    return flat, result
