"""Settings of the reproduction of the reference study (all SI units)."""

import dataclasses
import math
import numbers

from .._core.errors import JaxcalInputError
from .._measurement.simulation import ANGLE_ERROR, LENGTH_ERROR
from ..models import Hexapod, SolarTracker, ThreePRS

#: The reference study's two manipulators.
STUDY_MODELS = ("3prs", "ru-pus-prs")


@dataclasses.dataclass(frozen=True)
class StudySettings:
    """Everything that fixes a run of ``jaxcal reproduce``.

    **Fields:**

    - `models`: the models studied (built-in names or ``path.py:Class`` specs).
    - `n_poses`: identification poses per case.
    - `evaluation_points`: target grid points per task axis, per model, for the output
      errors (the built-in models' own ``evaluation_points_per_axis`` by default); a model not
      listed gets its own, else about 300 targets (:meth:`points_for`).
    - `ridge_grid_size`: number of log-spaced ridge parameters (1e-14 to 1e2).
    - `length_error`, `angle_error`: std of the simulated geometric errors, m and rad.
    - `position_std`, `orientation_std`: measurement noise std, m and rad.
    - `seed`: the PRNG seed; each case derives its keys from it and the case's name.
    - `trials`: realisations of errors and noise per case over which the findings are judged
      (the Monte Carlo; the first is the case the tables show).
    - `range_trials`: of those, how many have their whole grids of mu and k swept (for the
      acceptable ranges of the parameters).
    - `max_iterations`: per identification.
    - `chunk_size`: identifications per compiled call (see :func:`jaxcal.identify_batch`): the
      grids and the Monte Carlo of a case then run one compiled program, not one per batch
      size. The default fits the Monte Carlo's 24 trials without padding.

    A bad field is refused when the settings are made (:class:`jaxcal.JaxcalInputError`
    naming it), not in the middle of a run.
    """

    models: tuple = STUDY_MODELS
    n_poses: int = 50
    evaluation_points: tuple = tuple((cls.name, cls.evaluation_points_per_axis) for cls in (ThreePRS, SolarTracker, Hexapod))
    ridge_grid_size: int = 64
    length_error: float = LENGTH_ERROR
    angle_error: float = ANGLE_ERROR
    position_std: float = 5e-6
    orientation_std: float = 2e-5
    seed: int = 2016
    trials: int = 24
    range_trials: int = 4
    max_iterations: int = 20
    chunk_size: int = 24

    def __post_init__(self):
        """Refuse a bad field by name here, not in the middle of a run."""

        def integer(name, lowest):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < lowest:
                raise JaxcalInputError(f"StudySettings.{name} must be an integer >= {lowest}, got {value!r}")

        def number(name, positive):
            value = getattr(self, name)
            ok = isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)
            if not ok or value < 0 or (positive and value == 0):
                bound = "> 0" if positive else ">= 0"
                raise JaxcalInputError(f"StudySettings.{name} must be a finite number {bound} (SI units), got {value!r}")

        if not isinstance(self.models, tuple) or not self.models or not all(isinstance(m, str) for m in self.models):
            raise JaxcalInputError(f"StudySettings.models must be a non-empty tuple of model names, got {self.models!r}")
        pairs = self.evaluation_points
        if not isinstance(pairs, tuple) or not all(
            isinstance(p, tuple) and len(p) == 2 and isinstance(p[0], str)
            and isinstance(p[1], numbers.Integral) and not isinstance(p[1], bool) and p[1] >= 2
            for p in pairs
        ):
            raise JaxcalInputError(
                f"StudySettings.evaluation_points must be a tuple of (model name, points per axis >= 2) pairs, got {pairs!r}"
            )
        for name, lowest in (("n_poses", 1), ("ridge_grid_size", 1), ("trials", 0), ("range_trials", 0),
                             ("max_iterations", 1), ("chunk_size", 1)):
            integer(name, lowest)
        if isinstance(self.seed, bool) or not isinstance(self.seed, numbers.Integral) or self.seed < 0:
            raise JaxcalInputError(f"StudySettings.seed must be an integer >= 0, got {self.seed!r}")
        for name, positive in (("length_error", False), ("angle_error", False), ("position_std", True),
                               ("orientation_std", True)):
            number(name, positive)

    @classmethod
    def quick(cls, trials: int = 8, models: tuple = STUDY_MODELS) -> "StudySettings":
        """A small run for tests and the notebook: fewer poses, targets, grid points and trials."""
        return cls(
            models=models,
            n_poses=24,
            evaluation_points=(("3prs", 3), ("ru-pus-prs", 5), ("hexapod", 2)),
            ridge_grid_size=12,
            trials=trials,
            range_trials=2,
            max_iterations=12,
        )

    def points_for(self, manipulator) -> int:
        """Target grid points per task axis for ``manipulator`` (a model or its name)."""
        name = manipulator if isinstance(manipulator, str) else manipulator.name
        table = dict(self.evaluation_points)
        if name in table:
            return table[name]
        if manipulator.evaluation_points_per_axis:
            return manipulator.evaluation_points_per_axis
        n_task = len(manipulator.task_components)
        return max(2, math.floor(300 ** (1.0 / n_task)))
