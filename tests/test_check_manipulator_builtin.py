"""jaxcal.testing.check_manipulator passes on the built-in models (the hexapod's check is in
test_hexapod.py, the walk-through's model's in test_walkthrough.py)."""

import pytest

import jaxcal
from jaxcal.testing import check_manipulator


@pytest.mark.parametrize("name", ["3prs", "ru-pus-prs"])
def test_built_in_models_keep_the_contract(name):
    summary = check_manipulator(jaxcal.get_model(name))
    # docs/models.md's claim for both (Output ranges): loop-closure condition numbers below 1e3 on the grid.
    assert summary.max_constraint_condition < 1e3 and summary.max_inverse_condition < 1e3
    assert summary.max_round_trip_error < 1e-9 and summary.jacobian_error < 1e-6
    assert summary.scale_error == 0.0  # every length a parameter in m, every angle in rad
