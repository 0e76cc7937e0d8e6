"""Instruments beyond the pose (issue 27): points, a coordinate of a point, a ballbar; their
readings against closed forms written here in NumPy, their unknowns identified with the
geometry, and exact data recovering what they see."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import jaxcal
from jaxcal._measurement.simulation import CONTACT_DRAWS
from jaxcal.measurements import Ballbar, FixedPoint, Plane, Points


def _rotation(alpha, beta, gamma):
    """Rx(alpha) Ry(beta) Rz(gamma) in NumPy, written from the definition."""
    ca, sa, cb, sb, cg, sg = np.cos(alpha), np.sin(alpha), np.cos(beta), np.sin(beta), np.cos(gamma), np.sin(gamma)
    rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    rz = np.array([[cg, -sg, 0], [sg, cg, 0], [0, 0, 1]])
    return rx @ ry @ rz


_angle = st.floats(-0.5, 0.5)
_length = st.floats(-0.3, 0.3)
_poses = st.tuples(_length, _length, _length, _angle, _angle, _angle)


@settings(max_examples=25, deadline=None)
@given(pose=_poses)
def test_points_read_the_chosen_coordinates_of_each_point(pose):
    points = ((0.1, 0.0, -0.05), (0.0, 0.2, 0.0), (-0.1, -0.1, 0.3))
    where = np.array(pose[:3]) + np.array(points) @ _rotation(*pose[3:]).T  # (3, 3) base frame
    three = Points(points)
    np.testing.assert_allclose(three.measure(jnp.asarray(pose)), where.reshape(-1), atol=1e-15)
    assert three.component_names == tuple(f"p{j}_{c}" for j in (1, 2, 3) for c in "xyz")
    heights = Points(points[0], coordinates=("z",))
    np.testing.assert_allclose(heights.measure(jnp.asarray(pose)), where[0, 2:], atol=1e-15)
    assert heights.component_names == ("z",) and heights.dof == 1
    planar = Points(points[1], coordinates=("x", "y"))
    np.testing.assert_allclose(planar.measure(jnp.asarray(pose)), where[1, :2], atol=1e-15)


@settings(max_examples=25, deadline=None)
@given(pose=_poses, offset=st.floats(-1e-3, 1e-3))
def test_a_ballbar_reads_the_pivot_distance_plus_its_zero_error(pose, offset):
    base, platform = np.array([0.3, -0.1, 0.05]), np.array([0.05, 0.02, -0.01])
    bar = Ballbar(tuple(base), tuple(platform))
    expected = np.linalg.norm(np.array(pose[:3]) + _rotation(*pose[3:]) @ platform - base)
    np.testing.assert_allclose(bar.measure(jnp.asarray(pose)), [expected], atol=1e-15)
    own = bar.nominal_parameters()
    shifted = jaxcal.measurements.BallbarParameters(own.base_pivot, own.platform_pivot, jnp.asarray(offset))
    np.testing.assert_allclose(bar.read(jnp.asarray(pose), shifted), [expected + offset], atol=1e-15)
    known = Ballbar(tuple(base), tuple(platform), unknown=())
    assert known.nominal_parameters() is None
    np.testing.assert_allclose(known.measure(jnp.asarray(pose)), [expected], atol=1e-15)
    # Three set-ups, the platform's cup left in place and the base's moved: each reading is
    # that set-up's distance, with the bar's one zero error.
    bases = (tuple(base), tuple(base + [0.2, 0.0, 0.0]), tuple(base + [0.0, 0.2, 0.0]))
    setups = Ballbar(bases, tuple(platform))
    assert setups.component_names == ("distance_1", "distance_2", "distance_3")
    where = np.array(pose[:3]) + _rotation(*pose[3:]) @ platform
    distances = [np.linalg.norm(where - np.asarray(b)) for b in bases]
    own = setups.nominal_parameters()
    shifted = jaxcal.measurements.BallbarParameters(own.base_pivot, own.platform_pivot, jnp.asarray(offset))
    np.testing.assert_allclose(setups.read(jnp.asarray(pose), shifted), np.add(distances, offset), atol=1e-15)


def test_the_pose_measurement_is_an_instrument_without_parameters():
    six = jaxcal.Measurement(dof=5, tool_point=(0.0, 0.0, -0.1))
    assert isinstance(six, jaxcal.AbstractMeasurement) and six.nominal_parameters() is None
    pose = jnp.array([0.1, -0.2, 0.3, 0.2, -0.1, 0.05])
    np.testing.assert_array_equal(six.read(pose, None), six.measure(pose))


@pytest.mark.parametrize(
    "build, message",
    [
        (lambda: Points(()), "1 to 16 points"),
        (lambda: Points((0.0, 0.0)), "point 1 must be 3 finite numbers"),
        (lambda: Points((0.0, 0.0, 0.1), coordinates=("z", "x")), "in that order"),
        (lambda: Points((0.0, 0.0, 0.1), coordinates=("w",)), "subset of ('x', 'y', 'z')"),
        (lambda: Points((0.0, 0.0, 0.1), std=-1e-6), "std must be a positive number"),
        (lambda: Points((0.0, 0.0, np.nan)), "point 1 must be 3 finite numbers"),
        (lambda: Ballbar((0.0, 0.0, 0.1), (0.0, 0.0, 0.0), unknown=("length",)), "unknown must be a tuple of distinct names"),
        (lambda: Ballbar((0.0, 0.0), (0.0, 0.0, 0.0)), "base_pivot must be 3 finite numbers"),
        (lambda: Ballbar(((0.0, 0.0, 0.0), (0.1, 0.0, 0.0)), ((0.0, 0.0, 0.1),) * 3), "2 base pivots and 3 platform pivots"),
        (lambda: Ballbar(((0.0, 0.0, 0.0), (0.1, 0.0)), (0.0, 0.0, 0.1)), "base_pivot 2 must be 3 finite numbers"),
        (lambda: Plane((0.0, 0.0, 0.0), 0.5, (0.0, 0.0, 0.1)), "normal must be a non-zero vector"),
        (lambda: Plane((0.0, 0.0, 1.0), float("nan"), (0.0, 0.0, 0.1)), "offset must be a finite number"),
        (lambda: FixedPoint((0.0, 0.0, 0.1), (0.0, 0.0, 0.5), unknown=("tip",)), "FixedPoint: unknown must be a tuple"),
        (lambda: jaxcal.Instrumented(jaxcal.ThreePRS(), Points((0.0, 0.0, -0.1))), "has no parameters of its own"),
        (lambda: jaxcal.Instrumented(jaxcal.ThreePRS(), "probe"), "must be a jaxcal.AbstractMeasurement"),
    ],
)
def test_bad_instruments_are_named(build, message):
    with pytest.raises(jaxcal.JaxcalInputError, match=message.replace("(", r"\(").replace(")", r"\)")):
        build()


def test_a_problem_refuses_another_instrument_or_readings_of_the_wrong_width():
    robot = jaxcal.ThreePRS()
    bar = Ballbar((0.1, 0.0, -0.6), (0.0, 0.0, -0.1))
    model = jaxcal.Instrumented(robot, bar)
    data = jaxcal.CalibrationData(jnp.full((40, 3), 0.2), jnp.zeros((40, 1)))
    other = Ballbar((0.2, 0.0, -0.6), (0.0, 0.0, -0.1))
    with pytest.raises(jaxcal.JaxcalInputError, match="instrumented for"):
        jaxcal.CalibrationProblem(model, other, data)
    wide = jaxcal.CalibrationData(jnp.full((40, 3), 0.2), jnp.zeros((40, 3)))
    with pytest.raises(jaxcal.JaxcalInputError, match=r"shape \(40, 1\) for Ballbar \(distance\)"):
        jaxcal.CalibrationProblem(model, bar, wide)


def test_the_instruments_jacobian_columns_match_central_differences():
    robot = jaxcal.Hexapod()
    bar = Ballbar((0.05, 0.0, 0.3), (0.0, 0.0, 0.1))
    model = jaxcal.Instrumented(robot, bar)
    nominal = model.nominal_parameters()
    data, ok = jaxcal.simulate_measurements(model, nominal, bar, jax.random.PRNGKey(0), 40, noise=False)
    assert bool(ok)
    jac = jaxcal.identification_jacobian(model, nominal, data.actuators, bar).jacobian  # (40, 1, n)
    flat, unflatten = jaxcal.internal.flatten_parameters(nominal)
    n_geometry = model.n_geometry
    assert flat.shape[0] == n_geometry + 7
    for j in range(n_geometry, flat.shape[0]):
        step = jnp.zeros_like(flat).at[j].set(1e-6)
        plus, _ = jaxcal.predict_measurements(model, unflatten(flat + step), data.actuators, bar)
        minus, _ = jaxcal.predict_measurements(model, unflatten(flat - step), data.actuators, bar)
        np.testing.assert_allclose(jac[:, 0, j], (plus - minus)[:, 0] / 2e-6, rtol=1e-7, atol=1e-9)
    # The zero error moves every reading one for one; the base pivot along its own offset.
    np.testing.assert_allclose(jac[:, 0, -1], 1.0, atol=1e-12)


def _centre_point(robot):
    """Where the measurement point is at the middle of the output range, base frame (m)."""
    params = robot.nominal_parameters()
    pose = np.asarray(robot.platform_pose(robot.home_configuration(), params))
    return tuple(pose[:3] + _rotation(*pose[3:]) @ np.asarray(robot.measurement_point))


def _centre_offset(robot):
    """The offset of the plane of normal (1, 0, 1) / sqrt(2) through :func:`_centre_point`."""
    x, _, z = _centre_point(robot)
    return (x + z) / np.sqrt(2.0)


# Exact data, stated as exact (std 1e-9 m): the second stage then keeps every further
# direction the instrument sees at a generic geometry (the tracker's nominal one hides some).
CAMPAIGNS = {
    # A ballbar on the hexapod, its pivots and zero error unknown.
    "hexapod-ballbar": (jaxcal.Hexapod, lambda: Ballbar((0.05, 0.0, 0.3), (0.0, 0.0, 0.1), std=1e-9)),
    # The same bar in three set-ups, its base cup moved between them.
    "hexapod-ballbar-setups": (
        jaxcal.Hexapod,
        lambda: Ballbar(((0.05, 0.0, 0.3), (0.25, 0.0, 0.3), (0.05, 0.2, 0.3)), (0.0, 0.0, 0.1), std=1e-9),
    ),
    # A dial gauge reading the height of the 3-PRS's spindle nose.
    "3prs-height": (jaxcal.ThreePRS, lambda: Points((0.0, 0.0, -0.1), coordinates=("z",), std=1e-9)),
    # The hexapod's tool point held in a nest (fixed point and tool point unknown).
    "hexapod-nest": (jaxcal.Hexapod, lambda: FixedPoint((0.0, 0.0, 0.1), _centre_point(jaxcal.Hexapod()), std=1e-9)),
    # The 3-PRS's spindle nose touching a tilted plate (tilt and offset unknown).
    # Its weakest identifiable direction has a singular value 1.8e-8 of the largest, which the
    # normal equations of LS square to the rounding level: LS's steps never settle, so this
    # campaign is identified with TSVD (all 27 kept, by GCV).
    "3prs-plate": (jaxcal.ThreePRS, lambda: Plane((1.0, 0.0, 1.0), _centre_offset(jaxcal.ThreePRS()), (0.0, 0.0, -0.1), std=1e-9)),
    # Three reflectors on the tracker's panel, their places unknown.
    "tracker-reflectors": (
        jaxcal.SolarTracker,
        lambda: Points(((0.0, 0.0, 0.4), (0.1, 0.0, 0.4), (0.0, 0.1, 0.4)), std=1e-9, unknown=True),
    ),
}


@pytest.mark.parametrize("campaign", sorted(CAMPAIGNS))
def test_exact_data_recover_everything_the_instrument_sees(campaign):
    """With errors on every parameter (0.1 mm, 1 mrad) and exact readings at 80 poses (for a
    contact, the poses where the real machine touches), LS on the instrument's base set
    converges and the calibrated model predicts the instrument's
    readings at 40 poses it never saw to 1e-9 m: every direction the instrument sees is
    recovered (what it cannot see, it cannot tell apart from the truth either)."""
    build_robot, build_instrument = CAMPAIGNS[campaign]
    instrument = build_instrument()
    robot = build_robot()
    model = jaxcal.Instrumented(robot, instrument) if instrument.nominal_parameters() is not None else robot
    nominal = model.nominal_parameters()
    true = jaxcal.perturb_parameters(nominal, jax.random.PRNGKey(3))
    data, ok = jaxcal.simulate_measurements(model, true, instrument, jax.random.PRNGKey(4), 80, noise=False)
    unseen, ok_unseen = jaxcal.simulate_measurements(model, true, instrument, jax.random.PRNGKey(5), 40, noise=False)
    assert bool(ok) and bool(ok_unseen)
    problem = jaxcal.CalibrationProblem(model, instrument, data, identified="measured")
    assert len(problem.identified) < len(jaxcal.parameter_names(nominal))  # each instrument loses some
    result = jaxcal.calibrate(problem, method="tsvd" if campaign == "3prs-plate" else "ls")
    assert bool(result.identification.converged)
    before, _ = jaxcal.predict_measurements(model, nominal, unseen.actuators, instrument)
    after, _ = jaxcal.predict_measurements(model, result.params, unseen.actuators, instrument)
    assert float(jnp.max(jnp.abs(before - unseen.measured))) > 1e-5
    assert float(jnp.max(jnp.abs(after - unseen.measured))) < 1e-9


def test_a_ballbar_campaign_is_planned_like_a_pose_campaign():
    """The design studies take an instrument: the hexapod's ballbar problem identifies the
    ballbar's own unknowns with the geometry, one row per pose; exchange picks a plan from the
    grid whose D-criterion beats random plans of the same size, and the optimised plan is no
    worse than the best of its random starts."""
    from jaxcal import design

    bar = Ballbar((0.05, 0.0, 0.3), (0.0, 0.0, 0.1))
    model = jaxcal.Instrumented(jaxcal.Hexapod(), bar)
    problem = design.design_problem(model, measurement=bar, points_per_axis=2)
    n_geometry = model.n_geometry
    assert any(i >= n_geometry for i in problem.identified)
    assert problem.minimum_poses == problem.n_identified  # one distance per pose
    n_poses = problem.n_identified + 3
    candidates = jaxcal.sample_tasks(model, jax.random.PRNGKey(6), 200)
    chosen = design.exchange_plan(problem, n_poses, "d", candidates=candidates)
    random = jax.vmap(lambda key: jaxcal.sample_tasks(model, key, n_poses))(jax.random.split(jax.random.PRNGKey(7), 8))
    random_d = [float(design.plan_indices(problem, tasks).d_optimality) for tasks in random]
    assert float(design.plan_indices(problem, chosen.tasks).d_optimality) > max(random_d)
    result = design.optimise_plan(problem, n_poses, "d", steps=10, starts=2, key=jax.random.PRNGKey(8))
    assert float(result.value) >= float(jnp.max(result.start_values)) - 1e-12
    with pytest.raises(jaxcal.JaxcalInputError, match="instrumented for"):
        design.design_problem(model, measurement=Ballbar((0.1, 0.0, 0.3), (0.0, 0.0, 0.1)))


@settings(max_examples=25, deadline=None)
@given(pose=_poses, tilt=st.tuples(st.floats(-0.05, 0.05), st.floats(-0.05, 0.05)))
def test_contacts_read_their_gap(pose, tilt):
    point, centre = np.array([0.02, -0.01, 0.1]), np.array([0.1, 0.2, 0.5])
    where = np.array(pose[:3]) + _rotation(*pose[3:]) @ point
    nest = FixedPoint(tuple(point), tuple(centre))
    np.testing.assert_allclose(nest.measure(jnp.asarray(pose)), where - centre, atol=1e-15)
    plate = Plane((0.0, 0.0, 2.0), 0.5, tuple(point))
    np.testing.assert_allclose(plate.measure(jnp.asarray(pose)), [where[2] - 0.5], atol=1e-15)
    # Tilted by (a, b) along two unit vectors perpendicular to the normal and to each other:
    # the gap's gradient in the platform position is the tilted normal, a unit vector at the
    # angle atan(|(a, b)|) from the nominal one, and it still reads n . x - d.
    tilted = jaxcal.measurements.PlaneParameters(tilt=jnp.asarray(tilt), offset=plate.nominal_parameters().offset)
    normal = np.asarray(jax.jacfwd(lambda p: plate.read(p, tilted))(jnp.asarray(pose)))[0, :3]
    np.testing.assert_allclose(np.linalg.norm(normal), 1.0, atol=1e-14)
    np.testing.assert_allclose(normal[2], 1.0 / np.sqrt(1.0 + tilt[0] ** 2 + tilt[1] ** 2), atol=1e-14)
    np.testing.assert_allclose(plate.read(jnp.asarray(pose), tilted), [normal @ where - 0.5], atol=1e-14)


def test_a_contact_campaign_is_simulated_where_the_machine_touches():
    robot = jaxcal.Hexapod()
    nest = FixedPoint((0.0, 0.0, 0.1), _centre_point(robot))
    model = jaxcal.Instrumented(robot, nest)
    true = jaxcal.perturb_parameters(model.nominal_parameters(), jax.random.PRNGKey(0))
    data, ok = jaxcal.simulate_measurements(model, true, nest, jax.random.PRNGKey(1), 20, noise=False)
    assert bool(ok)
    np.testing.assert_allclose(data.measured, 0.0, atol=1e-12)
    # Every pose of the hexapod can be brought into the nest: the first 20 of the draws are kept.
    drawn = jaxcal.sample_tasks(robot, jax.random.split(jax.random.PRNGKey(1))[0], 20 * CONTACT_DRAWS)[:20]
    commanded = jaxcal.inverse_kinematics(robot, robot.nominal_parameters(), drawn).actuators
    assert float(jnp.min(jnp.max(jnp.abs(data.actuators - commanded), axis=1))) > 1e-4  # moved to touch
    # The nominal model does not touch at the real machine's contact commands.
    nominal_gap, _ = jaxcal.predict_measurements(model, model.nominal_parameters(), data.actuators, nest)
    assert float(jnp.max(jnp.abs(nominal_gap))) > 1e-5
    from jaxcal import design

    with pytest.raises(jaxcal.JaxcalInputError, match="no plan of poses to design"):
        design.design_problem(model, measurement=nest)
    # Two actuators cannot move a point held in three directions: the nominal tracker touches
    # only at the one pose the nest was placed at, so at most its 3 rows are independent, and
    # a real tracker (or the generic geometry) misses it altogether.
    tracker = jaxcal.SolarTracker()
    held = FixedPoint((0.0, 0.0, 0.4), _centre_point(tracker))
    instrumented = jaxcal.Instrumented(tracker, held)
    assert len(jaxcal.internal.base_parameter_indices(instrumented, held)) <= 3
    real = jaxcal.perturb_parameters(instrumented.nominal_parameters(), jax.random.PRNGKey(2))
    assert not bool(jaxcal.simulate_measurements(instrumented, real, held, jax.random.PRNGKey(3), 10)[1])
    with pytest.raises(jaxcal.JaxcalInputError, match="makes the contact FixedPoint from none of 50 poses"):
        jaxcal.internal.generic_base_indices(instrumented, held, ())


def test_a_batch_of_ballbar_campaigns_equals_one_campaign_at_a_time():
    """The study's machinery (problem_batch, identify_batch) takes an instrument as it takes
    the pose: a vmapped batch of three machines equals a Python loop over them."""
    bar = Ballbar((0.05, 0.0, 0.3), (0.0, 0.0, 0.1))
    model = jaxcal.Instrumented(jaxcal.Hexapod(), bar)
    keys = jax.random.split(jax.random.PRNGKey(5), 3)
    trues = jax.vmap(lambda k: jaxcal.perturb_parameters(model.nominal_parameters(), k))(keys)
    data, ok = jax.vmap(lambda t, k: jaxcal.simulate_measurements(model, t, bar, k, 60))(trues, keys)
    assert bool(jnp.all(ok))
    problems = jaxcal.problem_batch(model, bar, data, second_stage=())
    ranks = jnp.full(3, 30)
    batch = jaxcal.identify_batch(problems, jaxcal.internal.TruncatedSVD(ranks))
    for b in range(3):
        one = jax.tree_util.tree_map(lambda a: a[b], data)
        alone = jaxcal.identify(jaxcal.CalibrationProblem(model, bar, one, second_stage=()), jaxcal.internal.TruncatedSVD(30))
        assert bool(batch.converged[b]) == bool(alone.converged)
        np.testing.assert_allclose(jaxcal.internal.flatten_parameters(jax.tree_util.tree_map(lambda a: a[b], batch.params))[0],
                                   jaxcal.internal.flatten_parameters(alone.params)[0], atol=1e-12)
