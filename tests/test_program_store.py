"""The program store (jaxcal/_programs.py): a stored program is loaded instead of traced, and a
changed source, static option or shape never loads a stale one."""

import json
import os
import pickle
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcal
from jaxcal._core import programs as _programs

TRACES = []


def _scaled_sum(x, factor: float, offset):
    TRACES.append(factor)  # runs once per trace, never for a loaded program
    return {"value": jnp.sum(x) * factor + offset, "factor": factor}


@pytest.fixture
def store(tmp_path, monkeypatch):
    """A fresh store in ``tmp_path``, with this test module's functions keyable, restored after."""
    previous = _programs.program_store_directory()
    monkeypatch.setattr(_programs, "_KEYABLE_MODULES", _programs._KEYABLE_MODULES + (__name__.split(".")[0],))
    jaxcal.internal.enable_program_store(tmp_path / "programs")
    TRACES.clear()
    yield tmp_path / "programs"
    jaxcal.internal.enable_program_store(previous)


def _fresh_program():
    """The same function as a new Program: what a new process would have."""
    return _programs.program(_scaled_sum)


def test_a_stored_program_is_loaded_without_tracing(store):
    x = np.arange(4.0)
    first = _fresh_program()(x, 2.0, jnp.asarray(1.0))
    assert TRACES == [2.0] and len(os.listdir(store)) == 1
    second = _fresh_program()(x + 1.0, 2.0, jnp.asarray(0.5))
    assert TRACES == [2.0]  # loaded, not traced
    assert float(first["value"]) == 13.0 and float(second["value"]) == 20.5
    assert second["factor"] == 2.0  # the output's static part comes back too


def test_a_changed_static_option_or_shape_is_a_new_program(store):
    _fresh_program()(np.arange(4.0), 2.0, jnp.asarray(1.0))
    out = _fresh_program()(np.arange(4.0), 3.0, jnp.asarray(1.0))
    assert float(out["value"]) == 19.0
    out = _fresh_program()(np.arange(5.0), 3.0, jnp.asarray(1.0))
    assert float(out["value"]) == 31.0
    assert TRACES == [2.0, 3.0, 3.0] and len(os.listdir(store)) == 3


def test_a_changed_source_never_loads_a_stale_program(store, monkeypatch):
    _fresh_program()(np.arange(4.0), 2.0, jnp.asarray(1.0))
    # Overwrite the stored program with one that computes something else: under the same key
    # it would be loaded (and give 99), under another key it must not be.
    [name] = os.listdir(store)
    exported = jax.export.export(jax.jit(lambda x, o: [jnp.asarray(99.0) + 0 * o]))(np.arange(4.0), jnp.asarray(1.0))
    skeleton = {"value": _programs._Slot(0), "factor": 2.0}
    (store / name).write_bytes(pickle.dumps((exported.serialize(), skeleton)))
    assert float(_fresh_program()(np.arange(4.0), 2.0, jnp.asarray(1.0))["value"]) == 99.0  # the key is what decides
    monkeypatch.setattr(_programs, "_environment_digest", lambda: b"another source")
    assert float(_fresh_program()(np.arange(4.0), 2.0, jnp.asarray(1.0))["value"]) == 13.0
    assert TRACES == [2.0, 2.0]


def test_a_corrupt_file_is_traced_again(store):
    _fresh_program()(np.arange(4.0), 2.0, jnp.asarray(1.0))
    [name] = os.listdir(store)
    (store / name).write_bytes(b"not a program")
    assert float(_fresh_program()(np.arange(4.0), 2.0, jnp.asarray(1.0))["value"]) == 13.0
    assert TRACES == [2.0, 2.0]


def test_what_cannot_be_keyed_is_not_stored(store):
    # A function in the static arguments (a user's visibility test, say) has no source in the
    # key; nor has a lambda as the program itself.
    def _user_function(x):
        return x

    out = _fresh_program()(np.arange(4.0), 2.0, jnp.asarray(1.0))
    assert float(out["value"]) == 13.0
    before = len(os.listdir(store))
    assert not _programs._pickled_if_keyable(("name", _user_function))
    assert not _programs._pickled_if_keyable(("name", type("UserModel", (), {"__module__": "jaxcal_user_model_ab12"})()))
    assert _programs._pickled_if_keyable(("name", jaxcal.get_model("3prs")))
    lam = _programs.program(lambda x: x * 2.0)
    assert float(lam(jnp.asarray(2.0))) == 4.0
    assert len(os.listdir(store)) == before


def test_under_a_trace_the_program_is_traced_with_its_caller(store):
    program = _fresh_program()
    out = jax.jit(lambda x: program(x, 2.0, jnp.asarray(1.0))["value"])(jnp.arange(4.0))
    vmapped = jax.vmap(lambda x: program(x, 2.0, jnp.asarray(1.0))["value"])(jnp.ones((3, 4)))
    assert float(out) == 13.0 and np.allclose(np.asarray(vmapped), 9.0)
    assert len(os.listdir(store)) == 0


def test_a_warm_calibration_loads_its_programs_and_gives_the_same_result(tmp_path):
    """Two processes of ``jaxcal calibrate`` on a fresh cache: the second traces none of the
    stored programs (no 'Finished tracing' of a jaxcal program in JAX's log) and writes the
    same result."""
    env = dict(os.environ, JAXCAL_CACHE_DIR=str(tmp_path / "cache"))
    data, truth = tmp_path / "m.csv", tmp_path / "t.json"
    run = [sys.executable, "-m", "jaxcal"]
    subprocess.run(run + ["simulate", "--model", "3prs", "--dof", "6", "--poses", "20", "--seed", "3",
                          "--out", str(data), "--truth", str(truth)], check=True, env=env, capture_output=True)
    results = []
    logs = []
    for i in range(2):
        out = tmp_path / f"r{i}.json"
        done = subprocess.run(run + ["calibrate", str(data), "--model", "3prs", "--out", str(out)],
                              env=dict(env, JAX_LOG_COMPILES="1"), capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        results.append(json.loads(out.read_text()))
        logs.append([line for line in done.stderr.splitlines() if "Finished tracing" in line])
    assert results[0] == results[1]
    # The first process traces the Jacobian program for the store; the second only the few
    # lines that call the loaded one.
    assert [line for line in logs[0] if "tracing stored__weighted_rows " in line], logs[0]
    assert not [line for line in logs[1] if "tracing stored_" in line], logs[1]
    assert os.listdir(tmp_path / "cache" / "jaxcal-programs")


def test_this_jaxlib_takes_the_compiler_options():
    # If a jaxlib drops the option, jaxcal goes on without it (compiler_options() is empty):
    # this test says so, so that the choice is made again rather than lost silently.
    assert _programs.compiler_options() == _programs.COMPILER_OPTIONS
