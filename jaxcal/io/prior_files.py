"""Prior JSON files (the format: :data:`PRIOR_FORMAT`): manufacturing tolerances as
standard deviations."""

import math

import numpy as np

from .._core.errors import JaxcalInputError
from .._kinematics.manipulator import nominal_parameters_of
from .._kinematics.parameters import flatten_parameters, parameter_names, parameter_units
from .files import finite_number, load_json


_PRIOR_UNITS = {
    "m": (1.0, "m"), "mm": (1e-3, "m"), "um": (1e-6, "m"),
    "rad": (1.0, "rad"), "mrad": (1e-3, "rad"), "urad": (1e-6, "rad"), "deg": (math.pi / 180.0, "rad"),
}


PRIOR_FORMAT = """Prior JSON (jaxcal calibrate --prior): manufacturing tolerances as standard deviations,
a later section winning over an earlier one:

    {"default": {"m": "0.1 mm", "rad": "1 mrad"},        <- by unit, every parameter
     "kinds": {"link_length": "20 um"},                  <- by kind: a field of the parameters
     "parameters": {"platform_joint[0].x": "0.05 mm"}}   <- by name ('jaxcal params' lists them)

A value is a number in SI units (m, rad) or a string '<number> <unit>' with the unit one of
m, mm, um, rad, mrad, urad, deg, of the parameter's kind (a length for a length)."""


def _prior_value(path, where: str, value, unit_of_parameters) -> float:
    if isinstance(value, str):
        number, _, unit = value.strip().partition(" ")
        unit = unit.strip()
        if unit not in _PRIOR_UNITS:
            raise JaxcalInputError(
                f"{path}: {where}: {value!r} needs a unit among {', '.join(_PRIOR_UNITS)} ('0.1 mm'), or a number in SI units"
            )
        try:
            magnitude = float(number)
        except ValueError:
            raise JaxcalInputError(f"{path}: {where}: {number!r} is not a number") from None
        factor, kind = _PRIOR_UNITS[unit]
        wrong = sorted({u for u in unit_of_parameters if u != kind})
        if wrong:
            raise JaxcalInputError(f"{path}: {where}: the unit {unit} is not one of {wrong[0]!r} (the parameter's unit)")
        value = magnitude * factor
    if not finite_number(value) or not value > 0:
        raise JaxcalInputError(f"{path}: {where}: the standard deviation must be a positive finite number, got {value!r}")
    return float(value)


def read_prior(path: str, manipulator) -> np.ndarray:
    """The prior std (n_params,) of every flat parameter of ``manipulator``, SI units, ``inf``
    where none is given, from a prior JSON (see :data:`PRIOR_FORMAT`). A unit, kind or
    parameter the model does not have is refused naming it."""
    from .._identification.prior import prior_standard_deviations

    payload = load_json(path)
    if not isinstance(payload, dict):
        raise JaxcalInputError(f"{path}: a prior is a JSON object with 'default', 'kinds' and 'parameters'")
    unknown = sorted(set(payload) - {"default", "kinds", "parameters", "model", "comment"})
    if unknown:
        raise JaxcalInputError(f"{path}: unknown key {unknown[0]!r}; a prior has 'default', 'kinds' and 'parameters'")
    if "model" in payload and payload["model"] != manipulator.name:
        raise JaxcalInputError(f"{path}: a prior for model {payload['model']!r}, not {manipulator.name!r}")
    nominal = nominal_parameters_of(manipulator)
    names, units = parameter_names(nominal), parameter_units(nominal)
    kinds_of = [n.split("[")[0].split(".")[0] for n in names]
    sections = {}
    for section in ("default", "kinds", "parameters"):
        entries = payload.get(section, {})
        if not isinstance(entries, dict):
            raise JaxcalInputError(f"{path}: {section!r} must be an object of name: std")
        converted = {}
        for key, value in entries.items():
            if section == "default":
                covered = [key] if key in ("m", "rad") else []
            elif section == "kinds":
                covered = [u for u, k in zip(units, kinds_of) if k == key]
            else:
                covered = [u for u, n in zip(units, names) if n == key]
            where = f"{section}.{key}"
            # An unknown name is refused by prior_standard_deviations, naming what the model has.
            converted[key] = _prior_value(path, where, value, covered) if covered else value
        sections[section] = converted
    if not any(sections.values()):
        raise JaxcalInputError(f"{path}: the prior gives no std ('default', 'kinds' and 'parameters' are all empty)")
    try:
        std = prior_standard_deviations(nominal, sections["parameters"], sections["kinds"], sections["default"])
    except JaxcalInputError as error:
        raise JaxcalInputError(f"{path}: {error} (model {manipulator.name})") from None
    # A std below what float64 resolves of the parameter would hold it fixed to rounding.
    flat = np.asarray(flatten_parameters(nominal)[0])
    resolution = np.finfo(np.float64).eps * np.maximum(np.abs(flat), 1.0)
    too_small = np.flatnonzero(np.isfinite(std) & (std < resolution))
    if too_small.size:
        i = int(too_small[0])
        raise JaxcalInputError(
            f"{path}: the prior std of {names[i]} is {std[i]:.3g} {units[i]}, below the float64 resolution of the "
            f"parameter ({resolution[i]:.3g} {units[i]}): give at least that"
        )
    return std
