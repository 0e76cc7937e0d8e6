"""Tolerances as priors (issue 16): MAP identification, its identity with ridge, the prior file."""

import json

import jax
import numpy as np
import pytest

import jaxcal
from conftest import run_cli


@pytest.fixture(scope="module")
def case():
    robot = jaxcal.get_model("3prs")
    nominal = robot.nominal_parameters()
    true = jaxcal.perturb_parameters(nominal, jax.random.PRNGKey(1))  # 0.1 mm, 1 mrad std
    measurement = jaxcal.Measurement(dof=6, tool_point=robot.measurement_point)
    data, ok = jaxcal.simulate_measurements(robot, true, measurement, jax.random.PRNGKey(2), 40)
    assert bool(ok)
    return robot, nominal, true, measurement, data


def _max_position_error(robot, params, true):
    return float(jaxcal.output_errors(robot, params, true, jaxcal.task_grid(robot, 5)).statistics().max_position_error)


def test_ridge_is_map_with_a_uniform_prior_in_scaled_coordinates(case):
    robot, nominal, true, measurement, data = case
    plain = jaxcal.CalibrationProblem(robot, measurement, data)
    mu = 1e-3
    std = np.full(len(jaxcal.parameter_names(nominal)), np.inf)
    std[np.asarray(plain.identified)] = 1.0 / (np.sqrt(mu) * np.asarray(plain.column_scale))
    prior = jaxcal.CalibrationProblem(robot, measurement, data, prior=std)
    np.testing.assert_array_equal(prior.column_scale, plain.column_scale)  # the data rows' scale
    assert prior.initial.jacobian.shape == (plain.initial.jacobian.shape[0] + plain.n_identified, plain.n_identified)
    map_estimate = jaxcal.identify(prior, jaxcal.internal.LeastSquares())
    ridge = jaxcal.identify(plain, jaxcal.internal.Ridge(mu))
    assert bool(map_estimate.converged) and bool(ridge.converged)
    np.testing.assert_allclose(map_estimate.coordinates, ridge.coordinates, atol=1e-8)


def test_map_with_the_true_tolerances_beats_least_squares(case):
    robot, nominal, true, measurement, data = case
    std = jaxcal.internal.prior_standard_deviations(nominal, default={"m": 1e-4, "rad": 1e-3})
    map_result = jaxcal.identify(jaxcal.CalibrationProblem(robot, measurement, data, prior=std), jaxcal.internal.LeastSquares())
    assert bool(map_result.converged)
    # Over 8 machines (one vmapped batch, 40 poses each): the max position error over the
    # output range, MAP with the true tolerances against least squares.
    identified = jaxcal.internal.resolve_identified(robot, measurement, "complete")
    grid = jaxcal.task_grid(robot, 5)

    def trial(key):
        error_key, data_key = jax.random.split(key)
        machine = jaxcal.perturb_parameters(nominal, error_key)
        sample, _ = jaxcal.simulate_measurements(robot, machine, measurement, data_key, 40)
        errors = []
        for prior in (std, None):
            fit = jaxcal.identify(jaxcal.CalibrationProblem(robot, measurement, sample, identified, prior=prior),
                                  jaxcal.internal.LeastSquares())
            errors.append(jaxcal.output_errors(robot, fit.params, machine, grid).statistics().max_position_error)
        return errors[0], errors[1]

    with_prior, plain = (np.asarray(e) for e in jax.jit(jax.vmap(trial))(jax.random.split(jax.random.PRNGKey(21), 8)))
    assert np.all(np.isfinite(with_prior)) and np.all(np.isfinite(plain))
    assert np.median(with_prior) < 0.7 * np.median(plain), (with_prior, plain)
    assert np.sum(with_prior < plain) >= 7, (with_prior, plain)
    # The posterior's standard errors are below the prior's.
    problem = jaxcal.CalibrationProblem(robot, measurement, data, prior=std)
    uncertainty = jaxcal.parameter_uncertainty(problem, map_result)
    assert np.all(uncertainty.standard_errors <= np.asarray(std)[np.asarray(problem.identified)] * 1.5)


