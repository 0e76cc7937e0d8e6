"""The building blocks jaxcal's workflow is made of, for those who compose their own.

Everything here is public and documented, and keeps its signature as the top level does; it
is apart so that :mod:`jaxcal`'s own namespace stays the workflow a user writes (lineax and
optimistix keep theirs the same way). Here: the solver objects behind the method names
(:class:`LeastSquares`, :class:`Ridge`, :class:`TruncatedSVD`, :func:`make_solver`, stacks of
them for a batch), result pieces (:class:`ForwardKinematicsResult`, :class:`Linearisation`,
...), problem batches and stages (:func:`stack_problems`, :func:`second_stage_batch`, ...),
identified sets (:func:`base_parameter_indices`, :func:`resolve_identified`), kinematics and
rotation helpers, the measurement frames' datum (:func:`datum_true_parameters`,
:func:`gauge_directions`), simulation helpers (:func:`plant_blunders`) and the program store
(:func:`enable_program_store`, :func:`enable_compilation_cache`), and the thread settings jaxlib
0.10 needs (:func:`limit_threads`).
"""

from ._calibration.batch import concatenate_problems, repeat_problem, stack_problems
from ._calibration.calibrate import unseen_directions
from ._calibration.identify import STATUS_NAMES, status_names
from ._calibration.methods import ROBUST_MAX_ITERATIONS, make_solver
from ._calibration.parameter_choice import RuleCurves, rule_curves
from ._calibration.solvers import (
    AbstractSolver,
    LeastSquares,
    LinearStep,
    Ridge,
    StackedSolver,
    TruncatedSVD,
    stack_solvers,
)
from ._calibration.stages import Staged, refined_problem, second_stage_batch
from ._calibration.uncertainty import Correlation
from ._core.config import enable_compilation_cache
from ._core.threads import AFFECTED_JAXLIB, limit_threads, needs_thread_limit
from ._core.programs import enable_program_store
from ._evaluation.compensation_table import InterpolationError, interpolation_error
from ._identification.frames import (
    FramedParameters,
    datum_true_parameters,
    gauge_directions,
    initial_alignment,
)
from ._identification.identifiability import (
    EliminatedParameter,
    RANK_RTOL,
    base_parameter_indices,
    generic_base_indices,
    resolve_identified,
    resolve_second_stage,
)
from ._identification.jacobian import IdentificationJacobian
from ._identification.prior import prior_standard_deviations
from ._identification.problem import Linearisation
from ._identification.robust import OUTLIER_WEIGHT, PoseResiduals, pose_residuals
from ._kinematics.kinematics import (
    ForwardKinematicsResult,
    InverseKinematicsResult,
    RESIDUAL_TOLERANCE,
    WorkspaceReport,
    task_coordinates,
    tool_pose,
    tool_poses,
    within_output_range,
    within_stroke,
)
from ._kinematics.manipulator import POSE_COMPONENT_NAMES, POSE_COMPONENT_UNITS, tool_point_of
from ._kinematics.parameters import flatten_parameters
from ._kinematics.root import NewtonOptions
from ._kinematics.rotation import angles_from_rotation, rigid_alignment, rotation_from_angles
from ._measurement.contact import touching_actuators
from ._measurement.instrumented import InstrumentedParameters
from ._measurement.simulation import ANGLE_ERROR, LENGTH_ERROR, plant_blunders

__all__ = [
    "AFFECTED_JAXLIB",
    "ANGLE_ERROR",
    "AbstractSolver",
    "Correlation",
    "EliminatedParameter",
    "ForwardKinematicsResult",
    "FramedParameters",
    "IdentificationJacobian",
    "InstrumentedParameters",
    "InterpolationError",
    "InverseKinematicsResult",
    "LENGTH_ERROR",
    "LeastSquares",
    "LinearStep",
    "Linearisation",
    "NewtonOptions",
    "OUTLIER_WEIGHT",
    "POSE_COMPONENT_NAMES",
    "POSE_COMPONENT_UNITS",
    "PoseResiduals",
    "RANK_RTOL",
    "RESIDUAL_TOLERANCE",
    "ROBUST_MAX_ITERATIONS",
    "Ridge",
    "RuleCurves",
    "STATUS_NAMES",
    "StackedSolver",
    "Staged",
    "TruncatedSVD",
    "WorkspaceReport",
    "angles_from_rotation",
    "base_parameter_indices",
    "concatenate_problems",
    "datum_true_parameters",
    "enable_compilation_cache",
    "enable_program_store",
    "flatten_parameters",
    "gauge_directions",
    "generic_base_indices",
    "initial_alignment",
    "interpolation_error",
    "limit_threads",
    "make_solver",
    "needs_thread_limit",
    "plant_blunders",
    "pose_residuals",
    "prior_standard_deviations",
    "refined_problem",
    "repeat_problem",
    "resolve_identified",
    "resolve_second_stage",
    "rigid_alignment",
    "rotation_from_angles",
    "rule_curves",
    "second_stage_batch",
    "stack_problems",
    "stack_solvers",
    "status_names",
    "task_coordinates",
    "tool_point_of",
    "tool_pose",
    "tool_poses",
    "touching_actuators",
    "unseen_directions",
    "within_output_range",
    "within_stroke",
]
