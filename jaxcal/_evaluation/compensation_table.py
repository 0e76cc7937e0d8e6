"""A compensation table for a controller: corrected actuator commands over a regular grid.

A controller that cannot run the calibrated model's inverse kinematics interpolates a table:
the commands the calibrated model gives (:func:`jaxcal.inverse_kinematics`) at the nodes of a
regular grid of ``G`` points per task coordinate over the output range, and the corrections,
those commands minus the nominal model's (what a controller that keeps its nominal inverse
kinematics adds to its commands). Between nodes it
interpolates multilinearly (the ``2^d`` corners of the node's cell, ``d`` task coordinates),
which costs an error of order ``h^2`` (``h``: the grid step) where the commands curve. The
table reports that error where it is largest for a smooth function, at the cell midpoints: the
interpolated commands against the exact compensation there, in command space (m) and as the
output error the calibrated model makes when driven by them (position and tilt at the tool
point, against the pose exact compensation reaches), so a user can pick ``G``: doubling ``G``
divides the error by about 4. The corrections vary far less than the commands (the nominal
inverse kinematics carries the curvature), so interpolating them is far more accurate: on the
3-PRS at ``G = 5``, 1.2 mm of command error against 3 micrometres.
"""

import itertools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float

from .._core.arrays import device_array, map_in_chunks, row_blocks
from .._core.errors import JaxcalInputError
from .output_errors import pose_errors
from .._kinematics.kinematics import forward_kinematics, inverse_kinematics
from .._kinematics.manipulator import AbstractManipulator, nominal_parameters_of, tool_point_of
from .._kinematics.parameters import AbstractParameters
from .._core.programs import program
from .._core.sizes import check_memory, kinematics_bytes


class CompensationTable(eqx.Module):
    """Result of :func:`compensation_table`.

    **Fields:**

    - `axes`: tuple of (G_i,) node coordinates per task coordinate (m or rad).
    - `tasks`: (M, n_task) the nodes, the last task coordinate varying fastest (C order).
    - `actuators`: (M, n_actuators) the calibrated model's commands at the nodes, m (NaN where
      not reachable).
    - `corrections`: (M, n_actuators) those commands minus the nominal model's, m (NaN where
      either is not reachable).
    - `reachable`: (M,) inverse kinematics converged inside the stroke.
    """

    axes: tuple
    tasks: jax.Array
    actuators: jax.Array
    corrections: jax.Array
    reachable: jax.Array

    @property
    def shape(self) -> tuple:
        return tuple(int(a.shape[0]) for a in self.axes)


class InterpolationError(eqx.Module):
    """Result of :func:`interpolation_error`: the table against exact compensation at the cell
    midpoints of the grid.

    **Fields:** `midpoints` (K,) count; `evaluated` cells whose corners and midpoint are all
    reachable (the statistics are over these); `max_command_error`, `mean_command_error`
    (m, the largest command difference of each midpoint); `max_position_error`,
    `mean_position_error` (m), `max_tilt_error`, `mean_tilt_error`, `max_orientation_error`
    (rad): the calibrated model driven by the interpolated commands against exact compensation.
    """

    midpoints: int
    evaluated: int
    max_command_error: float
    mean_command_error: float
    max_position_error: float
    mean_position_error: float
    max_tilt_error: float
    mean_tilt_error: float
    max_orientation_error: float

    def as_dict(self) -> dict:
        return {
            "midpoints": self.midpoints,
            "evaluated": self.evaluated,
            "max_command_error_m": self.max_command_error,
            "mean_command_error_m": self.mean_command_error,
            "max_position_error_m": self.max_position_error,
            "mean_position_error_m": self.mean_position_error,
            "max_tilt_error_rad": self.max_tilt_error,
            "mean_tilt_error_rad": self.mean_tilt_error,
            "max_orientation_error_rad": self.max_orientation_error,
        }


