"""Measurement models: what an instrument reads at a pose of the platform, and how well.

A measurement model (:class:`AbstractMeasurement`) gives, for the platform pose (6,: x, y, z in
m, alpha, beta, gamma in rad, as in :mod:`jaxcal._kinematics.rotation`), the instrument's reading: a
vector of ``dof`` components, each named and in m or rad, each with its noise standard
deviation. Where the instrument has unknowns of its own (a ballbar's pivots, the reflectors'
places on the platform), :meth:`AbstractMeasurement.nominal_parameters` gives them with their
nominal values, and :class:`jaxcal.Instrumented` identifies them with the geometry; otherwise
the reading is a function of the pose alone. The built-in instruments other than the pose are
in :mod:`jaxcal.measurements`.

:class:`Measurement` is the pose of a tool frame fixed to the platform: its origin is
``tool_point`` (platform frame, m; the platform origin by default), its axes are the platform's.
Measured components, in m and rad:

- 6-DOF (``dof=6``): x, y, z, alpha, beta, gamma.
- 5-DOF (``dof=5``): x, y, z, alpha, beta; everything but gamma, the rotation about the platform
  normal (the tool axis), which neither a machining head nor a solar tracker needs and which a
  5-DOF probe does not see.
- 3-DOF (``dof=3``): x, y, z only, the common laser-tracker case.

Weighting: every residual row is divided by the standard deviation of its component, which
makes the rows dimensionless and of equal statistical weight; the weighted least-squares
solution is then the maximum-likelihood one for independent Gaussian noise.
"""

import abc
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp

from .._core.arrays import device_array
from .._core.errors import JaxcalInputError
from .._kinematics.manipulator import POSE_COMPONENT_NAMES, POSE_COMPONENT_UNITS
from .._kinematics.rotation import rotation_from_angles
from .._kinematics.small_linalg import small_matmul

_COMPONENTS = {6: (0, 1, 2, 3, 4, 5), 5: (0, 1, 2, 3, 4), 3: (0, 1, 2)}


class AbstractMeasurement(eqx.Module):
    """An instrument: its reading (``dof`` components) as a pure function of the platform pose.

    Subclasses give `component_names` and `component_units` (tuples of ``dof`` names, and of
    ``"m"`` or ``"rad"``), `standard_deviations` ((dof,), in those units) and :meth:`read`;
    an instrument with unknowns of its own also gives :meth:`nominal_parameters`. Fields that
    set the compiled program (constants, stds) are static: an instrument is hashable, so that
    the base sets found for it are cached.
    """

    @property
    @abc.abstractmethod
    def component_names(self) -> tuple:
        """Names of the ``dof`` components of a reading."""

    @property
    @abc.abstractmethod
    def component_units(self) -> tuple:
        """Unit of each component, ``"m"`` or ``"rad"``."""

    @property
    @abc.abstractmethod
    def standard_deviations(self):
        """(dof,) noise standard deviation of each component, in its unit."""

    @abc.abstractmethod
    def read(self, pose, params):
        """The reading (dof,) at the platform pose (6,), m and rad, with the instrument's own
        parameters ``params`` (:meth:`nominal_parameters`' type; None for one that has none).
        A pure JAX function, differentiable in both."""

    #: Whether the instrument is a contact (a fixed point or a plane touched from many poses):
    #: its readings are zero at every recorded pose, the machine having been driven until it
    #: touched; simulation and identifiability then use the poses where the machine touches
    #: (:func:`jaxcal.internal.touching_actuators`), and the design studies refuse it.
    touches: ClassVar[bool] = False

    def nominal_parameters(self):
        """The instrument's own unknowns (an :class:`jaxcal.AbstractParameters`) at their
        nominal values, identified with the geometry by :class:`jaxcal.Instrumented`; None
        when it has none (the default)."""
        return None

    @property
    def dof(self) -> int:
        """Number of components of one reading."""
        return len(self.component_names)

    @property
    def weights(self):
        """(dof,) row weights, ``1 / standard_deviations``."""
        return 1.0 / self.standard_deviations

    def measure(self, pose):
        """The reading (dof,) at the platform pose (6,), the instrument at its nominal values."""
        return self.read(pose, self.nominal_parameters())


class Measurement(AbstractMeasurement):
    """The pose of a tool frame, in full or in part (see the module docstring).

    **Arguments:**

    - `dof`: 6, 5 or 3.
    - `position_std`: standard deviation of a position component, m (5e-6).
    - `orientation_std`: standard deviation of an angle, rad (2e-5).
    - `tool_point`: (3,) measured point in the platform frame, m.
    """

    dof: int = eqx.field(static=True, default=6)  # type: ignore[assignment]
    position_std: float = eqx.field(static=True, default=5e-6)
    orientation_std: float = eqx.field(static=True, default=2e-5)
    tool_point: tuple = eqx.field(static=True, default=(0.0, 0.0, 0.0))

    def __check_init__(self):
        if self.dof not in _COMPONENTS:
            raise JaxcalInputError(f"measurement dof must be 6, 5 or 3, got {self.dof!r}")
        for name in ("position_std", "orientation_std"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0):
                raise JaxcalInputError(f"{name} must be a positive number, got {value!r}")
        if len(self.tool_point) != 3:
            raise JaxcalInputError(f"tool_point must have 3 entries (m), got {self.tool_point!r}")

    @property
    def components(self) -> tuple:
        """Indices into the pose 6-vector of the measured components."""
        return _COMPONENTS[self.dof]

    @property
    def component_names(self) -> tuple:
        return tuple(POSE_COMPONENT_NAMES[i] for i in self.components)

    @property
    def component_units(self) -> tuple:
        return tuple(POSE_COMPONENT_UNITS[i] for i in self.components)

    @property
    def standard_deviations(self):
        """(dof,) standard deviation of each measured component, m or rad."""
        std = [self.position_std] * 3 + [self.orientation_std] * 3
        return device_array([std[i] for i in self.components], jnp.float64)

    def read(self, pose, params=None):
        """Measured components (dof,) of the tool frame for a platform pose (6,); the pose
        measurement has no parameters of its own (``params`` is None)."""
        del params
        tool = pose[:3] + small_matmul(rotation_from_angles(pose[3:]), jnp.asarray(self.tool_point))
        full = jnp.concatenate([tool, pose[3:]])
        return full[jnp.asarray(self.components)]
