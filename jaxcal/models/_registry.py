"""The manipulators jaxcal knows, by name, and models written outside jaxcal.

:func:`get_model` takes a built-in name (``MODELS``) or a class of your own,
``path/to/robot.py:ClassName`` or ``package.module:ClassName``; the command line's ``--model``
goes through it, so a model of your own works with every command without editing jaxcal.
"""

import hashlib
import importlib
import importlib.util
import os
import sys

from .._errors import JaxcalInputError
from .._manipulator import AbstractManipulator
from .._model_errors import one_line
from ._hexapod import Hexapod
from ._solar_tracker import SolarTracker
from ._three_prs import ThreePRS

#: The built-in models, by name.
MODELS = {cls.name: cls for cls in (ThreePRS, SolarTracker, Hexapod)}

#: Class constants a model's class must define (files and messages record ``name``).
_CLASS_CONSTANTS = (
    "name",
    "description",
    "actuator_names",
    "configuration_names",
    "task_components",
)


def get_model(name: str) -> AbstractManipulator:
    """A manipulator with its default design.

    **Arguments:**

    - `name`: a built-in model (see ``MODELS``: ``3prs``, ``ru-pus-prs``, ``hexapod``), or a
      class of your own, ``path/to/robot.py:ClassName`` (a Python file anywhere) or
      ``package.module:ClassName`` (an importable module). The class must subclass
      :class:`jaxcal.AbstractManipulator` and be constructible with no arguments.

    Raises :class:`jaxcal.JaxcalInputError`, with a one-line message naming what is wrong,
    for an unknown name, a file that does not exist or fails to run, a module that cannot be
    imported, a missing class, a class that is no manipulator, or a constructor that fails.
    """
    if not isinstance(name, str):
        raise JaxcalInputError(f"model must be a name (str), got {type(name).__name__}")
    if name in MODELS:
        return MODELS[name]()
    if ":" not in name:
        known = ", ".join(sorted(MODELS))
        raise JaxcalInputError(
            f"unknown model {name!r}; known models: {known}; or give a class of your own as "
            "path/to/robot.py:ClassName or package.module:ClassName"
        )
    source, _, class_name = name.rpartition(":")
    if not source or not class_name.isidentifier():
        raise JaxcalInputError(
            f"model {name!r}: expected path/to/robot.py:ClassName or package.module:ClassName"
        )
    is_file = source.endswith(".py") or "/" in source or os.sep in source
    module = _load_file(source) if is_file else _import_module(source)
    cls = getattr(module, class_name, None)
    if cls is None:
        found = sorted(
            k
            for k, v in vars(module).items()
            if isinstance(v, type)
            and issubclass(v, AbstractManipulator)
            and v is not AbstractManipulator
        )
        hint = (
            f" (manipulators there: {', '.join(found)})"
            if found
            else " (it defines no manipulator)"
        )
        raise JaxcalInputError(f"model {name!r}: {source} has no class {class_name!r}{hint}")
    if not (isinstance(cls, type) and issubclass(cls, AbstractManipulator)):
        raise JaxcalInputError(
            f"model {name!r}: {class_name} is not a subclass of jaxcal.AbstractManipulator"
        )
    missing = [c for c in _CLASS_CONSTANTS if not hasattr(cls, c)]
    if missing:
        raise JaxcalInputError(
            f"model {name!r}: class {class_name} does not define the class constant(s) "
            f"{', '.join(missing)}"
        )
    try:
        return cls()
    except Exception as error:
        raise JaxcalInputError(
            f"model {name!r}: {class_name}() failed: {one_line(error)}"
        ) from error


def _load_file(path: str):
    """The module defined by the Python file ``path``, executed once per version of the file.

    Its folder is on ``sys.path`` only while the file runs (so it can import modules beside
    it); the module is registered in ``sys.modules`` under a name derived from its absolute
    path, which dataclasses (and so equinox) need to resolve its annotations.
    """
    if not os.path.isfile(path):
        what = "is a folder, not a Python file" if os.path.isdir(path) else "not found"
        raise JaxcalInputError(f"model file {path!r} {what}")
    absolute = os.path.abspath(path)
    stat = os.stat(absolute)
    digest = hashlib.sha1(absolute.encode()).hexdigest()[:12]
    module_name = f"jaxcal_user_model_{digest}"
    version = (stat.st_mtime_ns, stat.st_size)
    cached = sys.modules.get(module_name)
    if cached is not None and getattr(cached, "__jaxcal_version__", None) == version:
        return cached
    spec = importlib.util.spec_from_file_location(module_name, absolute)
    if spec is None or spec.loader is None:
        raise JaxcalInputError(f"model file {path!r} cannot be loaded as a Python module")
    module = importlib.util.module_from_spec(spec)
    module.__jaxcal_version__ = version
    folder = os.path.dirname(absolute)
    sys.modules[module_name] = module
    sys.path.insert(0, folder)
    try:
        spec.loader.exec_module(module)
    except Exception as error:
        del sys.modules[module_name]
        raise JaxcalInputError(f"model file {path!r} failed to run: {one_line(error)}") from error
    finally:
        if folder in sys.path:
            sys.path.remove(folder)
    return module


def _import_module(module_name: str):
    try:
        return importlib.import_module(module_name)
    except Exception as error:
        raise JaxcalInputError(
            f"model module {module_name!r} cannot be imported: {one_line(error)}"
        ) from error


__all__ = ["MODELS", "get_model"]