def grid_sizes(manipulator, points_per_axis) -> tuple:
    """The points per task coordinate of a table's grid (``G`` for all, or one each), checked."""
    d = len(manipulator.task_components)
    sizes = (points_per_axis,) * d if np.ndim(points_per_axis) == 0 else tuple(points_per_axis)
    if len(sizes) != d or any(isinstance(g, bool) or int(g) != g or g < 2 for g in sizes):
        raise JaxcalInputError(
            f"the grid needs one whole number >= 2 of points per task coordinate {list(manipulator.task_names)}, "
            f"got {points_per_axis!r}"
        )
    return tuple(int(g) for g in sizes)


def compensation_table(manipulator: AbstractManipulator, params: AbstractParameters, points_per_axis) -> CompensationTable:
    """The calibrated model's commands at a regular grid over the output range.

    **Arguments:**

    - `manipulator`, `params`: the model and its (identified) parameters.
    - `points_per_axis`: ``G`` (an int >= 2, every task coordinate) or one per task coordinate.
    """
    sizes = grid_sizes(manipulator, points_per_axis)
    nodes = int(np.prod(sizes, dtype=object))
    check_memory(table_bytes(manipulator, nodes),
                 f"a compensation table of {nodes} nodes of {manipulator.name} (and its interpolation error)",
                 "fewer points per axis (--grid)")
    bounds = np.asarray(manipulator.output_range, dtype=np.float64)  # the grid on the host
    axes = tuple(np.linspace(lo, hi, g) for (lo, hi), g in zip(bounds, sizes))
    tasks = np.stack([m.ravel() for m in np.meshgrid(*axes, indexing="ij")], axis=-1)
    chunk = min(TABLE_CHUNK, nodes)  # one program of ``chunk`` nodes, whatever the grid
    pieces = list(map_in_chunks(lambda t: _table_commands(manipulator, params, t), row_blocks(tasks, chunk), chunk))
    actuators, corrections, reachable = (np.concatenate(p) for p in zip(*pieces))
    return CompensationTable(tuple(device_array(a) for a in axes), device_array(tasks), device_array(actuators),
                             device_array(corrections), device_array(reachable))


#: Nodes (or cell midpoints) per compiled call of :func:`compensation_table` and
#: :func:`interpolation_error`.
TABLE_CHUNK = 32768


def table_bytes(manipulator, nodes: int) -> float:
    """Estimated bytes of a table of ``nodes`` nodes and its interpolation error: one chunk's
    kinematics, and the table's own arrays (nodes, commands, corrections; host and device
    copies), with as many midpoints."""
    chunk = min(TABLE_CHUNK, nodes)
    per_node = 8 * (len(manipulator.task_components) + 2 * manipulator.n_actuators + 1)
    return 3 * kinematics_bytes(manipulator, chunk) + 4.0 * nodes * per_node


@program
def _table_commands(manipulator, params, tasks):
    """``(actuators, corrections, reachable)`` of the table at the nodes ``tasks``: one program."""
    ik = inverse_kinematics(manipulator, params, tasks)
    nominal = inverse_kinematics(manipulator, nominal_parameters_of(manipulator), tasks)
    reachable = ik.converged & ik.within_stroke
    both = reachable & nominal.converged
    return (
        jnp.where(reachable[:, None], ik.actuators, jnp.nan),
        jnp.where(both[:, None], ik.actuators - nominal.actuators, jnp.nan),
        reachable,
    )


