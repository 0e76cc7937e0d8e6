"""Design studies by differentiation: where to measure, and what to build."""

from ._design_problem import DesignProblem, design_problem, plan_jacobian, with_geometry
from ._indices import CRITERIA, Criterion, PlanIndices, PredictedError, plan_criterion, plan_indices, plan_loss, predicted_error
from ._plans import PlanOptimisation, optimise_plan, random_plans, plan_feasibility, tasks_from_logits, logits_from_tasks
from ._selection import PlanSelection, exchange_plan
from ._validation import PlanMonteCarlo, ValidationSettings, ErrorDistribution, error_distribution, measurements_at, poses_to_match, validate_plan
