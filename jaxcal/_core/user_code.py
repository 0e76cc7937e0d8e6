"""Code written outside jaxcal: ``path/to/file.py:ClassName`` or ``package.module:ClassName`` (and
``...:function`` for a function).

:func:`load_user_class` is how :func:`jaxcal.get_model` and
:func:`jaxcal.io.get_measurement` find a user's manipulator or instrument; every
failure is a :class:`jaxcal.JaxcalInputError` with one line naming what is wrong.
"""

import contextlib
import hashlib
import importlib
import importlib.util
import os
import sys

from .errors import JaxcalInputError
from .model_errors import one_line


def load_user_class(name: str, base: type, what: str, example: str) -> type:
    """The class ``name`` (``path/to/file.py:ClassName`` or ``package.module:ClassName``), a
    subclass of ``base``; ``what`` (``"model"``, ``"measurement"``) and ``example`` (a file
    name for the messages, ``"robot.py"``) word the errors."""
    source, _, class_name = name.rpartition(":")
    if not source or not class_name.isidentifier():
        raise JaxcalInputError(
            f"{what} {name!r}: expected path/to/{example}:ClassName or package.module:ClassName"
        )
    is_file = source.endswith(".py") or "/" in source or os.sep in source
    module = _load_file(source, what) if is_file else _import_module(source, what)
    cls = getattr(module, class_name, None)
    if cls is None:
        found = sorted(
            k for k, v in vars(module).items() if isinstance(v, type) and issubclass(v, base) and v is not base
        )
        kind = "manipulators" if what == "model" else "measurements"
        hint = f" ({kind} there: {', '.join(found)})" if found else f" (it defines no {kind[:-1]})"
        raise JaxcalInputError(f"{what} {name!r}: {source} has no class {class_name!r}{hint}")
    if not (isinstance(cls, type) and issubclass(cls, base)):
        raise JaxcalInputError(f"{what} {name!r}: {class_name} is not a subclass of jaxcal.{base.__name__}")
    return cls


def load_user_function(name: str, what: str, example: str):
    """The function ``name`` (``path/to/file.py:function`` or ``package.module:function``);
    ``what`` and ``example`` word the errors as for :func:`load_user_class`."""
    source, _, function_name = name.rpartition(":")
    if not source or not function_name.isidentifier():
        raise JaxcalInputError(f"{what} {name!r}: expected path/to/{example}:function or package.module:function")
    is_file = source.endswith(".py") or "/" in source or os.sep in source
    module = _load_file(source, what) if is_file else _import_module(source, what)
    function = getattr(module, function_name, None)
    if not callable(function) or isinstance(function, type):
        raise JaxcalInputError(f"{what} {name!r}: {source} has no function {function_name!r}")
    return function


def construct(cls: type, name: str, what: str):
    """``cls()``, a failure named as ``what`` ``name``'s constructor's."""
    try:
        return cls()
    except Exception as error:
        raise JaxcalInputError(f"{what} {name!r}: {cls.__name__}() failed: {one_line(error)}") from error


def _load_file(path: str, what: str):
    """The module defined by the Python file ``path``, executed once per version of the file.

    Its folder is on ``sys.path`` only while the file runs (so it can import modules beside
    it); the module is registered in ``sys.modules`` under a name derived from its absolute
    path, which dataclasses (and so equinox) need to resolve its annotations.
    """
    if not os.path.isfile(path):
        state = "is a folder, not a Python file" if os.path.isdir(path) else "not found"
        raise JaxcalInputError(f"{what} file {path!r} {state}")
    absolute = os.path.abspath(path)
    stat = os.stat(absolute)
    digest = hashlib.sha1(absolute.encode()).hexdigest()[:12]
    module_name = f"jaxcal_user_{what}_{digest}"
    version = (stat.st_mtime_ns, stat.st_size)
    cached = sys.modules.get(module_name)
    if cached is not None and getattr(cached, "__jaxcal_version__", None) == version:
        return cached
    spec = importlib.util.spec_from_file_location(module_name, absolute)
    if spec is None or spec.loader is None:
        raise JaxcalInputError(f"{what} file {path!r} cannot be loaded as a Python module")
    module = importlib.util.module_from_spec(spec)
    module.__jaxcal_version__ = version
    folder = os.path.dirname(absolute)
    sys.modules[module_name] = module
    sys.path.insert(0, folder)
    try:
        # What the file prints goes to stderr: stdout is jaxcal's own output (``--json``).
        with contextlib.redirect_stdout(sys.stderr):
            spec.loader.exec_module(module)
    except (Exception, SystemExit) as error:  # a file that exits at import has not defined its class
        del sys.modules[module_name]
        reason = (f"it exits while it is imported (SystemExit({error.code!r}))" if isinstance(error, SystemExit)
                  else one_line(error))
        raise JaxcalInputError(f"{what} file {path!r} failed to run: {reason}") from error
    finally:
        if folder in sys.path:
            sys.path.remove(folder)
    return module


def _import_module(module_name: str, what: str):
    try:
        with contextlib.redirect_stdout(sys.stderr):
            return importlib.import_module(module_name)
    except (Exception, SystemExit) as error:
        raise JaxcalInputError(f"{what} module {module_name!r} cannot be imported: {one_line(error)}") from error
