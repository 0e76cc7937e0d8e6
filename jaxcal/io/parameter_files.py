"""Parameter JSON files: ``truth.json`` (``jaxcal simulate``) and the parameters of
``result.json`` (``jaxcal calibrate``), values in SI units by name."""

import json

from .._core.errors import JaxcalInputError
from .._kinematics.manipulator import nominal_parameters_of
from .._kinematics.parameters import parameters_as_dict, parameters_from_dict, parameter_names, parameter_units
from .files import finite_number, load_json, write_json
from .results import instrument_values


def parameters_payload(manipulator, params, **extra) -> dict:
    """``{"model", "parameters": {name: value}, "units", **extra}``: a ``truth.json``. For a
    :class:`jaxcal.internal.FramedParameters`, the geometry under ``"parameters"`` and the frames
    under ``"measurement_frames"``."""
    from .._identification.frames import FramedParameters, frame_values
    from .._measurement.instrumented import InstrumentedParameters

    if isinstance(params, FramedParameters):
        return parameters_payload(manipulator, params.geometry, measurement_frames=frame_values(params), **extra)
    if isinstance(params, InstrumentedParameters):
        return parameters_payload(manipulator, params.geometry, instrument_parameters=instrument_values(params), **extra)
    return {
        "model": manipulator.name,
        "parameters": parameters_as_dict(params),
        "units": dict(zip(parameter_names(params), parameter_units(params))),
        **extra,
    }


def read_parameters(path: str, manipulator):
    """Parameters from a ``truth.json`` (``"parameters"``) or ``result.json``
    (``"identified_parameters"``), as the model's parameter pytree."""
    payload = load_json(path)
    if not isinstance(payload, dict):
        raise JaxcalInputError(f"{path}: expected a JSON object")
    if payload.get("model") != manipulator.name:
        raise JaxcalInputError(f"{path} is for model {payload.get('model')!r}, not {manipulator.name!r}")
    if "identified_parameters" not in payload and "parameters" not in payload:
        diagnostics = payload.get("diagnostics")
        if isinstance(diagnostics, dict) and diagnostics.get("converged") is False:
            raise JaxcalInputError(
                f"{path}: the identification did not converge ({diagnostics.get('status')}), so the "
                "file holds no parameters to use"
            )
        raise JaxcalInputError(f"{path} has no 'parameters' or 'identified_parameters' object")
    values = payload.get("identified_parameters", payload.get("parameters"))
    if not isinstance(values, dict):
        raise JaxcalInputError(f"{path}: 'parameters' must be an object of name: value")
    for name, value in values.items():
        if not finite_number(value):
            shown = json.dumps(value) if isinstance(value, (bool, type(None))) else repr(value)
            shown = shown if len(shown) <= 40 else shown[:37] + "..."
            raise JaxcalInputError(f"{path}: parameter {name!r} = {shown} is not a finite number")
    try:
        return parameters_from_dict(values, nominal_parameters_of(manipulator))
    except JaxcalInputError as error:
        raise JaxcalInputError(f"{path}: {error} (model {manipulator.name})") from None


def write_parameters(path, manipulator, params, force: bool = False, **extra) -> None:
    """Write a parameters file (a ``truth.json``: see :func:`parameters_payload`)."""
    write_json(path, parameters_payload(manipulator, params, **extra), force)
