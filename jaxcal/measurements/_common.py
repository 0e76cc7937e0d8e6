"""Checks the built-in instruments share."""

import numpy as np

from .._core.errors import JaxcalInputError


def check_vector(name: str, value, size: int = 3) -> tuple:
    """``value`` as a tuple of ``size`` finite floats, or a clear error naming ``name``."""
    try:
        values = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        values = ()
    if len(values) != size or not all(np.isfinite(values)):
        raise JaxcalInputError(f"{name} must be {size} finite numbers (m), got {value!r}")
    return values


def check_std(name: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
        raise JaxcalInputError(f"{name} must be a positive number (m), got {value!r}")


def check_unknown(cls, unknown: tuple, allowed: tuple) -> None:
    if not isinstance(unknown, tuple) or any(u not in allowed for u in unknown) or len(set(unknown)) != len(unknown):
        raise JaxcalInputError(
            f"{cls.__name__}: unknown must be a tuple of distinct names among {allowed}, got {unknown!r}"
        )


def chosen_unknowns(cls, unknown, allowed: tuple) -> tuple:
    """The names of ``unknown`` (one name or a tuple of them), checked against ``allowed`` and
    in its order."""
    unknown = (unknown,) if isinstance(unknown, str) else tuple(unknown)
    check_unknown(cls, unknown, allowed)
    return tuple(u for u in allowed if u in unknown)
