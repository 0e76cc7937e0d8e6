"""jaxcal.configure() (precision) and jaxcal.internal.limit_threads() (jaxlib 0.10's workaround):
what each sets, and the XLA setting neither must set."""

import json
import os
import subprocess
import sys
import textwrap

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# With --xla_cpu_multi_thread_eigen=false, jaxlib 0.10.2 computes the first of two outputs
# that both transpose one dot_general wrong (by O(1)); jaxcal's sweeps build exactly that
# pattern (vmap of A.T @ v with A shared by the grid). configure() must not set that flag.
_PRODUCT_TWICE = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    import jaxcal
    limited = jaxcal.internal.limit_threads(force=sys.argv[1] == "force") if sys.argv[1] != "none" else False
    jaxcal.configure()
    import jax
    V = np.random.default_rng(1).standard_normal((3, 33))
    A = np.random.default_rng(2).standard_normal((33, 33))
    twice = jax.jit(jax.vmap(lambda v, A: (lambda s: (s, s))(A.T @ v), in_axes=(0, None)))
    first, second = twice(V, A)
    expected = V @ A
    print(json.dumps({"x64": bool(jax.config.jax_enable_x64), "limited": limited,
                      "openblas": __import__("os").environ.get("OPENBLAS_NUM_THREADS"),
                      "nproc": __import__("os").environ.get("NPROC"),
                      "error": float(max(np.abs(np.asarray(first) - expected).max(),
                                         np.abs(np.asarray(second) - expected).max()))}))
    """
)


def _run(env_extra=None, threads="force"):
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "OPENBLAS_NUM_THREADS", "NPROC")}
    env.update(env_extra or {})
    done = subprocess.run([sys.executable, "-c", _PRODUCT_TWICE, threads], capture_output=True, text=True, env=env,
                          cwd=ROOT)
    assert done.returncode == 0, done.stderr
    import json

    return json.loads(done.stdout.strip().splitlines()[-1])


def test_limit_threads_sets_one_xla_and_one_openblas_thread_and_keeps_products_right():
    result = _run(threads="force")
    assert result["x64"] is True and result["limited"] is True
    assert result["openblas"] == "1" and result["nproc"] == "1"
    assert result["error"] < 1e-12


def test_configure_sets_float64_and_nothing_else():
    result = _run(threads="none")
    assert result["x64"] is True and result["openblas"] is None and result["nproc"] is None
    assert result["error"] < 1e-12


def test_the_thread_limit_is_gated_on_the_jaxlib_series_that_needs_it():
    from jaxcal._core.threads import needs_thread_limit

    assert needs_thread_limit("0.10.2") and needs_thread_limit("0.10.0")
    assert not needs_thread_limit("0.11.0") and not needs_thread_limit("0.4.38")
    result = _run(threads="auto")  # the installed jaxlib decides
    assert result["limited"] is needs_thread_limit()
    assert (result["nproc"] == "1") is needs_thread_limit()


def test_the_xla_flag_configure_avoids_still_breaks_that_product():
    # The reason above, kept observable: if a later jaxlib fixes it, this test says so and the
    # flag (faster under load) can be reconsidered.
    result = _run({"XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false"})
    assert result["error"] > 1.0


_CACHE_PROBE = """
import json, sys
import jax
from jax import monitoring
import jaxcal
events = {}
monitoring.register_event_listener(lambda name, **kw: events.__setitem__(name, events.get(name, 0) + 1))
jaxcal.configure(compilation_cache=sys.argv[1])
manipulator = jaxcal.get_model("3prs")
inverse = jaxcal.inverse_kinematics(manipulator, manipulator.nominal_parameters(), jaxcal.task_grid(manipulator, 2))
jax.block_until_ready(inverse.actuators)
print(json.dumps(events))
"""


def test_a_second_process_loads_its_programs_from_the_persistent_cache(tmp_path):
    # The first process compiles and writes its programs; the second, with the same programs,
    # finds every one of them in the cache and compiles none.
    def run():
        result = subprocess.run([sys.executable, "-c", _CACHE_PROBE, str(tmp_path / "cache")],
                                capture_output=True, text=True, timeout=300)
        assert result.returncode == 0, result.stderr[-2000:]
        return json.loads(result.stdout.strip().splitlines()[-1])

    first, second = run(), run()
    requests = first["/jax/compilation_cache/compile_requests_use_cache"]
    assert first.get("/jax/compilation_cache/cache_misses", 0) >= 1
    assert second.get("/jax/compilation_cache/cache_misses", 0) == 0
    assert second["/jax/compilation_cache/cache_hits"] == requests >= 1


def _jaxcal_fk(env):
    done = subprocess.run([sys.executable, "-m", "jaxcal", "fk", "--model", "3prs", "--q", "0.3,0.3,0.3"],
                          capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    return done


def test_the_command_keeps_its_programs_in_the_user_cache_by_default(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "JAXCAL_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path / "xdg")
    _jaxcal_fk(env)
    default = tmp_path / "xdg" / "jaxcal" / "xla"
    assert default.is_dir() and any(default.iterdir())  # programs written there
    assert default.stat().st_mode & 0o077 == 0  # private: JAX loads what it finds as code


def test_the_cache_directory_the_command_chooses(monkeypatch, tmp_path, capsys):
    # What the command asks for, in this process, with the cache itself left alone.
    import jaxcal.cli

    chosen = []
    monkeypatch.setattr(jaxcal.internal, "enable_compilation_cache", chosen.append)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.delenv("JAXCAL_CACHE_DIR", raising=False)
    jaxcal.cli._configure_process()
    assert chosen == [str(tmp_path / "jaxcal" / "xla")]
    monkeypatch.setenv("JAXCAL_CACHE_DIR", str(tmp_path / "mine"))
    jaxcal.cli._configure_process()
    assert chosen[-1] == str(tmp_path / "mine")
    for off in ("off", "", " OFF ", "0", "none"):
        monkeypatch.setenv("JAXCAL_CACHE_DIR", off)
        jaxcal.cli._configure_process()
    assert len(chosen) == 2

    def unusable(directory):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(jaxcal.internal, "enable_compilation_cache", unusable)
    monkeypatch.setenv("JAXCAL_CACHE_DIR", str(tmp_path / "locked"))
    jaxcal.cli._configure_process()  # a warning, not a failure
    assert "warning: no compilation cache" in capsys.readouterr().err


def test_a_cache_directory_that_cannot_be_made_is_a_warning_not_a_failure(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    done = _jaxcal_fk(dict(os.environ, JAXCAL_CACHE_DIR=str(blocker / "cache")))
    assert "warning: no compilation cache" in done.stderr
    assert "z" in done.stdout  # the pose was printed
