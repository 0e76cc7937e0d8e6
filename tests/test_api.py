"""The library's manners: nothing global at import, a sorted and documented public API, typed
results, no reach into other modules' private functions, files with the umask's mode."""

import ast
import inspect
import os
import stat
import subprocess
import sys

import pytest

import jaxcal
import jaxcal.study
import jaxcal.testing

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGE = os.path.join(ROOT, "jaxcal")

_IMPORT_CHECK = """
import os, signal, sys, warnings
import jax
import numpy as np
before = dict(os.environ)
x64 = jax.config.jax_enable_x64
numpy_state = (np.geterr(), np.get_printoptions())
handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGPIPE)}
filters = list(warnings.filters)
import jaxcal, jaxcal.study, jaxcal.testing
assert dict(os.environ) == before, {k: v for k, v in os.environ.items() if before.get(k) != v}
assert jax.config.jax_enable_x64 == x64
assert (np.geterr(), np.get_printoptions()) == numpy_state
assert {s: signal.getsignal(s) for s in handlers} == handlers
assert list(warnings.filters) == filters
print("ok")
"""


def test_importing_jaxcal_changes_nothing_global():
    # jax itself sets a few variables when it is imported; jaxcal adds none, and leaves
    # float64 off until configure() is called.
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "XLA_FLAGS")}
    done = subprocess.run([sys.executable, "-c", _IMPORT_CHECK], capture_output=True, text=True, env=env, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok"


def test_without_configure_jaxcal_refuses_to_compute_in_float32():
    code = "import jaxcal; r = jaxcal.ThreePRS(); jaxcal.forward_kinematics(r, r.nominal_parameters(), [0.1, 0.1, 0.1])"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert done.returncode != 0
    assert "jaxcal computes in float64" in done.stderr and "jaxcal.configure()" in done.stderr


@pytest.mark.parametrize("module", [jaxcal, jaxcal.measurements, jaxcal.study, jaxcal.testing], ids=lambda m: m.__name__)
def test_public_names_are_sorted_and_exist(module):
    assert list(module.__all__) == sorted(module.__all__)
    for name in module.__all__:
        assert hasattr(module, name), name


def test_the_api_page_is_up_to_date():
    done = subprocess.run([sys.executable, os.path.join(ROOT, "docs", "generate_api.py"), "--check"],
                          capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    page = open(os.path.join(ROOT, "docs", "api.md"), encoding="utf-8").read()
    for name in jaxcal.__all__:
        assert f"### `{name}" in page, name


def _python_files():
    for folder, _, files in os.walk(PACKAGE):
        for name in files:
            if name.endswith(".py"):
                yield os.path.join(folder, name)


def test_no_module_imports_another_modules_private_names():
    offences = []
    for path in _python_files():
        tree = ast.parse(open(path, encoding="utf-8").read(), path)
        folder = os.path.dirname(path)
        for node in ast.walk(tree):
            if not isinstance(node, ast.ImportFrom):
                continue
            base = folder
            for _ in range(max(node.level - 1, 0)):
                base = os.path.dirname(base)
            for part in (node.module or "").split("."):
                if part:
                    base = os.path.join(base, part)
            for alias in node.names:
                name = alias.name
                is_module = os.path.exists(os.path.join(base, name + ".py")) or os.path.isdir(os.path.join(base, name))
                if name.startswith("_") and not name.startswith("__") and not is_module:
                    offences.append(f"{os.path.relpath(path, ROOT)}: from {node.module} import {name}")
    assert not offences, offences


#: Functions whose dict is data (a name -> value map), not a result.
NAME_VALUE_MAPS = {"parameters_as_dict"}


def test_public_functions_do_not_return_dicts():
    # The annotation says what a function returns; results are Modules or named tuples.
    for module in (jaxcal, jaxcal.study, jaxcal.testing):
        for name in module.__all__:
            value = getattr(module, name)
            if inspect.isfunction(value) and name not in NAME_VALUE_MAPS:
                returned = inspect.signature(value).return_annotation
                assert returned is not dict and returned != "dict", f"{module.__name__}.{name} returns a dict"


def _umask():
    current = os.umask(0o022)
    os.umask(current)
    return current


def test_atomic_writes_give_new_files_the_umask_mode_and_keep_an_existing_mode(tmp_path):
    new = tmp_path / "new.txt"
    jaxcal.write_atomic(str(new), "hello\n")
    assert stat.S_IMODE(os.stat(new).st_mode) == 0o666 & ~_umask()
    assert new.read_text() == "hello\n"
    os.chmod(new, 0o640)
    jaxcal.write_atomic(str(new), "again\n", force=True)
    assert stat.S_IMODE(os.stat(new).st_mode) == 0o640 and new.read_text() == "again\n"
    with pytest.raises(jaxcal.JaxcalInputError, match="exists; pass --force"):
        jaxcal.write_atomic(str(new), "no")
    with pytest.raises(jaxcal.JaxcalInputError, match="is a directory"):
        jaxcal.write_atomic(str(tmp_path), "no", force=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["new.txt"]  # no temporary left


def test_files_written_by_a_command_under_umask_077_are_private(tmp_path):
    code = (
        "import os, sys; os.umask(0o077); from jaxcal.cli import main; "
        f"sys.exit(main(['simulate', '--model', '3prs', '--poses', '6', '--out', {str(tmp_path / 'm.csv')!r}, "
        f"'--truth', {str(tmp_path / 't.json')!r}]))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    for name in ("m.csv", "t.json"):
        assert stat.S_IMODE(os.stat(tmp_path / name).st_mode) == 0o600


def test_the_version_is_the_packages_one():
    import importlib.metadata
    import re

    with open(os.path.join(ROOT, "pyproject.toml")) as handle:  # tomllib is Python 3.11+
        declared = re.search(r'^version = "([^"]+)"$', handle.read(), re.MULTILINE).group(1)
    assert jaxcal.__version__ == importlib.metadata.version("jaxcal") == declared
