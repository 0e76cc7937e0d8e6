"""The manipulators jaxcal knows, by name. Adding one: write a module like ``_three_prs.py``
and list its class here."""

from .._errors import JaxcalInputError
from ._solar_tracker import SolarTracker, SolarTrackerParameters
from ._three_prs import ThreePRS, ThreePRSParameters

MODELS = {cls.name: cls for cls in (ThreePRS, SolarTracker)}


def get_model(name: str):
    """A manipulator with its default design, by name (see ``MODELS``)."""
    try:
        return MODELS[name]()
    except KeyError:
        known = ", ".join(sorted(MODELS))
        raise JaxcalInputError(f"unknown model {name!r}; known models: {known}") from None


__all__ = [
    "MODELS",
    "SolarTracker",
    "SolarTrackerParameters",
    "ThreePRS",
    "ThreePRSParameters",
    "get_model",
]
