"""Measurement models written outside jaxcal, by name."""

from .._errors import JaxcalInputError
from .._measurement import AbstractMeasurement
from .._user_code import construct, load_user_class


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
