"""Numerical identifiability: the algorithm on planted structure, then the two models, where
each expected redundancy is derived from the geometry (not read off the code)."""

import jax
import numpy as np
import pytest

import jaxcal


def test_planted_redundancies_are_found_with_their_combinations():
    rng = np.random.default_rng(0)
    a, b, c = rng.normal(size=(3, 40))
    # Columns: a, b (in mm, i.e. scaled by 1e3), 2a - 3b, zero, c.
    jac = np.stack([a, 1e3 * b, 2 * a - 3 * b, np.zeros(40), c], axis=1)
    report = jaxcal.identifiability(jac, names=["a", "b_mm", "combo", "dead", "c"])
    assert report.rank == 3
    assert report.identifiable == ["a", "b_mm", "c"]
    combo, dead = report.unidentifiable
    assert combo.name == "combo"
    assert set(combo.absorbed_by) == {"a", "b_mm"}
    np.testing.assert_allclose(combo.absorbed_by["a"], 2.0, rtol=1e-10)
    np.testing.assert_allclose(combo.absorbed_by["b_mm"], -3e-3, rtol=1e-10)
    assert (dead.name, dead.absorbed_by, dead.reason) == ("dead", {}, "no effect on the measured components")


def test_rank_does_not_depend_on_column_units():
    rng = np.random.default_rng(1)
    jac = rng.normal(size=(30, 6))
    jac[:, 5] = jac[:, 0] + jac[:, 1]
    for scale in (1e-6, 1.0, 1e6):
        scaled = jac * np.array([1, 1, 1, 1, scale, 1])
        assert jaxcal.identifiability(scaled).rank == 5


def test_rounding_noise_column_is_no_effect_not_identifiable():
    rng = np.random.default_rng(2)
    jac = rng.normal(size=(30, 3)) * 1e6
    jac[:, 2] = rng.normal(size=30) * 1e-10
    report = jaxcal.identifiability(jac)
    assert report.rank == 2
    assert report.unidentifiable[0].reason == "no effect on the measured components"


def test_bad_jacobians_are_rejected_with_the_culprit():
    with pytest.raises(jaxcal.JaxcalInputError, match="must be 2-D"):
        jaxcal.identifiability(np.zeros(5))
    jac = np.ones((4, 3))
    jac[2, 1] = np.nan
    with pytest.raises(jaxcal.JaxcalInputError, match="row 2, column 1: p1"):
        jaxcal.identifiability(jac)
    with pytest.raises(jaxcal.JaxcalInputError, match="2 names for 3"):
        jaxcal.identifiability(np.ones((4, 3)), names=["a", "b"])


def _report(manipulator, dof, n_poses=40, seed=0):
    params = manipulator.nominal_parameters()
    measurement = jaxcal.Measurement(dof=dof, tool_point=manipulator.measurement_point)
    tasks = jaxcal.sample_tasks(manipulator, jax.random.PRNGKey(seed), n_poses)
    q = jaxcal.inverse_kinematics(manipulator, params, tasks).actuators
    jac = jaxcal.identification_jacobian(manipulator, params, q, measurement)
    assert bool(jac.converged.all())
    return jaxcal.identifiability(jac.weighted(measurement), jaxcal.parameter_names(params)), jac


@pytest.fixture(scope="module")
def three_prs_reports():
    manipulator = jaxcal.ThreePRS()
    return {dof: _report(manipulator, dof) for dof in (6, 5, 3)}


def test_three_prs_six_dof_has_the_papers_33_identifiable_parameters(three_prs_reports):
    report, _ = three_prs_reports[6]
    assert report.n_params == 36
    assert report.rank == 33
    # Per chain, moving the rail's base point along the (vertical) rail is the same as an
    # actuator zero offset: the three eliminated parameters and their combinations.
    eliminated = {item.name: item.absorbed_by for item in report.unidentifiable}
    assert set(eliminated) == {f"base_point[{i}].z" for i in range(3)}
    for i in range(3):
        (coefficient,) = eliminated[f"base_point[{i}].z"].values()
        assert list(eliminated[f"base_point[{i}].z"]) == [f"actuator_offset[{i}]"]
        np.testing.assert_allclose(coefficient, 1.0, rtol=1e-9)
    # A clear gap between the weakest identifiable direction and the null space.
    s = report.singular_values
    assert s[report.rank - 1] / s[0] > 1e-7 and s[report.rank] / s[0] < 1e-12


