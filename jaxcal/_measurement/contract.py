"""The quick part of the contract every measurement model keeps (checks 1 and 2 of
:func:`jaxcal.testing.check_measurement`, and the shape of ``read()``), which computes nothing:
what the command line checks on an instrument of the user's own as it loads it."""

import jax
import jax.numpy as jnp
import numpy as np

from .._core.model_errors import own_errors_named
from .._kinematics.parameters import AbstractParameters, flatten_parameters, parameter_names, parameter_units
from .measurement import AbstractMeasurement


class MeasurementContractError(AssertionError):
    """A measurement model breaks the contract of :class:`jaxcal.AbstractMeasurement`; the
    message names the instrument and what is wrong."""


def fail(label, message):
    raise MeasurementContractError(f"measurement {label}: {message}")


def named(measurement, check):
    """``check(label)``, an exception raised in the instrument's own code turned into a
    :class:`MeasurementContractError` naming its method, file and line."""
    label = type(measurement).__name__
    if not isinstance(measurement, AbstractMeasurement):
        fail(label, "is not a jaxcal.AbstractMeasurement")
    with own_errors_named(measurement, MeasurementContractError, f"measurement {label}"):
        return check(label)


def check_measurement_shapes(measurement: AbstractMeasurement) -> None:
    """The contract's quick part, which computes nothing: the constants (checks 1 and 2) and
    the shape and dtype of ``read()`` by :func:`jax.eval_shape`. Raises
    :class:`MeasurementContractError` naming what is wrong (an exception raised in the
    instrument's own code by its method, file and line); the command line runs it on an
    instrument of the user's own as it loads it."""
    named(measurement, lambda label: _check_shapes(measurement, label))


def _check_shapes(measurement, label) -> None:
    dof = check_constants(measurement, label)
    own = check_parameters(measurement, label)
    out = jax.eval_shape(measurement.read, jax.ShapeDtypeStruct((6,), jnp.float64), own)
    if getattr(out, "shape", None) != (dof,) or getattr(out, "dtype", None) != jnp.float64:
        shown = f"{getattr(out, 'dtype', type(out).__name__)} {getattr(out, 'shape', '')}".strip()
        fail(label, f"read() must return a float64 array of shape ({dof},) (one entry per component of "
                     f"{measurement.component_names!r}), got {shown}")


def check_constants(m, label) -> int:
    try:
        hash(m)
    except TypeError as error:
        fail(label, f"is not hashable ({error}); make array-valued constants static tuples")
    names, units = m.component_names, m.component_units
    if not (isinstance(names, tuple) and names and all(isinstance(n, str) and n for n in names)):
        fail(label, f"component_names must be a non-empty tuple of names, got {names!r}")
    if len(set(names)) != len(names):
        fail(label, f"component_names must be unique, got {names!r}")
    if not (isinstance(units, tuple) and len(units) == len(names) and all(u in ("m", "rad") for u in units)):
        fail(label, f"component_units must give 'm' or 'rad' for each of {names!r}, got {units!r}")
    std = np.asarray(m.standard_deviations)
    if std.shape != (len(names),) or std.dtype != np.float64:
        fail(label, f"standard_deviations must be a float64 array of shape ({len(names)},), got {std.dtype} {std.shape}")
    if not np.all(np.isfinite(std) & (std > 0)):
        fail(label, f"standard_deviations must be finite and positive, got {std.tolist()}")
    return len(names)


def check_parameters(m, label):
    own = m.nominal_parameters()
    if own is None:
        return None
    if not isinstance(own, AbstractParameters):
        fail(label, f"nominal_parameters() must return None or a jaxcal.AbstractParameters, got {type(own).__name__}")
    units = parameter_units(own)
    for name, leaf in zip(parameter_names(own), np.asarray(flatten_parameters(own)[0])):
        if not np.isfinite(leaf):
            fail(label, f"nominal parameter {name} is not finite")
    for leaf in jax.tree_util.tree_leaves(own):
        if jnp.asarray(leaf).dtype != jnp.float64:
            fail(label, f"nominal parameters must be float64, got {jnp.asarray(leaf).dtype}")
    if not all(u in ("m", "rad") for u in units):
        fail(label, f"every nominal parameter needs the unit 'm' or 'rad', got {sorted(set(units))}")
    return own
