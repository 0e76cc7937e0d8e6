"""Design studies by differentiation: where to measure, and what to build."""

from ._design_problem import DesignProblem, design_problem, plan_jacobian, with_geometry
from ._indices import (
    CRITERIA,
    Criterion,
    PlanIndices,
    PredictedError,
    plan_criterion,
    plan_indices,
    plan_loss,
    predicted_error,
)
from .._io import plan_csv, read_plan, write_plan
from ._plans import (
    PlanOptimisation,
    check_plan_size,
    logits_from_tasks,
    optimise_plan,
    plan_feasibility,
    random_plans,
    tasks_from_logits,
)
from ._selection import PlanSelection, exchange_plan
from ._validation import (
    ErrorDistribution,
    PlanMonteCarlo,
    ValidationSettings,
    error_distribution,
    measurements_at,
    poses_to_match,
    validate_plan,
)

__all__ = [
    "CRITERIA",
    "Criterion",
    "DesignProblem",
    "ErrorDistribution",
    "PlanIndices",
    "PlanMonteCarlo",
    "PlanOptimisation",
    "PlanSelection",
    "PredictedError",
    "ValidationSettings",
    "check_plan_size",
    "design_problem",
    "error_distribution",
    "exchange_plan",
    "logits_from_tasks",
    "measurements_at",
    "optimise_plan",
    "plan_criterion",
    "plan_csv",
    "plan_feasibility",
    "plan_indices",
    "plan_jacobian",
    "plan_loss",
    "poses_to_match",
    "predicted_error",
    "random_plans",
    "read_plan",
    "tasks_from_logits",
    "validate_plan",
    "with_geometry",
    "write_plan",
]
