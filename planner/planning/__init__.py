"""Planning a problem: a pipeline of small registered steps (`planner.planning.pipeline`)."""

from planner.planning.pipeline import PIPELINES, STEPS, pipeline_of, plan, register_step, run_pipeline
from planner.planning.planner import Planner, PlanSettings, planner_for

__all__ = ["PIPELINES", "STEPS", "PlanSettings", "Planner", "pipeline_of", "plan", "planner_for", "register_step",
           "run_pipeline"]