@program
def interpolate(
    table: CompensationTable, tasks: Float[ArrayLike, "N n_task"], values: str = "actuators"
) -> tuple[Float[Array, "N n_values"], Bool[Array, " N"]]:
    """Multilinear interpolation of the table's ``values`` (``"actuators"`` or
    ``"corrections"``) at ``tasks`` (N, n_task): ``(values (N, n_actuators), ok (N,))``, ok
    where every corner of the cell is reachable (a target outside the grid takes its nearest
    cell, extrapolating)."""
    if values not in ("actuators", "corrections"):
        raise JaxcalInputError(f"values must be 'actuators' or 'corrections', got {values!r}")
    shape = table.shape
    grid = getattr(table, values).reshape(*shape, -1)
    lows = jnp.stack([a[0] for a in table.axes])
    steps = jnp.stack([(a[-1] - a[0]) / (a.shape[0] - 1) for a in table.axes])
    limits = jnp.asarray([g - 2 for g in shape])

    def one(task):
        position = (task - lows) / steps
        cell = jnp.clip(jnp.floor(position).astype(jnp.int32), 0, limits)
        fraction = position - cell
        value = jnp.zeros(grid.shape[-1])
        for corner in itertools.product((0, 1), repeat=len(shape)):
            corner = jnp.asarray(corner)
            weight = jnp.prod(jnp.where(corner == 1, fraction, 1.0 - fraction))
            value = value + weight * grid[tuple(cell + corner)]
        return value

    values = jax.vmap(one)(jnp.asarray(tasks, dtype=jnp.float64))
    return values, jnp.all(jnp.isfinite(values), axis=-1)


def interpolation_error(
    manipulator: AbstractManipulator, params: AbstractParameters, table: CompensationTable, values: str = "actuators",
    tool_point=None,
) -> InterpolationError:
    """The table's interpolation error at its cell midpoints (see the module docstring), when
    the controller interpolates its ``values``: ``"actuators"`` (the commands themselves) or
    ``"corrections"`` (added to the nominal model's commands); ``tool_point`` (3,) is the
    model's measurement point by default."""
    if values not in ("actuators", "corrections"):
        raise JaxcalInputError(f"values must be 'actuators' or 'corrections', got {values!r}")
    if tool_point is None:
        tool_point = tool_point_of(manipulator)
    centres = [(a[:-1] + a[1:]) / 2 for a in (np.asarray(a) for a in table.axes)]
    midpoints = np.stack([m.ravel() for m in np.meshgrid(*centres, indexing="ij")], axis=-1)
    tool_point = device_array(tool_point, jnp.float64)
    chunk = min(TABLE_CHUNK, midpoints.shape[0])
    pieces = list(map_in_chunks(lambda m: _midpoint_errors(manipulator, params, table, values, tool_point, m),
                                row_blocks(midpoints, chunk), chunk))
    position, orientation, tilt, command, ok = (np.concatenate(p) for p in zip(*pieces))
    keep = ok
    count = int(keep.sum())

    def stat(values, reduce):
        values = np.asarray(values)[keep]
        return float(reduce(values)) if count else float("nan")

    return InterpolationError(
        midpoints=int(midpoints.shape[0]),
        evaluated=count,
        max_command_error=stat(command, np.max),
        mean_command_error=stat(command, np.mean),
        max_position_error=stat(position, np.max),
        mean_position_error=stat(position, np.mean),
        max_tilt_error=stat(tilt, np.max),
        mean_tilt_error=stat(tilt, np.mean),
        max_orientation_error=stat(orientation, np.max),
    )


@program
def _midpoint_errors(manipulator, params, table, values, tool_point, midpoints):
    """``(position, orientation, tilt, command error, ok)`` (M,) each at the ``midpoints``
    (M, n_task) when the controller interpolates ``values``: one program."""
    exact = inverse_kinematics(manipulator, params, midpoints)
    interpolated, ok = interpolate(table, midpoints, values)
    if values == "corrections":
        nominal = inverse_kinematics(manipulator, nominal_parameters_of(manipulator), midpoints)
        interpolated, ok = interpolated + nominal.actuators, ok & nominal.converged
    ok = ok & exact.converged & exact.within_stroke
    safe = jnp.where(ok[:, None], interpolated, exact.actuators)
    driven = forward_kinematics(manipulator, params, safe, exact.configuration)
    ok = ok & driven.converged
    position, orientation, tilt, _ = jax.vmap(lambda t, a: pose_errors(t, a, tool_point))(exact.pose, driven.pose)
    command = jnp.max(jnp.abs(safe - exact.actuators), axis=-1)
    return position, orientation, tilt, command, ok
