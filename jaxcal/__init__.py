"""jaxcal: kinematic calibration of parallel manipulators in JAX.

Importing jaxcal switches JAX to float64 (``jax_enable_x64``): calibration resolves
micrometres over metres. Units everywhere: metres and radians.
"""

from . import _config  # noqa: F401  (float64 before anything else touches JAX)
from ._calibration import (
    DEFAULT_RIDGE_GRID,
    METHODS,
    CalibrationResult,
    calibrate,
    choose_parameter,
    compare_methods,
    default_grid,
    identify_batch,
    make_solver,
    pilot_rank,
    repeat_data,
    resolve_base,
    sweep,
)
from ._errors import JaxcalInputError
from ._evaluation import OutputErrors, output_error_statistics, output_errors
from ._identification import (
    CONVERGED,
    DIVERGED,
    KINEMATICS_FAILED,
    MAX_ITERATIONS,
    STATUS_NAMES,
    IdentificationResult,
    base_parameter_indices,
    identify,
    status_names,
)
from ._identifiability import RANK_RTOL, IdentifiabilityReport, identifiability
from ._jacobian import IdentificationJacobian, identification_jacobian, predict_measurements
from ._kinematics import (
    RESIDUAL_TOLERANCE,
    ForwardKinematicsResult,
    InverseKinematicsResult,
    WorkspaceReport,
    check_workspace,
    forward_kinematics,
    inverse_kinematics,
    sample_tasks,
    task_grid,
    within_stroke,
)
from ._manipulator import (
    POSE_COMPONENT_NAMES,
    POSE_COMPONENT_UNITS,
    AbstractManipulator,
    AbstractParameters,
    flatten_parameters,
    parameter_names,
    parameter_units,
    parameters_as_dict,
)
from ._measurement import Measurement
from ._parameter_choice import RULES
from ._simulation import (
    ANGLE_ERROR,
    LENGTH_ERROR,
    CalibrationData,
    perturb_parameters,
    simulate_measurements,
)
from ._solvers import AbstractSolver, LeastSquares, LinearStep, Ridge, StackedSolver, TruncatedSVD, stack_solvers
from ._root import NewtonOptions, newton_root
from ._rotation import angles_from_rotation, rotation_from_angles
from .models import MODELS, SolarTracker, ThreePRS, get_model

__version__ = "0.1.0"

__all__ = [
    "ANGLE_ERROR",
    "CONVERGED",
    "DEFAULT_RIDGE_GRID",
    "DIVERGED",
    "KINEMATICS_FAILED",
    "LENGTH_ERROR",
    "MAX_ITERATIONS",
    "METHODS",
    "RULES",
    "STATUS_NAMES",
    "AbstractSolver",
    "CalibrationData",
    "CalibrationResult",
    "IdentificationResult",
    "LeastSquares",
    "LinearStep",
    "OutputErrors",
    "Ridge",
    "StackedSolver",
    "TruncatedSVD",
    "base_parameter_indices",
    "calibrate",
    "choose_parameter",
    "compare_methods",
    "default_grid",
    "identify",
    "identify_batch",
    "make_solver",
    "output_error_statistics",
    "output_errors",
    "pilot_rank",
    "repeat_data",
    "stack_solvers",
    "perturb_parameters",
    "resolve_base",
    "simulate_measurements",
    "status_names",
    "sweep",
    "MODELS",
    "POSE_COMPONENT_NAMES",
    "POSE_COMPONENT_UNITS",
    "RANK_RTOL",
    "RESIDUAL_TOLERANCE",
    "AbstractManipulator",
    "AbstractParameters",
    "ForwardKinematicsResult",
    "IdentifiabilityReport",
    "IdentificationJacobian",
    "InverseKinematicsResult",
    "JaxcalInputError",
    "Measurement",
    "NewtonOptions",
    "SolarTracker",
    "ThreePRS",
    "WorkspaceReport",
    "angles_from_rotation",
    "check_workspace",
    "flatten_parameters",
    "forward_kinematics",
    "get_model",
    "identifiability",
    "identification_jacobian",
    "inverse_kinematics",
    "newton_root",
    "parameter_names",
    "parameter_units",
    "parameters_as_dict",
    "predict_measurements",
    "rotation_from_angles",
    "sample_tasks",
    "task_grid",
    "within_stroke",
]