def test_prior_standard_deviations_later_sections_win(case):
    nominal = case[1]
    names = jaxcal.parameter_names(nominal)
    std = jaxcal.internal.prior_standard_deviations(
        nominal, parameters={"link_length[1]": 5e-6}, kinds={"link_length": 2e-5}, default={"m": 1e-4}
    )
    assert std[names.index("link_length[0]")] == 2e-5 and std[names.index("link_length[1]")] == 5e-6
    assert std[names.index("base_point[0].x")] == 1e-4
    assert np.isinf(std[[u == "rad" for u in jaxcal.parameter_units(nominal)]]).all()


def _prior_file(tmp_path, payload):
    path = tmp_path / "prior.json"
    path.write_text(json.dumps(payload))
    return str(path)


def test_read_prior_units_and_refusals(tmp_path):
    robot = jaxcal.get_model("3prs")
    names = jaxcal.parameter_names(robot.nominal_parameters())
    std = jaxcal.io.read_prior(_prior_file(tmp_path, {
        "default": {"m": "0.1 mm", "rad": "1 mrad"}, "kinds": {"link_length": "20 um"},
        "parameters": {"link_length[0]": 1e-6, names[-1]: "0.05 mm"},
    }), robot)
    assert std[names.index("link_length[0]")] == 1e-6
    assert std[names.index("link_length[2]")] == pytest.approx(2e-5)
    assert std[names.index("actuator_offset[0]")] == pytest.approx(1e-4)
    refusals = {
        "no such parameter": {"parameters": {"link_length[7]": 1e-5}},
        "no such parameter kind": {"kinds": {"spring_stiffness": 1e-5}},
        "not one of 'rad'": {"parameters": {"rail_tilt[0].about_x": "0.1 mm"}},
        "needs a unit": {"default": {"m": "0.1 furlong"}},
        "positive finite": {"default": {"m": -1e-4}},
        "unknown key": {"tolerances": {}},
        "unknown unit": {"default": {"kg": 1.0}},
        "gives no std": {},
        "the prior std of link_length\\[0\\] is 1e-300 m, below the float64 resolution": {
            "parameters": {"link_length[0]": 1e-300}},
    }
    for message, payload in refusals.items():
        with pytest.raises(jaxcal.JaxcalInputError, match=message):
            jaxcal.io.read_prior(_prior_file(tmp_path, payload), robot)
    # JSON allows a key twice (Python keeps the last one): a prior file may not.
    twice = tmp_path / "twice.json"
    twice.write_text('{"default": {"m": 1e-4, "m": 1e-5}}')
    with pytest.raises(jaxcal.JaxcalInputError, match="the key 'm' appears twice in one object"):
        jaxcal.io.read_prior(str(twice), robot)


def test_cli_refuses_a_prior_for_a_parameter_the_model_lacks(tmp_path, capsys):
    meas = tmp_path / "meas.csv"
    robot = jaxcal.get_model("3prs")
    measurement = jaxcal.Measurement(dof=6, tool_point=robot.measurement_point)
    data, _ = jaxcal.simulate_measurements(robot, robot.nominal_parameters(), measurement, jax.random.PRNGKey(0), 40)
    jaxcal.io.write_measurements(str(meas), robot, measurement, data)
    prior = _prior_file(tmp_path, {"parameters": {"leg_offset[0]": "0.1 mm"}})  # a hexapod's parameter
    out = tmp_path / "result.json"
    code, _, err = run_cli(capsys, "calibrate", meas, "--model", "3prs", "--method", "ls", "--prior", prior,
                           "--out", out)
    assert code == 2
    assert "prior for parameter 'leg_offset[0]': the model has no such parameter" in err
    assert not out.exists() and not list(tmp_path.glob(".jaxcal-*"))
