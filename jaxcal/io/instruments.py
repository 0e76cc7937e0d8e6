"""An instrument written as one line of text: the ``# measurement:`` line of a measurement
file and the command line's ``--measurement``.

::

    Ballbar(base_pivot=(0.05, 0.0, 0.3), platform_pivot=(0.0, 0.0, 0.1), std=1e-06)
    Points(points=((0.0, 0.0, -0.1),), coordinates=('z',), std=1e-06)
    path/to/instrument.py:Inclinometer(std=1e-05)
    Plane(normal=(1.0, 0.0, 1.0), offset=0.2, platform_point=(0.0, 0.0, -0.1))

The name is one of :data:`BUILT_IN` or an instrument of the user's own
(``path/to/instrument.py:ClassName``, a path relative to the working directory, or
``package.module:ClassName``); the arguments, by keyword, are Python literals (numbers, tuples,
strings, True, False, None) in SI units (m, rad), passed to its constructor. A name alone
builds the instrument with its defaults. :func:`measurement_text` writes an instrument back as
such a line, one argument per field of its dataclass, and refuses one those fields do not
rebuild.
"""

import ast
import dataclasses
import inspect
import numbers

from .._core.errors import JaxcalInputError
from .._measurement.measurement import AbstractMeasurement
from .._core.model_errors import one_line
from .._core.user_code import construct, load_user_class
from .._measurement.contract import MeasurementContractError, check_measurement_shapes
from ..measurements import Ballbar, FixedPoint, Plane, Points

#: The built-in instruments by the name a measurement line gives them.
BUILT_IN = {cls.__name__: cls for cls in (Ballbar, FixedPoint, Plane, Points)}

_FORM = "Name(keyword=value, ...), Name one of " + ", ".join(sorted(BUILT_IN)) + " or path/to/instrument.py:ClassName"


def _split(text: str, where: str) -> tuple:
    """``(name, keyword arguments)`` of ``Name(k=v, ...)`` or ``Name``."""
    text = text.strip()
    name, bracket, rest = text.partition("(")
    name = name.strip()
    if not name:
        raise JaxcalInputError(f"{where}: {text!r} names no instrument; expected {_FORM}")
    if not bracket:
        return name, {}
    try:
        call = ast.parse("f(" + rest, mode="eval").body
    except SyntaxError:
        raise JaxcalInputError(f"{where}: {text!r} is not {_FORM} (unbalanced brackets or a stray character)") from None
    if not isinstance(call, ast.Call) or call.args:
        raise JaxcalInputError(f"{where}: the arguments of {name} must be given by keyword (name=value), got {text!r}")
    arguments = {}
    for keyword in call.keywords:
        if keyword.arg is None:
            raise JaxcalInputError(f"{where}: the arguments of {name} must be given by keyword (name=value), got {text!r}")
        try:
            arguments[keyword.arg] = ast.literal_eval(keyword.value)
        except (ValueError, SyntaxError, TypeError):
            raise JaxcalInputError(
                f"{where}: {name}'s argument {keyword.arg!r} = {ast.unparse(keyword.value)!r} is not a literal "
                "(numbers, tuples, strings, True, False, None)"
            ) from None
    return name, arguments


def _class(name: str, where: str) -> type:
    if ":" in name:
        try:
            return load_user_class(name, AbstractMeasurement, "measurement", "instrument.py")
        except JaxcalInputError as error:
            raise JaxcalInputError(f"{where}: {error}") from None
    if name not in BUILT_IN:
        raise JaxcalInputError(f"{where}: no instrument {name!r}; expected {_FORM}")
    return BUILT_IN[name]


