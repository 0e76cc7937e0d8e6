"""The manipulators jaxcal knows, by name, and models written outside jaxcal.

:func:`get_model` takes a built-in name (``MODELS``) or a class of your own,
``path/to/robot.py:ClassName`` or ``package.module:ClassName``; the command line's ``--model``
goes through it, so a model of your own works with every command without editing jaxcal.
"""

from .._core.errors import JaxcalInputError
from .._kinematics.manipulator import AbstractManipulator
from .._core.user_code import construct, load_user_class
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
    cls = load_user_class(name, AbstractManipulator, "model", "robot.py")
    missing = [c for c in _CLASS_CONSTANTS if not hasattr(cls, c)]
    if missing:
        raise JaxcalInputError(
            f"model {name!r}: class {cls.__name__} does not define the class constant(s) "
            f"{', '.join(missing)}"
        )
    return construct(cls, name, "model")


__all__ = ["MODELS", "get_model"]
