"""The obstacle pass's NLP strategies: the window NLP and the whole-path NLP with the
clearance constraint at every free sample and step midpoint.

- one level, stationarity, where a stretch cannot be followed (`follow`): its
  samples, with their neighbours, in the window NLP; a URDF robot's cover rows then
  calibrated against its links (`calibrated`);
- priorities or direct minimisation: the whole-path NLP, level by level, the
  samples near the too-close ones giving their top-level optimality rows up under
  the stationarity method (fallback: the top criterion minimised there).
"""

from __future__ import annotations

import logging
import time

import numpy as np

from planner import tolerances
from planner.diagnostics import Note, NoteKind, sample_ranges
from planner.errors import PlanningError
from planner.planning.avoidance import holding
from planner.planning.clear_start import clear_start
from planner.planning.obstacle_pass import Avoided, ObstaclePass
from planner.planning.solve import solve_levels
from planner.planning.state import Branch
from planner.solve.constraints import Clearance
from planner.solve.transcription import CLEARANCE_NLP_BUDGET, OVER_BUDGET, NLPSolution, WindowNLP
from planner.task.problem import Problem

log = logging.getLogger(__name__)

CALIBRATION_ROUNDS = 1  # window solves again with the cover rows relaxed towards the exact margin
CALIBRATION_GAIN = 0.7  # share of the cover's excess over the exact clearance given up per round
FLOOR_ROUNDS = 4  # window solves from the collision-free branch with the floors raised where the links came close


def _stopped(ob: ObstaclePass, solved: NLPSolution, which: str) -> bool:
    """Whether Ipopt stopped `solved` at `CLEARANCE_NLP_BUDGET` (recorded in `ob.stopped`)."""
    if solved.status != OVER_BUDGET:
        return False
    log.info("the %s NLP that keeps the margin stopped at its %g s budget", which, CLEARANCE_NLP_BUDGET)
    ob.stopped.append(which)
    return True


def window(ob: ObstaclePass) -> Avoided | None:
    """The free and too-close samples (GROW neighbours; an optimal start may move, a given one
    is held) solved again in the window NLP with the clearance constraint; None where it fails
    (the verification that follows reports the obstacle)."""
    planner, branch = ob.planner, ob.branch
    pr = planner.problem
    scene = pr.scene
    assert scene is not None
    free = set(branch.free.tolist()) | ob.around(0 if pr.q_start is None else 1)
    idx = np.array(sorted(free), dtype=int)
    t0 = time.perf_counter()
    try:
        start = clear_start(planner, ob.nlp.Q, idx, ob.close) if pr.r == 1 and pr.robot.source is None else \
            _branch_start(ob, idx)
    except PlanningError as exc:
        log.debug("no collision-free start near the plan: %s", exc)
        return None
    nlp = planner.window_nlp(len(idx), ob.settings.verbose, Clearance(ob.function), ob.rows)
    floor = _start_floor(ob, start, idx)
    held = nlp.solve(start, idx, branch.cont.sides, floor)
    for _ in range(FLOOR_ROUNDS):  # from the branch: raise the floors where the links come too close
        if floor is None or not held.success:
            break
        deficit = pr.margin - scene.clearance(held.Q[idx]).distance
        if deficit.max() <= 0:
            break
        floor = np.minimum(0.0, np.where(deficit > 0, floor + deficit + tolerances.ROW_RELAX_SPARE, floor))
        held = nlp.solve(start, idx, branch.cont.sides, floor)
    if _stopped(ob, held, "window"):
        ob.times.solve += time.perf_counter() - t0
        return None
    if not held.success or planner.task_error(held.Q).max() > tolerances.TASK:
        ob.times.solve += time.perf_counter() - t0
        log.debug("the window NLP with clearance constraints over %d samples: %s", len(idx), held.status)
        return None
    if floor is not None and scene.clearance(held.Q[idx]).distance.min() < pr.margin:
        log.debug("the window NLP from the collision-free branch came closer than the margin")
        ob.times.solve += time.perf_counter() - t0
        return None
    floor = np.zeros(len(idx)) if floor is None else floor
    if ob.rows is not None:
        held, floor = calibrated(ob, nlp, held, idx, floor)
    ob.times.solve += time.perf_counter() - t0
    full_floor = np.zeros(len(held.Q))
    full_floor[idx] = floor
    active = Clearance(ob.function, full_floor).active(held.Q, idx)
    new = branch.holding(active)
    again = sample_ranges(idx.tolist())
    names = holding(planner, scene.clearance(held.Q).pair, active)
    text = (f"{', '.join(names)} holds the optimum at samples {sample_ranges(new.held_by_obstacle)} (clearance "
            f"constraints active; samples {again} solved again)" if new.held_by_obstacle else
            f"samples {again} solved again to clear the obstacles; no clearance constraint is active there")
    note = Note(NoteKind.OBSTACLE_HELD, text, tuple(new.held_by_obstacle),
                {"by": names, "how": "window", "solved_again": idx.tolist()})
    return Avoided(planner.with_integrals(held), new, note)


