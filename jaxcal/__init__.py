"""jaxcal: kinematic calibration of parallel manipulators in JAX.

jaxcal computes in float64 (calibration resolves micrometres over metres) and SI units (m,
rad). Importing it changes nothing global; call :func:`jaxcal.configure` first (it switches
JAX to float64 and sets the thread settings jaxcal's benchmarks justified). ``docs/api.md``
lists every public name.
"""

import importlib.metadata as _metadata

from . import measurements, models
from ._batch import concatenate_problems, identify_batch, problem_batch, repeat_problem, stack_problems, sweep
from ._calibration import CalibrationResult, calibrate, unseen_directions
from ._compensation_table import CompensationTable, InterpolationError, compensation_table, interpolate, interpolation_error
from ._config import configure, enable_compilation_cache
from ._programs import enable_program_store
from ._data import CalibrationData
from ._errors import IdentificationError, JaxcalError, JaxcalInputError
from ._evaluation import OutputErrors, OutputErrorStatistics, output_error_statistics, output_errors
from ._frames import (
    FramedParameters,
    MeasurementFrames,
    MeasurementSetup,
    datum_true_parameters,
    gauge_directions,
    initial_alignment,
    measurement_setup,
)
from ._identifiability import (
    RANK_RTOL,
    EliminatedParameter,
    IdentifiabilityReport,
    base_parameter_indices,
    generic_base_indices,
    identifiability,
    model_identifiability,
    resolve_identified,
    resolve_second_stage,
)
from ._identification import RESULTS, STATUS_NAMES, IdentificationResult, identify, status_names
from ._io import (
    MeasurementFile,
    read_measurements,
    read_parameters,
    read_prior,
    read_targets,
    write_atomic,
    write_measurements,
    write_parameters,
    write_result,
)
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
    task_coordinates,
    task_grid,
    tool_pose,
    tool_poses,
    within_output_range,
    within_stroke,
)
from ._manipulator import POSE_COMPONENT_NAMES, POSE_COMPONENT_UNITS, AbstractManipulator, tool_point_of
from ._instrumented import Instrumented, InstrumentedParameters
from ._contact import touching_actuators
from ._measurement import AbstractMeasurement, Measurement
from ._methods import METHODS, ROBUST_MAX_ITERATIONS, RULES, default_grid, make_solver
from ._parameter_choice import ParameterChoice, RuleCurves, choose_parameter, rule_curves
from ._parameters import (
    AbstractParameters,
    flatten_parameters,
    parameter_names,
    parameter_units,
    parameters_as_dict,
    parameters_from_dict,
)
from ._prior import prior_standard_deviations
from ._problem import CalibrationProblem, Linearisation
from ._robust import OUTLIER_WEIGHT, PoseResiduals, RobustLoss, pose_residuals
from ._root import NewtonOptions
from ._rotation import angles_from_rotation, rigid_alignment, rotation_from_angles
from ._simulation import ANGLE_ERROR, LENGTH_ERROR, perturb_parameters, plant_blunders, simulate_measurements
from ._stages import Staged, refined_problem, second_stage, second_stage_batch
from ._solvers import AbstractSolver, LeastSquares, LinearStep, Ridge, StackedSolver, TruncatedSVD, stack_solvers
from ._uncertainty import Correlation, ParameterUncertainty, parameter_uncertainty
from .models import MODELS, Hexapod, SolarTracker, ThreePRS, get_model

try:  # one version, pyproject.toml's, as installed
    __version__ = _metadata.version("jaxcal")
except _metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "unknown"

__all__ = [
    "ANGLE_ERROR",
    "AbstractManipulator",
    "AbstractMeasurement",
    "AbstractParameters",
    "AbstractSolver",
    "CalibrationData",
    "CalibrationProblem",
    "CalibrationResult",
    "CompensationTable",
    "Correlation",
    "EliminatedParameter",
    "ForwardKinematicsResult",
    "FramedParameters",
    "Hexapod",
    "IdentifiabilityReport",
    "IdentificationError",
    "IdentificationJacobian",
    "IdentificationResult",
    "Instrumented",
    "InstrumentedParameters",
    "InterpolationError",
    "InverseKinematicsResult",
    "JaxcalError",
    "JaxcalInputError",
    "LENGTH_ERROR",
    "LeastSquares",
    "LinearStep",
    "Linearisation",
    "METHODS",
    "MODELS",
    "Measurement",
    "MeasurementFile",
    "MeasurementFrames",
    "MeasurementSetup",
    "NewtonOptions",
    "OUTLIER_WEIGHT",
    "OutputErrorStatistics",
    "OutputErrors",
    "POSE_COMPONENT_NAMES",
    "POSE_COMPONENT_UNITS",
    "ParameterChoice",
    "ParameterUncertainty",
    "PoseResiduals",
    "RANK_RTOL",
    "RESIDUAL_TOLERANCE",
    "RESULTS",
    "ROBUST_MAX_ITERATIONS",
    "RULES",
    "Ridge",
    "RobustLoss",
    "RuleCurves",
    "STATUS_NAMES",
    "SolarTracker",
    "StackedSolver",
    "Staged",
    "ThreePRS",
    "TruncatedSVD",
    "WorkspaceReport",
    "angles_from_rotation",
    "base_parameter_indices",
    "calibrate",
    "check_workspace",
    "choose_parameter",
    "compensation_table",
    "concatenate_problems",
    "configure",
    "datum_true_parameters",
    "default_grid",
    "enable_compilation_cache",
    "enable_program_store",
    "flatten_parameters",
    "forward_kinematics",
    "gauge_directions",
    "generic_base_indices",
    "get_model",
    "identifiability",
    "identification_jacobian",
    "identify",
    "identify_batch",
    "initial_alignment",
    "interpolate",
    "interpolation_error",
    "inverse_kinematics",
    "make_solver",
    "measurement_setup",
    "measurements",
    "model_identifiability",
    "models",
    "output_error_statistics",
    "output_errors",
    "parameter_names",
    "parameter_uncertainty",
    "parameter_units",
    "parameters_as_dict",
    "parameters_from_dict",
    "perturb_parameters",
    "plant_blunders",
    "pose_residuals",
    "predict_measurements",
    "prior_standard_deviations",
    "problem_batch",
    "read_measurements",
    "read_parameters",
    "read_prior",
    "read_targets",
    "refined_problem",
    "repeat_problem",
    "resolve_identified",
    "resolve_second_stage",
    "rigid_alignment",
    "rotation_from_angles",
    "rule_curves",
    "sample_tasks",
    "second_stage",
    "second_stage_batch",
    "simulate_measurements",
    "stack_problems",
    "stack_solvers",
    "status_names",
    "sweep",
    "task_coordinates",
    "task_grid",
    "tool_point_of",
    "tool_pose",
    "tool_poses",
    "touching_actuators",
    "unseen_directions",
    "within_output_range",
    "within_stroke",
    "write_atomic",
    "write_measurements",
    "write_parameters",
    "write_result",
]
