"""Collisions no configuration can avoid: links fixed to a task frame whose pose the path
prescribes.

Where the path prescribes the task frame's full pose (x, y, z and `orientation: full`), every
link on the task frame's own body (the tool, the hand, locked fingers: geometry whose parent
joint is the frame's) has its pose fixed by the path alone, oMg = oMf_d(s) fMj gMj^-1 in
Pinocchio's placements. If such a link comes closer to an obstacle than the margin at some
sample, no joint motion can help: planning ends at once (exit 1) with the samples, the pair
and the distance, instead of searching branches and solving windows for minutes.
"""

from __future__ import annotations

import weakref
from typing import Any

import numpy as np
import pinocchio as pin

from planner import tolerances
from planner.errors import ClearanceError
from planner.task.problem import Problem

_CLEAR: weakref.WeakSet[Problem] = weakref.WeakSet()  # problems whose fixed links keep the margin


def check_fixed_links(problem: Problem) -> None:
    """ClearanceError where a link fixed to the prescribed task frame breaks the margin (the
    answer depends on the problem alone: a problem found clear is not measured again)."""
    if problem in _CLEAR:
        return
    _check(problem)
    _CLEAR.add(problem)


def _check(problem: Problem) -> None:
    pr = problem
    spec = pr.taskspace.spec
    if pr.scene is None or spec.orientation != "full" or tuple(spec.positions) != ("x", "y", "z") \
            or pr.samples.rotations is None:
        return
    import coal

    scene, robot = pr.scene, pr.robot
    frame = robot.model.frames[robot.frame_id()]
    links = [i for i in range(scene.link_count) if scene.geom.geometryObjects[i].parentJoint == frame.parentJoint]
    obstacles = range(scene.link_count, len(scene.geom.geometryObjects))
    if not links or not len(obstacles):
        return
    jMf_inv = frame.placement.inverse()
    worst = (np.inf, -1, "")
    hits: list[int] = []
    for k, (p, R) in enumerate(zip(pr.samples.positions, pr.samples.rotations, strict=True)):
        oMj = pin.SE3(R, p) * jMf_inv
        d, pair = _closest(coal, scene, oMj, links, obstacles)
        if d < pr.margin - tolerances.TASK:
            hits.append(k)
        if d < worst[0]:
            worst = (d, k, pair)
    if hits:
        d, k, pair = worst
        link, other = pair.split("|")
        raise ClearanceError(
            f"the path itself brings {link} within {d:.3g} m of {other}, closer than environment.margin "
            f"({pr.margin:g} m), at {len(hits)} sample(s) ({hits[0]}-{hits[-1]}): {link} is fixed to the task frame, "
            "whose whole pose the path prescribes, so no configuration keeps the margin; move the path or the "
            "obstacle, or free the orientation (path.orientation: axis)", pair=pair, distance=float(d), sample=k,
            time=float(pr.samples.t[k]))


def _closest(coal: Any, scene: Any, oMj: pin.SE3, links: list[int], obstacles: range) -> tuple[float, str]:
    """The smallest distance between the fixed links (placed from their joint's pose oMj) and the
    obstacles, and the pair."""
    geom = scene.geom
    best, pair = np.inf, ""
    for i in links:
        gi = geom.geometryObjects[i]
        Mi = oMj * gi.placement
        for j in obstacles:
            gj = geom.geometryObjects[j]
            req, res = coal.DistanceRequest(), coal.DistanceResult()
            d = coal.distance(gi.geometry, coal.Transform3s(Mi.rotation, Mi.translation),
                              gj.geometry, coal.Transform3s(gj.placement.rotation, gj.placement.translation),
                              req, res)
            if d < best:
                best, pair = float(d), f"{scene.names[i]}|{scene.names[j]}"
    return best, pair