def parse_measurement(text: str, where: str = "--measurement") -> AbstractMeasurement:
    """The instrument a measurement line describes (see the module docstring).

    ``where`` names the line's place in the messages (``"meas.csv: '# measurement:'"``). Every
    failure, an unknown name, a non-literal argument or a constructor's refusal, is a
    :class:`jaxcal.JaxcalInputError` naming it.
    """
    if not isinstance(text, str):
        raise JaxcalInputError(f"{where}: expected {_FORM}, got {type(text).__name__}")
    name, arguments = _split(text, where)
    cls = _class(name, where)
    try:
        signature = inspect.signature(cls)
    except (TypeError, ValueError):  # no signature to check against: the constructor says
        signature = None
    if signature is not None:
        accepted = [p for p in signature.parameters.values() if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
        names = [p.name for p in accepted]
        takes = f"{name} takes {', '.join(names) or 'no arguments'}"
        extra = [k for k in arguments if k not in names and not any(p.kind == p.VAR_KEYWORD for p in signature.parameters.values())]
        if extra:
            raise JaxcalInputError(f"{where}: {takes}; not {extra[0]!r}")
        missing = [p.name for p in accepted if p.default is p.empty and p.name not in arguments]
        if missing:
            raise JaxcalInputError(f"{where}: {takes}; {', '.join(missing)} missing (no default)")
    try:
        measurement = cls(**arguments)
    except JaxcalInputError as error:
        raise JaxcalInputError(f"{where}: {name}: {error}") from None
    except Exception as error:
        raise JaxcalInputError(f"{where}: {name}(...) failed: {one_line(error)}") from error
    if ":" in name:  # the user's own: its shapes checked now, not deep inside a computation
        try:
            check_measurement_shapes(measurement)
        except MeasurementContractError as error:
            raise JaxcalInputError(f"{where}: {error}") from None
    return measurement


def _literal(value, field: str, cls: type):
    if isinstance(value, (bool, str)) or value is None:
        return value
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    if isinstance(value, (tuple, list)):
        return tuple(_literal(v, field, cls) for v in value)
    raise JaxcalInputError(
        f"{cls.__name__} cannot be written as a measurement line: its field {field!r} is a {type(value).__name__}, "
        "not a number, string or tuple of them"
    )


def measurement_text(measurement: AbstractMeasurement, name: str = None) -> str:
    """The measurement line of ``measurement``: ``name`` (its class's name for a built-in; for
    an instrument of the user's own the ``path/to/instrument.py:ClassName`` it was loaded by)
    and each field of its dataclass by keyword, which :func:`parse_measurement` reads back into
    an equal instrument (checked: an instrument whose fields do not rebuild it is refused)."""
    cls = type(measurement)
    if name is None:
        if BUILT_IN.get(cls.__name__) is not cls:
            raise JaxcalInputError(
                f"{cls.__name__} is not a built-in instrument: name it as path/to/instrument.py:{cls.__name__}"
            )
        name = cls.__name__
    fields = [f for f in dataclasses.fields(measurement) if f.init]
    arguments = ", ".join(f"{f.name}={_literal(getattr(measurement, f.name), f.name, cls)!r}" for f in fields)
    text = f"{name}({arguments})"
    rebuilt = parse_measurement(text, f"{cls.__name__} written as a measurement line")
    if not (type(rebuilt).__name__ == cls.__name__ and all(
        _literal(getattr(rebuilt, f.name), f.name, cls) == _literal(getattr(measurement, f.name), f.name, cls)
        for f in fields
    )):
        raise JaxcalInputError(
            f"{cls.__name__} cannot be written as a measurement line: its constructor does not rebuild it from its "
            f"fields ({text})"
        )
    return text


def get_measurement(name: str) -> AbstractMeasurement:
    """An instrument of your own, with its default settings.

    **Arguments:**

    - `name`: ``path/to/instrument.py:ClassName`` (a Python file anywhere) or
      ``package.module:ClassName`` (an importable module). The class must subclass
      :class:`jaxcal.AbstractMeasurement` and be constructible with no arguments.

    Raises :class:`jaxcal.JaxcalInputError`, with a one-line message naming what is wrong,
    for a file that does not exist or fails to run, a module that cannot be imported, a
    missing class, a class that is no measurement, or a constructor that fails.
    """
    if not isinstance(name, str) or ":" not in name:
        raise JaxcalInputError(
            f"measurement must be given as path/to/instrument.py:ClassName or package.module:ClassName, got {name!r}"
        )
    cls = load_user_class(name, AbstractMeasurement, "measurement", "instrument.py")
    return construct(cls, name, "measurement")