def calibrated(ob: ObstaclePass, nlp: WindowNLP, held: NLPSolution, idx: np.ndarray,
               floor: np.ndarray | None = None) -> tuple[NLPSolution, np.ndarray]:
    """A URDF robot's cover is larger than its links (by up to centimetres where a link is
    bulky), so a plan held by cover rows keeps more than the margin on the links themselves.
    The window is solved again with every free sample's cover row allowed below 0 by
    CALIBRATION_GAIN of that excess there, gamma_k = (d_exact(q_k) - margin) - s(q_k), s the
    cover rows' smooth minimum, measured at the last solution (CALIBRATION_ROUNDS times). A
    round is kept only where every free sample still keeps the exact margin, the task is met
    and the top level's summed objective over the window is lower. The solution and its
    free samples' floors."""
    planner = ob.planner
    pr, form = planner.problem, planner.formulation
    scene = pr.scene
    assert scene is not None
    floor = np.zeros(len(idx)) if floor is None else floor
    cost = float(np.sum(form.top_costs(held.Q[idx], pr.params[idx])))
    for _ in range(CALIBRATION_ROUNDS):
        exact = scene.clearance(held.Q[idx]).distance - pr.margin
        cover = np.asarray(ob.function.map(len(idx))(held.Q[idx].T)).ravel()
        trial_floor = np.minimum(floor, -CALIBRATION_GAIN * np.maximum(exact - cover, 0.0))
        if trial_floor.min() > -tolerances.CALIBRATION_WORTH:
            break
        trial = nlp.solve(held.Q, idx, ob.branch.cont.sides, trial_floor)
        if not trial.success or planner.task_error(trial.Q).max() > tolerances.TASK:
            break
        trial_cost = float(np.sum(form.top_costs(trial.Q[idx], pr.params[idx])))
        if scene.clearance(trial.Q[idx]).distance.min() < pr.margin or trial_cost >= cost:
            break
        held, floor, cost = trial, trial_floor, trial_cost
    return held, floor


def whole_path(ob: ObstaclePass) -> Avoided | None:
    """Priorities or direct minimisation: the whole-path NLP solved again, level by level, with
    the clearance >= 0 at every sample and step midpoint. With the stationarity method the
    samples near the too-close ones (GROW on both sides) give their top-level optimality rows
    up (fallback), the top criterion minimised there under the clearance constraint."""
    planner, branch = ob.planner, ob.branch
    pr = planner.problem
    scene = pr.scene
    assert scene is not None
    N = len(ob.nlp.Q)
    around = ob.around(1)
    # a sample a tolerance bound holds is stationary with respect to it, not on the exact rows' conditions
    free = set(branch.free.tolist()) | set(branch.held_by_tolerance) | (
        around if pr.options.method == "stationarity" else set())
    start = _branch_start(ob, np.arange(N))
    if pr.r == 1 and pr.robot.source is None:
        try:
            start = clear_start(planner, ob.nlp.Q, np.array(sorted(around), dtype=int), ob.close)
        except PlanningError as exc:
            log.debug("no collision-free start near the plan: %s", exc)
            return None
    t0 = time.perf_counter()
    nlp = planner.whole_path_nlp(N, pr.options.method, ob.settings.verbose, Clearance(ob.function), ob.rows)
    ob.times.build += time.perf_counter() - t0
    t0 = time.perf_counter()
    lam = ob.nlp.Lam if nlp.n_lam and ob.nlp.Lam.shape[1] and start is ob.nlp.Q else None
    out = solve_levels(planner, nlp, nlp.pack(start, lam), branch, None, np.array(sorted(free), dtype=int))
    _stopped(ob, out, "whole-path")
    ob.times.solve += time.perf_counter() - t0
    if not out.success or planner.task_error(out.Q).max() > tolerances.TASK:
        log.debug("the whole-path NLP with clearance constraints: %s", out.status)
        return None
    active = Clearance(ob.function).active(out.Q, np.arange(N))
    new = branch.holding(active)
    names = holding(planner, scene.clearance(out.Q).pair, active)
    text = (f"{', '.join(names)} holds the optimum at samples "
            f"{sample_ranges(new.held_by_obstacle)} (clearance constraints active in the whole-path NLP)"
            if new.held_by_obstacle else "the whole-path NLP solved again with clearance constraints; "
            "none is active")
    return Avoided(out, new, Note(NoteKind.OBSTACLE_HELD, text, tuple(new.held_by_obstacle),
                                  {"by": names, "how": "whole-path"}))


def branch_start_applies(branch: Branch, nlp: NLPSolution, pr: Problem, close: np.ndarray) -> bool:
    """The global search's branch keeps the margin at every sample where the plan, solved from
    it without the obstacles, does not: the NLPs with clearance start on that branch."""
    scene = pr.scene
    assert scene is not None
    return (pr.options.search == "global" and branch.cont.Q is not nlp.Q
            and bool(scene.keeps(branch.cont.Q[close], pr.margin).all()))


def _branch_start(ob: ObstaclePass, idx: np.ndarray) -> np.ndarray:
    """The plan, its samples idx taken from the global search's collision-free branch where
    `branch_start_applies`: the NLP starts clear of the obstacles."""
    if not branch_start_applies(ob.branch, ob.nlp, ob.planner.problem, ob.close):
        return ob.nlp.Q
    out = ob.nlp.Q.copy()
    out[idx] = ob.branch.cont.Q[idx]
    return out


def _start_floor(ob: ObstaclePass, start: np.ndarray, idx: np.ndarray) -> np.ndarray | None:
    """A URDF robot's window started on the collision-free branch (`_branch_start`): its cover,
    larger than the links, may break the rows where the links keep the margin. Each free
    sample's row may go as low as it is at the start there (less `tolerances.ROW_RELAX_SPARE`),
    so that the start is feasible; the exact clearance decides afterwards. None elsewhere."""
    if ob.rows is None or start is ob.nlp.Q:
        return None
    cover = np.asarray(ob.function.map(len(idx))(start[idx].T)).ravel()
    return np.minimum(0.0, cover - tolerances.ROW_RELAX_SPARE) * (cover < 0)
