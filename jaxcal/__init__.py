"""jaxcal: kinematic calibration of parallel manipulators in JAX.

jaxcal computes in float64 (calibration resolves micrometres over metres) and SI units (m,
rad). Importing it changes nothing global; call :func:`jaxcal.configure` first (it switches
JAX to float64).

The top level is the workflow a user writes: models and their kinematics, measurements,
the calibration problem, identification and calibration with the methods ``"ls"``, ``"re"`` and
``"tsvd"`` and the rules that choose their parameter, uncertainty, evaluation and compensation.
Files are :mod:`jaxcal.io`; design studies :mod:`jaxcal.design`; the reference study
:mod:`jaxcal.study`; contract checks for models of your own :mod:`jaxcal.testing`; the
building blocks the workflow is made of (solver objects, result pieces, kinematics helpers)
:mod:`jaxcal.internal`.
"""

import importlib as _importlib
import importlib.metadata as _metadata

from . import internal, io, measurements, models
from ._calibration.batch import identify_batch, problem_batch, sweep
from ._calibration.calibrate import CalibrationResult, calibrate
from ._calibration.identify import IdentificationResult, RESULTS, identify
from ._calibration.methods import METHODS, RULES, default_grid
from ._calibration.parameter_choice import ParameterChoice, choose_parameter
from ._calibration.stages import second_stage
from ._calibration.uncertainty import ParameterUncertainty, parameter_uncertainty
from ._core.config import configure
from ._core.errors import IdentificationError, JaxcalError, JaxcalInputError
from ._evaluation.compensation_table import CompensationTable, compensation_table, interpolate
from ._evaluation.output_errors import (
    OutputErrorStatistics,
    OutputErrors,
    output_error_statistics,
    output_errors,
)
from ._identification.frames import MeasurementFrames
from ._identification.identifiability import IdentifiabilityReport, identifiability, model_identifiability
from ._identification.jacobian import identification_jacobian
from ._identification.problem import CalibrationProblem
from ._identification.robust import RobustLoss
from ._kinematics.kinematics import (
    check_workspace,
    forward_kinematics,
    inverse_kinematics,
    sample_tasks,
    task_grid,
)
from ._kinematics.manipulator import AbstractManipulator
from ._kinematics.parameters import (
    AbstractParameters,
    parameter_names,
    parameter_units,
    parameters_as_dict,
    parameters_from_dict,
)
from ._measurement.data import CalibrationData
from ._measurement.instrumented import Instrumented
from ._measurement.measurement import AbstractMeasurement, Measurement
from ._measurement.prediction import predict_measurements
from ._measurement.simulation import perturb_parameters, simulate_measurements
from .models import Hexapod, MODELS, SolarTracker, ThreePRS, get_model

__version__ = _metadata.version("jaxcal")

__all__ = [
    "AbstractManipulator",
    "AbstractMeasurement",
    "AbstractParameters",
    "CalibrationData",
    "CalibrationProblem",
    "CalibrationResult",
    "CompensationTable",
    "Hexapod",
    "IdentifiabilityReport",
    "IdentificationError",
    "IdentificationResult",
    "Instrumented",
    "JaxcalError",
    "JaxcalInputError",
    "METHODS",
    "MODELS",
    "Measurement",
    "MeasurementFrames",
    "OutputErrorStatistics",
    "OutputErrors",
    "ParameterChoice",
    "ParameterUncertainty",
    "RESULTS",
    "RULES",
    "RobustLoss",
    "SolarTracker",
    "ThreePRS",
    "calibrate",
    "check_workspace",
    "choose_parameter",
    "compensation_table",
    "configure",
    "default_grid",
    "design",
    "forward_kinematics",
    "get_model",
    "identifiability",
    "identification_jacobian",
    "identify",
    "identify_batch",
    "internal",
    "interpolate",
    "inverse_kinematics",
    "io",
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
    "predict_measurements",
    "problem_batch",
    "sample_tasks",
    "second_stage",
    "simulate_measurements",
    "study",
    "sweep",
    "task_grid",
    "testing",
]

# jaxcal.design, jaxcal.study (which imports matplotlib) and jaxcal.testing load when first
# used, so that `import jaxcal` stays as quick as the workflow needs.
_LAZY_MODULES = ("design", "study", "testing")


def __getattr__(name):
    if name in _LAZY_MODULES:
        return _importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return list(__all__)