def test_three_prs_five_dof_loses_the_rotation_of_the_joint_triangle(three_prs_reports):
    # Without gamma, turning the platform-joint triangle about the platform normal (each
    # joint c_i -> Rz(eps) c_i) has the same effect as turning the platform frame about its
    # normal, which only gamma shows: that direction is in the 5-DOF null space only.
    report5, jac5 = three_prs_reports[5]
    report6, jac6 = three_prs_reports[6]
    params = jaxcal.ThreePRS().nominal_parameters()
    names = jaxcal.parameter_names(params)
    direction = np.zeros(len(names))
    for i in range(3):
        x, y = np.asarray(params.platform_joint[i, :2])
        direction[names.index(f"platform_joint[{i}].x")] = -y
        direction[names.index(f"platform_joint[{i}].y")] = x
    effect5 = np.asarray(jac5.jacobian) @ direction
    effect6 = np.asarray(jac6.jacobian) @ direction
    assert np.max(np.abs(effect5)) < 1e-12
    assert np.max(np.abs(effect6)) > 1e-3
    assert report5.rank == report6.rank - 1


def test_fewer_measured_components_never_identify_more(three_prs_reports):
    ranks = [three_prs_reports[dof][0].rank for dof in (6, 5, 3)]
    assert ranks == sorted(ranks, reverse=True)


def test_solar_tracker_six_dof_redundancies_follow_from_its_geometry():
    manipulator = jaxcal.SolarTracker()
    report, _ = _report(manipulator, 6)
    eliminated = {item.name: item.absorbed_by for item in report.unidentifiable}
    # The three RU axes meet in the U centre, so the chain is a spherical joint about it:
    # - points slid along their own axes change nothing (3);
    no_effect = {"column_axis_point.z", "first_axis_point.x", "second_axis_point.y"}
    # - any three concurrent axes span the same rotations, so the U axis directions and the
    #   platform's home orientation change nothing either (passive joints re-adjust) (7);
    no_effect |= {f"{axis}_axis_direction.{c}" for axis in ("first", "second") for c in ("azimuth", "elevation")}
    no_effect |= {f"platform_home_orientation.{c}" for c in ("alpha", "beta", "gamma")}
    for name in no_effect:
        assert eliminated[name] == {}, name
    # - tilting the column axis matters only through where it passes the U centre, at
    #   column_height above its foot point: tilt about x by e == foot point y by -h e (2);
    height = manipulator.column_height
    np.testing.assert_allclose(eliminated["column_axis_tilt.about_x"]["column_axis_point.y"], -height, rtol=1e-9)
    np.testing.assert_allclose(eliminated["column_axis_tilt.about_y"]["column_axis_point.x"], height, rtol=1e-9)
    # - base points along their rails are actuator offsets (2).
    np.testing.assert_allclose(eliminated["prs_base_point.z"]["prs_actuator_offset"], 1.0, rtol=1e-9)
    np.testing.assert_allclose(eliminated["pus_base_point.z"]["pus_actuator_offset"], 1.0, rtol=1e-9)
    assert report.n_params == 43
    assert report.rank == 43 - 14


@pytest.mark.parametrize("name", ["3prs", "ru-pus-prs", "hexapod"])
def test_the_shipped_base_sets_are_the_computed_ones(name, monkeypatch):
    # The base sets a built-in model ships (so that a first calibration need not find them)
    # are found again here from the Jacobians at 50 random poses, with the shipped table out
    # of the way; a change of a model's geometry or of the selection that moves them fails.
    from jaxcal._identification import identifiability as _identifiability

    model = jaxcal.get_model(name)
    assert jaxcal.internal.base_parameter_indices(model, 6) == _identifiability.shipped_base_set(model, "nominal", 6, 50, 0)
    monkeypatch.setattr(_identifiability, "shipped_base_set", lambda *args: None)
    compute_nominal = _identifiability.base_parameter_indices.__wrapped__
    compute_generic = _identifiability.generic_base_indices.__wrapped__
    n = len(jaxcal.parameter_names(model.nominal_parameters()))
    for dof in (6, 5, 3):
        nominal = compute_nominal(model, dof)
        generic = compute_generic(model, dof, nominal)
        excluded = type(model).base_set_exclusions
        assert nominal == tuple(i for i in range(n) if i not in excluded["nominal"][dof]), dof
        assert generic == tuple(i for i in range(n) if i not in excluded["generic"][dof]), dof


def test_a_model_off_its_default_geometry_has_its_base_sets_computed():
    # The shipped table holds for the default instance only: a 3-PRS built with other rails
    # has its sets computed (shipped_base_set declines it).
    from jaxcal._identification import identifiability as _identifiability

    other = jaxcal.ThreePRS(rail_spacing=2.0)
    assert _identifiability.shipped_base_set(other, "nominal", 6, 50, 0) is None
    assert _identifiability.shipped_base_set(jaxcal.ThreePRS(), "nominal", 6, 51, 0) is None
    assert len(_identifiability.shipped_base_set(jaxcal.ThreePRS(), "nominal", 6, 50, 0)) == 33
