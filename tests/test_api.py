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
    jaxcal.io.write_atomic(str(new), "hello\n")
    assert stat.S_IMODE(os.stat(new).st_mode) == 0o666 & ~_umask()
    assert new.read_text() == "hello\n"
    os.chmod(new, 0o640)
    jaxcal.io.write_atomic(str(new), "again\n", force=True)
    assert stat.S_IMODE(os.stat(new).st_mode) == 0o640 and new.read_text() == "again\n"
    with pytest.raises(jaxcal.JaxcalInputError, match="exists; pass --force"):
        jaxcal.io.write_atomic(str(new), "no")
    with pytest.raises(jaxcal.JaxcalInputError, match="is a directory"):
        jaxcal.io.write_atomic(str(tmp_path), "no", force=True)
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


#: The floors of the house, lowest first: a module imports only from its own floor or below.
#: ``jaxcal/__init__.py`` and ``jaxcal.internal`` sit on top of all of them.
LAYERS = (
    ("_core",),  # errors, arrays, compiled programs, configuration, seeds, sizes, user code
    ("_kinematics",),  # parameters, the manipulator, Newton's root, rotations, kinematics
    ("_measurement", "models"),  # measurement models, data, prediction, simulation; built-in models
    ("measurements",),  # the built-in instruments beyond the pose
    ("_identification",),  # Jacobian, identifiability, problem, datum, frames, robust loss, prior
    ("_calibration", "_evaluation"),  # solvers, methods, the loop, batches, rules, stages; errors, tables
    ("io",),  # every file format
    ("design", "study", "testing"),  # design studies, the reference study, contract checks
    ("cli", "__main__"),  # the command line
)
_FLOOR = {package: floor for floor, packages in enumerate(LAYERS) for package in packages}


def _module_name(path):
    parts = os.path.relpath(path, ROOT)[:-3].split(os.sep)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imported_modules(path, top_level_only=False):
    """The jaxcal modules ``path`` imports (relative imports resolved)."""
    name = _module_name(path)
    package = name if path.endswith("__init__.py") else name.rsplit(".", 1)[0]
    tree = ast.parse(open(path, encoding="utf-8").read(), path)
    nodes = tree.body if top_level_only else ast.walk(tree)
    for node in nodes:
        if isinstance(node, ast.ImportFrom) and node.level:
            base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
            target = ".".join(base + ([node.module] if node.module else []))
            if node.module:
                yield target
            else:
                yield from (f"{target}.{alias.name}" for alias in node.names)


def _floor_of(module):
    parts = module.split(".")
    if len(parts) < 2 or module == "jaxcal.internal":
        return len(LAYERS)  # the package's own namespace
    return _FLOOR.get(parts[1])


def test_every_module_sits_on_a_floor():
    for path in _python_files():
        assert _floor_of(_module_name(path)) is not None, f"{path} is on no floor of LAYERS"


def test_no_module_imports_from_a_floor_above_its_own():
    offences = []
    for path in _python_files():
        own = _floor_of(_module_name(path))
        for target in _imported_modules(path):
            floor = _floor_of(target)
            if floor is not None and floor > own:
                offences.append(f"{_module_name(path)} (floor {own}) imports {target} (floor {floor})")
    assert not offences, offences


def test_no_circular_imports():
    graph = {}
    for path in _python_files():
        graph[_module_name(path)] = {t for t in _imported_modules(path, top_level_only=True) if t.startswith("jaxcal")}
    state, cycles = {}, []

    def visit(node, trail):
        state[node] = "open"
        for nxt in sorted(graph.get(node, ())):
            if nxt not in graph:
                continue
            if state.get(nxt) == "open":
                cycles.append(trail[trail.index(nxt):] + [nxt] if nxt in trail else [node, nxt])
            elif nxt not in state:
                visit(nxt, trail + [nxt])
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    # A package's __init__ importing its own modules is no cycle: they import the modules, not it.
    cycles = [c for c in cycles if not all(m == c[0] or m.startswith(c[0] + ".") for m in c[1:]) and
              not any(a.startswith(b + ".") or b.startswith(a + ".") for a, b in zip(c, c[1:]))]
    assert not cycles, cycles


#: Arguments that carry arrays whose shape the signature states (jaxtyping).
_ARRAY_ARGUMENTS = {"actuators", "task", "targets", "tasks", "key"}


def test_public_functions_state_the_shapes_of_their_array_arguments():
    import jaxtyping

    unannotated = []
    for name in jaxcal.__all__:
        value = getattr(jaxcal, name)
        if not callable(value) or isinstance(value, type):
            continue
        for parameter in inspect.signature(value).parameters.values():
            if parameter.name in _ARRAY_ARGUMENTS:
                annotation = parameter.annotation
                shaped = getattr(annotation, "dim_str", None) is not None or any(
                    getattr(a, "dim_str", None) is not None for a in getattr(annotation, "__args__", ())
                ) or annotation is jaxtyping.PRNGKeyArray
                if not shaped:
                    unannotated.append(f"{name}({parameter.name})")
    assert not unannotated, unannotated
