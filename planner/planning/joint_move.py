"""A program's joint move: from one configuration to another, clear of the obstacles.

The straight line q(l) = q_a + l (q_b - q_a), l in [0, 1], is taken where it keeps the margin
(less `tolerances.JOINT_MOVE_SLACK`) at every point `tolerances.JOINT_MOVE_STEP` apart in the
largest joint. Otherwise OMPL's RRT-Connect plans in the box of the joint limits (at most half
a turn beyond the move's ends), every state checked with the plan's coal scene and every
motion between states at points `tolerances.JOINT_MOVE_SEARCH_STEP` apart (in one batch per
motion: `CollisionScene.keeps`); OMPL's simplifier then shortcuts and smooths the path
(B-spline smoothing, which keeps it valid). The result is checked again at points
`JOINT_MOVE_STEP` apart; where it comes inside the margin between the planner's checks, the
move is planned again with its motions checked that finely. A move OMPL cannot solve within
its time budget is a `JointMoveError` naming it.
"""

from __future__ import annotations

import gc
import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from planner import tolerances
from planner.errors import JointMoveError
from planner.model.collision import CollisionScene
from planner.model.robots import Robot

log = logging.getLogger(__name__)

SEED = 20261222  # OMPL's random seed: a program plans the same moves every run
_SEEDED: list[bool] = []
COARSE = 8  # a motion's every COARSE-th configuration is checked before all of them


@dataclass(frozen=True)
class JointPath:
    """A planned joint move: its configurations (K x n, dense: at most `JOINT_MOVE_STEP` apart in
    the largest joint), how it was found and what it keeps."""

    name: str
    Q: np.ndarray
    how: str  # "straight" | "planned"
    clearance: float | None  # m, the smallest along Q (None without a scene)
    data: dict[str, Any] = field(default_factory=dict)  # the planner's numbers (time, states)


def densified(Q: np.ndarray, step: float) -> np.ndarray:
    """The polyline through the rows of Q with points at most `step` apart in the largest joint."""
    out = [Q[:1]]
    for a, b in zip(Q[:-1], Q[1:], strict=True):
        k = max(1, int(np.ceil(np.abs(b - a).max() / step)))
        u = np.linspace(0.0, 1.0, k + 1)[1:, None]
        out.append(a + u * (b - a))
    return np.vstack(out)


def plan_joint_move(name: str, robot: Robot, scene: CollisionScene | None, margin: float, q_a: np.ndarray,
                    q_b: np.ndarray, budget: float) -> JointPath:
    """The move from q_a to q_b: the straight line where it keeps the margin, else OMPL's path."""
    floor = margin - tolerances.JOINT_MOVE_SLACK
    line = densified(np.vstack([q_a, q_b]), tolerances.JOINT_MOVE_STEP)
    if scene is None:
        return JointPath(name, line, "straight", None)
    keeps = scene.keeps(line, floor)
    if keeps.all():
        return JointPath(name, line, "straight", float(scene.clearance(line).distance.min()))
    for end, q in (("start", q_a), ("end", q_b)):
        if not keeps[0 if end == "start" else -1]:
            d = float(scene.clearance(q[None]).distance[0])
            raise JointMoveError(f"joint move {name}: its {end} comes to {d:.4g} m of the obstacles, inside "
                                 f"environment.margin {margin:g} m", segment=name)
    blocked = float(scene.clearance(line).distance.min())
    log.info("joint move %s: the straight line comes to %.4g m; planning around the obstacles", name, blocked)
    for step in (tolerances.JOINT_MOVE_SEARCH_STEP, tolerances.JOINT_MOVE_STEP):
        waypoints, data = _ompl(robot, scene, floor, q_a, q_b, budget, name, step)
        Q = densified(waypoints, tolerances.JOINT_MOVE_STEP)
        ok = scene.keeps(Q, floor)
        if ok.all():
            break
        log.info("joint move %s: the path planned with motions checked every %g comes inside the margin at %d of %d "
                 "configurations; planning with motions checked every %g", name, step, int((~ok).sum()), len(Q),
                 tolerances.JOINT_MOVE_STEP)
    if not ok.all():  # OMPL checked its motions at this resolution; said rather than assumed
        raise JointMoveError(f"joint move {name}: the planned path comes inside the margin at "
                             f"{int((~ok).sum())} of {len(Q)} checked configurations", segment=name)
    data["straight_clearance"] = blocked
    return JointPath(name, Q, "planned", float(scene.clearance(Q).distance.min()), data)


