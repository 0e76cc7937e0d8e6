"""Settings of the reproduction of the reference study (all SI units)."""

import dataclasses

from .._simulation import ANGLE_ERROR, LENGTH_ERROR


@dataclasses.dataclass(frozen=True)
class StudySettings:
    """Everything that fixes a run of ``jaxcal reproduce``.

    **Fields:**

    - `n_poses`: identification poses per case.
    - `evaluation_points`: target grid points per task axis, per model (3-PRS: 3 axes;
      tracker: 2 axes), for the output errors.
    - `ridge_grid_size`: number of log-spaced ridge parameters (1e-14 to 1e2).
    - `length_error`, `angle_error`: std of the simulated geometric errors, m and rad.
    - `position_std`, `orientation_std`: measurement noise std, m and rad.
    - `seed`: the PRNG seed; each case derives its keys from it and the case's name.
    - `trials`: Monte Carlo trials (0: none).
    - `max_iterations`: per identification.
    """

    n_poses: int = 50
    evaluation_points: tuple = (("3prs", 7), ("ru-pus-prs", 15))
    ridge_grid_size: int = 64
    length_error: float = LENGTH_ERROR
    angle_error: float = ANGLE_ERROR
    position_std: float = 5e-6
    orientation_std: float = 2e-5
    seed: int = 2016
    trials: int = 0
    max_iterations: int = 20

    @classmethod
    def quick(cls, trials: int = 0) -> "StudySettings":
        """A small run for tests and the notebook: fewer poses, targets and grid points."""
        return cls(
            n_poses=24,
            evaluation_points=(("3prs", 3), ("ru-pus-prs", 5)),
            ridge_grid_size=12,
            trials=trials,
            max_iterations=12,
        )

    def points_for(self, model: str) -> int:
        return dict(self.evaluation_points)[model]
