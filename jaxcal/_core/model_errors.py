"""Errors raised inside a manipulator's own code, named as the model's and not as jaxcal's.

A model of the user's (a file given as ``path/to/robot.py:ClassName``, a class of their own)
runs inside jaxcal's compiled programs. When its code raises, the traceback ends in the user's
file: :func:`describe_model_error` finds the last frame there and says, in one line, which
method raised what, and where. Python control flow on a traced array (``if``, ``while``,
``bool()``, ``int()``, NumPy on a JAX array inside ``jit``) gets the rule it broke instead of
JAX's own message.
"""

import contextlib
import os
import sys
import traceback

import jax

#: What JAX raises when Python asks a traced array for its value.
TRACED_VALUE_ERRORS = (
    jax.errors.ConcretizationTypeError,  # TracerBoolConversionError is one
    jax.errors.TracerArrayConversionError,
    jax.errors.TracerIntegerConversionError,
)

_NOT_THE_USERS = ("jaxcal", "equinox", "jax", "abc", "builtins", "typing")


def model_source_files(manipulator) -> frozenset:
    """Absolute paths of the files that define ``manipulator``'s class and its bases, jaxcal's
    own (and equinox's) left out: where the user's code of this model is."""
    files = set()
    for cls in type(manipulator).__mro__:
        if cls.__module__.split(".")[0] in _NOT_THE_USERS:
            continue
        module = sys.modules.get(cls.__module__)
        path = getattr(module, "__file__", None)
        if path:
            files.add(os.path.abspath(path))
    return frozenset(files)


def loaded_model_files(what: str = None) -> frozenset:
    """Absolute paths of the files of the user's own classes loaded in this process by
    :func:`jaxcal.get_model` and :func:`jaxcal.io.parse_measurement` (``what``:
    ``"model"`` or ``"measurement"`` for those of one kind; None for both)."""
    files = set()
    for name, module in list(sys.modules.items()):
        if what is not None and not name.startswith(f"jaxcal_user_{what}_"):
            continue
        if hasattr(module, "__jaxcal_version__") and getattr(module, "__file__", None):
            files.add(os.path.abspath(module.__file__))
    return frozenset(files)


def _frames(error: BaseException):
    """The traceback frames of ``error`` and of the exceptions it was raised from."""
    seen = set()
    while error is not None and id(error) not in seen:
        seen.add(id(error))
        yield from traceback.extract_tb(error.__traceback__)
        error = error.__cause__ or error.__context__


def one_line(error: BaseException) -> str:
    """``"Type: first line of the message"``: an exception in one line."""
    lines = str(error).strip().splitlines()
    return f"{type(error).__name__}: {lines[0] if lines else ''}".rstrip(": ")


def describe_model_error(error: BaseException, files) -> str | None:
    """One line saying which method of the model raised ``error`` and where, or None when no
    frame of its traceback lies in ``files`` (the error is not the model's)."""
    files = frozenset(files)
    frame = None
    for candidate in _frames(error):
        if os.path.abspath(candidate.filename) in files:
            frame = candidate
    if frame is None:
        return None
    where = f"{os.path.basename(frame.filename)}, line {frame.lineno}"
    if isinstance(error, TRACED_VALUE_ERRORS):
        return (
            f"{frame.name} ({where}) asks a traced array for its value ({type(error).__name__}): "
            "jaxcal runs a model's methods under jax.jit and jax.vmap, where arrays have no "
            "values, so no Python if, while, bool(), int(), float() or NumPy call on them; "
            "branch with jnp.where or jax.lax.cond"
        )
    return f"{frame.name} ({where}) raised {one_line(error)}"


def user_traceback(error: BaseException, files) -> str:
    """The frames of ``error``'s traceback (and of the errors it was raised from) that lie in
    ``files``, as Python prints a traceback: the user's own code, none of jaxcal's or JAX's;
    empty when there are none."""
    files = frozenset(files)
    frames = [frame for frame in _frames(error) if os.path.abspath(frame.filename) in files]
    if not frames:
        return ""
    return "Traceback of your code (most recent call last):\n" + "".join(traceback.format_list(frames))


@contextlib.contextmanager
def own_errors_named(owner, contract_error: type, label: str):
    """An exception raised in the code of ``owner`` (a user's model or instrument) becomes a
    ``contract_error`` ``"{label}: {method (file, line) raised ...}"``; one of that class, and
    one not from the owner's code, passes through unchanged."""
    try:
        yield
    except contract_error:
        raise
    except Exception as error:
        message = describe_model_error(error, model_source_files(owner))
        if message is None:
            raise
        raise contract_error(f"{label}: {message}") from error
