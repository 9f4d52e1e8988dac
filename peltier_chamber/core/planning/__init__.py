"""The plan: the chamber's physical limit on a known trace (an LP on the Table 5 model)."""
from .planner import (STARTS, InfeasibleAhead, InfeasibleSegment, Plan, PlanError, PlanParams,
                      plan_profile, plan_reference, read_plan)

__all__ = ['STARTS', 'InfeasibleAhead', 'InfeasibleSegment', 'Plan', 'PlanError', 'PlanParams', 'plan_profile',
           'plan_reference', 'read_plan']