def _ompl(robot: Robot, scene: CollisionScene, floor: float, q_a: np.ndarray, q_b: np.ndarray, budget: float,
          name: str, step: float) -> tuple[np.ndarray, dict[str, Any]]:
    """RRT-Connect from q_a to q_b, then OMPL's simplifier: the waypoints and the planner's
    numbers. Everything OMPL allocates is released before returning (its Python bindings
    report objects still alive at exit)."""
    try:
        from ompl import geometric as og
    except ImportError:
        raise JointMoveError(f"joint move {name} needs a path around the obstacles, and OMPL is not installed "
                             "(pip install ompl)", segment=name) from None
    setup, keep = _setup(robot, scene, floor, q_a, q_b, step)
    setup.setPlanner(og.RRTConnect(setup.getSpaceInformation()))
    solved = setup.solve(float(budget))
    exact = bool(solved) and setup.haveExactSolutionPath()
    data: dict[str, Any] = {"planner": "RRTConnect", "time": float(setup.getLastPlanComputationTime())}
    waypoints = np.zeros((0, robot.n))
    if exact:
        setup.simplifySolution(tolerances.JOINT_MOVE_SIMPLIFY)
        states = setup.getSolutionPath().getStates()
        waypoints = np.array([[s[j] for j in range(robot.n)] for s in states])
        data["states"] = len(waypoints)
        del states
    del setup, keep, solved
    gc.collect()
    if not exact:
        raise JointMoveError(f"joint move {name}: OMPL's RRT-Connect found no path around the obstacles in "
                             f"{budget:g} s (raise the segment's time_budget, or move the obstacles or the "
                             "segments it joins)", segment=name)
    waypoints[0], waypoints[-1] = q_a, q_b
    return waypoints, data


def _setup(robot: Robot, scene: CollisionScene, floor: float, q_a: np.ndarray, q_b: np.ndarray, step: float
           ) -> tuple[Any, list[Any]]:
    """OMPL's SimpleSetup of the move: the joint box (within the limits, at most half a turn
    beyond the move's ends), states checked with coal, motions `step` apart in batches
    (`CollisionScene.keeps`); and the objects it refers to, kept alive with it."""
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    ou.setLogLevel(ou.LogLevel.LOG_WARN)
    if not _SEEDED:  # OMPL's seed is set once per process (later calls continue its sequence)
        ou.RNG.setSeed(SEED)
        _SEEDED.append(True)
    n = robot.n
    lo = np.maximum(robot.bounds.lower, np.minimum(q_a, q_b) - np.pi)
    hi = np.minimum(robot.bounds.upper, np.maximum(q_a, q_b) + np.pi)
    space = ob.RealVectorStateSpace(n)
    bounds = ob.RealVectorBounds(n)
    for j in range(n):
        bounds.setLow(j, float(lo[j]))
        bounds.setHigh(j, float(hi[j]))
    space.setBounds(bounds)
    setup = og.SimpleSetup(space)

    def valid(state: Any) -> bool:  # one configuration: coal at once (the bounds pay off on batches)
        q = np.array([state[j] for j in range(n)])[None]
        return bool(scene.clearance(q, remembered=False).distance[0] >= floor)

    class Motions(ob.MotionValidator):  # type: ignore[misc, name-defined]
        """A motion's configurations `step` apart checked in one batch (its start is a valid state
        already)."""

        def checkMotion(self, s1: Any, s2: Any, *last: Any) -> bool:  # noqa: N802 - OMPL's name
            if last:  # the variant that reports the last valid state: not used by RRT-Connect
                return False
            a, b = (np.array([s[j] for j in range(n)]) for s in (s1, s2))
            Q = densified(np.vstack([a, b]), step)[1:]
            coarse = Q[COARSE - 1::COARSE]  # most motions tried are blocked: find out on a few first
            return bool(scene.keeps(coarse, floor).all() and scene.keeps(Q, floor).all())

    setup.setStateValidityChecker(valid)
    info = setup.getSpaceInformation()
    motions = Motions(info)
    info.setMotionValidator(motions)
    start, goal = space.allocState(), space.allocState()
    for j in range(n):
        start[j], goal[j] = float(q_a[j]), float(q_b[j])
    setup.setStartAndGoalStates(start, goal)
    return setup, [space, bounds, info, motions, start, goal, valid]
