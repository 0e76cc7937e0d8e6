"""Seeds of any size: the key of every seed below 2**63 is JAX's own, larger ones are keys too,
and anything that is not a non-negative integer is refused by name (library and command)."""

import jax
import numpy as np
import pytest

import jaxcal
from jaxcal._core.seeds import key_from_seed
from jaxcal._measurement.simulation import keys_from_seed

from conftest import run_cli


@pytest.mark.parametrize("seed", [0, 1, 7, 2**31, 2**32 - 1, 2**32, 2**40 + 5, 2**63 - 1])
def test_a_seed_jax_takes_gives_jax_s_key(seed):
    np.testing.assert_array_equal(np.asarray(key_from_seed(seed)), np.asarray(jax.random.PRNGKey(seed)))
    np.testing.assert_array_equal(np.asarray(key_from_seed(np.uint64(seed))), np.asarray(jax.random.PRNGKey(seed)))


def test_seeds_of_any_size_give_distinct_deterministic_keys():
    seeds = [2**63, 2**64 - 1, 2**64, 2**64 + 1, 18446744073709551617 * 3, 10**40, 10**400]
    keys = [tuple(np.asarray(key_from_seed(s)).tolist()) for s in seeds]
    assert len(set(keys)) == len(seeds)
    assert keys == [tuple(np.asarray(key_from_seed(s)).tolist()) for s in seeds]
    assert all(np.asarray(key_from_seed(s)).dtype == np.uint32 for s in seeds)
    draws = [float(jax.random.uniform(key_from_seed(s))) for s in seeds[:3]]
    assert len(set(draws)) == 3


@pytest.mark.parametrize("seed", [-1, True, 1.5, "3", None])
def test_what_is_not_a_seed_is_refused_by_name(seed):
    with pytest.raises(jaxcal.JaxcalInputError, match="seed must be a whole number >= 0"):
        key_from_seed(seed)
    with pytest.raises(jaxcal.JaxcalInputError, match="seed must be a whole number >= 0"):
        keys_from_seed(seed)


def test_the_command_takes_a_seed_of_any_size(capsys, tmp_path):
    for seed in ("9223372036854775808", "18446744073709551617"):
        out = tmp_path / f"meas-{seed}.csv"
        code, _, err = run_cli(capsys, "simulate", "--model", "3prs", "--dof", "6", "--poses", "40", "--seed", seed,
                               "--out", out, "--truth", tmp_path / f"truth-{seed}.json")
        assert code == 0, err
        assert out.exists()
    first, second = (tmp_path / f"meas-{s}.csv" for s in ("9223372036854775808", "18446744073709551617"))
    assert first.read_text() != second.read_text()


@pytest.mark.parametrize("command", [["simulate", "--model", "3prs"], ["design", "poses", "--model", "3prs"],
                                     ["identifiability", "--model", "3prs"]])
@pytest.mark.parametrize("seed, shown", [("-1", "'-1'"), ("1.5", "'1.5'"), ("ten", "'ten'")])
def test_the_command_refuses_what_is_not_a_seed_in_one_line(capsys, command, seed, shown):
    from jaxcal.cli import main

    with pytest.raises(SystemExit) as exit_:  # argparse's own refusal
        main([*command, "--seed", seed])
    out, err = capsys.readouterr()
    assert exit_.value.code == 2 and out == ""
    # argparse's usage, then one line of error.
    assert err.strip().splitlines()[-1].endswith(f"error: argument --seed: must be a whole number >= 0, got {shown}")
    assert "Traceback" not in err
