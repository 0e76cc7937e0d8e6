"""Settings of the reproduction of the reference study (all SI units)."""

import dataclasses
import math

from .._simulation import ANGLE_ERROR, LENGTH_ERROR

#: The reference study's two manipulators.
STUDY_MODELS = ("3prs", "ru-pus-prs")


@dataclasses.dataclass(frozen=True)
class StudySettings:
    """Everything that fixes a run of ``jaxcal reproduce``.

    **Fields:**

    - `models`: the models studied (built-in names or ``path.py:Class`` specs).
    - `n_poses`: identification poses per case.
    - `evaluation_points`: target grid points per task axis, per model, for the output
      errors; a model not listed gets about 300 targets (:meth:`points_for`).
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
    """

    models: tuple = STUDY_MODELS
    n_poses: int = 50
    evaluation_points: tuple = (("3prs", 7), ("ru-pus-prs", 15), ("hexapod", 3))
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
        n_task = len(manipulator.task_components)
        return max(2, math.floor(300 ** (1.0 / n_task)))
