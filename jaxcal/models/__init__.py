"""The manipulators: one small module per model, and :func:`get_model` (``_registry.py``),
which also loads models written outside jaxcal. Adding a built-in model: write a module like
``_three_prs.py`` and list its class in ``_registry.MODELS``."""

from ._hexapod import Hexapod, HexapodParameters
from ._registry import MODELS, get_model
from ._solar_tracker import SolarTracker, SolarTrackerParameters
from ._three_prs import ThreePRS, ThreePRSParameters

__all__ = [
    "MODELS",
    "Hexapod",
    "HexapodParameters",
    "SolarTracker",
    "SolarTrackerParameters",
    "ThreePRS",
    "ThreePRSParameters",
    "get_model",
]
