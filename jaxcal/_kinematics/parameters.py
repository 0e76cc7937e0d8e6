"""Geometric parameters: the pytree every model defines, and its bookkeeping.

A model's parameters are an :class:`AbstractParameters` (an ``eqx.Module`` of float64 arrays
in SI units). Algorithms that need one vector see them through :func:`flatten_parameters`,
whose order (fields in definition order, each field's entries in C order) is the *flat
order*; :func:`parameter_names` and :func:`parameter_units` name its entries. Where
identification needs a vector of only some of them, that crossing happens once, in
:class:`jaxcal.CalibrationProblem`.
"""

import dataclasses
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from .._core.arrays import device_array
from .._core.errors import JaxcalInputError

UNITS = ("m", "rad")


class AbstractParameters(eqx.Module):
    """Base of the geometric-parameter pytrees: array fields in SI units.

    Subclasses set ``units`` (field name -> ``"m"`` or ``"rad"``, for every field) and
    optionally ``component_labels`` (field name -> names of the entries along the field's last
    axis), so that every entry of the flat parameter vector gets a readable name and a unit.

    ``without_effect`` (optional) maps a field, or one entry's name as :func:`parameter_names`
    gives it, to the reason it cannot move the platform (a parameter kept for a family of
    models, say): :func:`jaxcal.testing.check_manipulator` refuses any other parameter that
    has no effect on the measured pose.
    """

    component_labels: ClassVar[dict] = {}
    units: ClassVar[dict] = {}
    without_effect: ClassVar[dict] = {}


def flatten_parameters(params: AbstractParameters):
    """``(flat, unflatten)``: the parameters as one (n_params,) vector, and the way back."""
    return ravel_pytree(params)


def host_flat(params: AbstractParameters):
    """The flat parameter vector (n_params,) as a NumPy array, read from the device without a
    compiled program (:func:`flatten_parameters` is one, per shape, outside ``jit``); a traced
    ``params`` gives its traced flat vector instead."""
    leaves = jax.tree_util.tree_leaves(params)
    if any(isinstance(leaf, jax.core.Tracer) for leaf in leaves):
        return flatten_parameters(params)[0]
    return np.concatenate([np.ravel(np.asarray(leaf, dtype=np.float64)) for leaf in leaves])


def _array_fields(params: AbstractParameters):
    """``(owner, field name, value)`` of every array field, in the flat order: a field that is
    itself an :class:`AbstractParameters` (the manipulator's geometry inside
    :class:`jaxcal.internal.FramedParameters`) gives its own fields in its place; a field that is None
    gives none (it is no leaf of the pytree either)."""
    for field in dataclasses.fields(params):
        value = getattr(params, field.name)
        if isinstance(value, AbstractParameters):
            yield from _array_fields(value)
        elif value is not None:
            yield type(params), field.name, value


def parameter_fields(params: AbstractParameters) -> list:
    """``(owner class, field name, slice of the flat vector)`` of every array field, in the
    flat order (the geometry inside :class:`jaxcal.internal.FramedParameters` by its own fields)."""
    fields, start = [], 0
    for owner, field, value in _array_fields(params):
        size = int(np.size(value))
        fields.append((owner, field, slice(start, start + size)))
        start += size
    return fields


def parameter_names(params: AbstractParameters) -> list:
    """Readable names of the entries of the flat parameter vector, in its order.

    A field ``base_point`` of shape (3, 3) with labels ``("x", "y", "z")`` gives
    ``base_point[0].x, base_point[0].y, ..., base_point[2].z``. Nested parameters (the geometry
    inside :class:`jaxcal.internal.FramedParameters`) keep their own names, unprefixed.
    """
    names = []
    for owner, field, value in _array_fields(params):
        labels = owner.component_labels.get(field)
        for index in np.ndindex(np.shape(value)):
            if labels is not None:
                leading, last = index[:-1], labels[index[-1]]
            else:
                leading, last = index, None
            name = field + "".join(f"[{i}]" for i in leading)
            names.append(name if last is None else f"{name}.{last}")
    return names


def parameter_units(params: AbstractParameters) -> list:
    """Unit (``"m"`` or ``"rad"``) of each entry of the flat parameter vector."""
    units = []
    for owner, field, value in _array_fields(params):
        units.extend([owner.units[field]] * int(np.size(value)))
    return units


def parameters_as_dict(params: AbstractParameters) -> dict:
    """``{name: value}`` of the flat parameter vector, values as Python floats (SI units)."""
    return dict(zip(parameter_names(params), np.asarray(host_flat(params)).tolist()))


def parameters_from_dict(values: dict, like: AbstractParameters) -> AbstractParameters:
    """The parameters pytree of ``like``'s type with the values ``{name: float}`` (SI units).

    Every name of ``like`` must be present and nothing else; raises
    :class:`jaxcal.JaxcalInputError` naming the first unknown or missing name.
    """
    names = parameter_names(like)
    unknown = sorted(set(values) - set(names))
    if unknown:
        raise JaxcalInputError(f"unknown parameter {unknown[0]!r}")
    missing = [n for n in names if n not in values]
    if missing:
        raise JaxcalInputError(f"parameter {missing[0]!r} is missing")
    return host_unflatten(like, np.asarray([float(values[n]) for n in names], dtype=np.float64))


def host_unflatten(like: AbstractParameters, flat) -> AbstractParameters:
    """The parameters pytree of ``like``'s structure holding the flat vector ``flat``
    (n_params,) (a NumPy array), built on the host: each leaf a transfer, no compiled program
    (the ``unflatten`` of :func:`flatten_parameters` is a few, outside ``jit``)."""
    leaves, treedef = jax.tree_util.tree_flatten(like)
    sizes = np.cumsum([int(np.size(leaf)) for leaf in leaves])[:-1]
    parts = np.split(np.asarray(flat, dtype=np.float64), sizes)
    return jax.tree_util.tree_unflatten(
        treedef, [device_array(part.reshape(np.shape(leaf))) for part, leaf in zip(parts, leaves)]
    )


def parameter_indices(params: AbstractParameters, selection) -> tuple:
    """Flat indices (ascending tuple) of ``selection``: parameter names or flat indices."""
    names = parameter_names(params)
    indices = []
    for item in selection:
        if isinstance(item, str):
            if item not in names:
                raise JaxcalInputError(f"unknown parameter {item!r}")
            indices.append(names.index(item))
        elif isinstance(item, (int, np.integer)) and not isinstance(item, bool):
            if not 0 <= int(item) < len(names):
                raise JaxcalInputError(f"parameter index {int(item)} is outside [0, {len(names) - 1}]")
            indices.append(int(item))
        else:
            raise JaxcalInputError(f"a parameter is named by a string or a flat index, got {item!r}")
    if len(set(indices)) != len(indices):
        raise JaxcalInputError("a parameter is selected twice")
    return tuple(sorted(indices))
