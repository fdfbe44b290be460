"""The README's worked example of a new criterion works as written."""

from __future__ import annotations

import casadi as ca
import numpy as np

from planner.criteria import CATALOGUE, Context, Criterion
from planner.criteria.base import make_context
from planner.model.sources import load_robot
from planner.model.taskspace import TaskSpaceSpec


class Height(Criterion):
    """L = -z of the task frame's origin [m] (maximise the height)."""

    name = "height"
    summary = "height of the task frame"
    formula = "-z"
    unit = "m"

    def expression(self, ctx: Context) -> ca.SX:
        return -ctx.task.pose.p[2]


def test_a_new_criterion_is_one_class_and_one_entry(monkeypatch):
    monkeypatch.setitem(CATALOGUE, "height", Height)
    from planner.criteria import make_criterion

    robot = load_robot("panda")
    q = robot.bounds.middle()
    ctx = make_context(robot, TaskSpaceSpec(("x", "y", "z"), "none", "z"), q)
    bound = make_criterion("height", {}).bind(ctx)
    z = robot.frame_placement(q).translation[2]
    np.testing.assert_allclose(bound.value(q), -z, atol=1e-12)
