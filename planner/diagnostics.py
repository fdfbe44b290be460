"""A plan's outcome as data: its status, its notes and its per-sample diagnostics.

`PlanResult` carries the joint path and everything a plan reports
(solver status, iterations, stage times, task errors, stationarity residuals,
sample classes, active limits, fallback samples). What happened on the way is a
list of `Note`s, each with a `NoteKind`, the samples it concerns and its
numbers; `str(note)` is the sentence the command line prints. Callers select
notes by kind and read their samples, never parse the sentences.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from planner import tolerances
from planner.errors import ClearanceError
from planner.model.collision import frame_clearance
from planner.solve.conditions import SampleClass, StationarityModel
from planner.solve.constraints import JointLimits
from planner.solve.continuation import ContinuationResult
from planner.solve.transcription import NLPSolution
from planner.task.problem import Problem


class PlanStatus(str, Enum):
    OPTIMAL = "optimal"  # every sample meets the top level's conditions
    FALLBACK = "fallback"  # some samples meet them in the least-squares sense

    def __str__(self) -> str:
        return self.value


class NoteKind(str, Enum):
    INITIAL_OPTIMAL = "initial_optimal"  # the start is the top criterion's global optimum at s_0
    GLOBAL_SEARCH = "global_search"  # the branch came from the dynamic-programming search
    BRANCH_SWITCH = "branch_switch"  # samples solved by the per-sample optimiser (fold or limit)
    STEP_WINDOWS = "step_windows"  # samples around joint steps above max_step, minimised directly
    WINDOW_RETRY = "window_retry"  # a window NLP failed and was solved again over wider windows
    LIMIT_HELD = "limit_held"  # a joint limit holds the optimum at these samples
    NLP_SKIPPED = "nlp_skipped"  # the NLP is square and the continuation meets every constraint
    NLP_FAILED = "nlp_failed"  # the NLP failed; the continuation was kept
    RESIDUAL_MISSED = "residual_missed"  # samples that missed the optimality condition
    FALLBACK = "fallback"  # the top level is met in the least-squares sense at these samples
    TASK_ERROR = "task_error"  # the worst task error exceeds the tolerance
    TIMING_RETRY = "timing_retry"  # the timed trajectory's verification asked for tighter limits
    TIMING_LIMITS = "timing_limits"  # the path's own time law exceeds a limit
    CYCLIC = "cyclic"  # samples re-solved so that a closed path's plan ends where it starts
    OBSTACLE_HELD = "obstacle_held"  # a clearance constraint holds the optimum at these samples
    OBSTACLE_DETOUR = "obstacle_detour"  # keeping clear raised the criterion much: a global search may do better
    REPEATED = "repeated"  # the plan of one run of a repeated path, run every cycle
    REFINED = "refined"  # planned again with more samples: the trajectory cut into the margin or left the region
    BRANCH_BLOCKED = "branch_blocked"  # the start's branch could not keep the margin: the global search's plan
    HELD_AT_LIMIT = "held_at_limit"  # the interpolated trajectory passed a joint limit: held at the limit there
    FEED_SLOWED = "feed_slowed"  # where the tool moves slower than timing.feed, and the limit that binds there
    DURATION = "duration"  # the time-optimal law slowed to timing.duration
    JERK_LIMITED = "jerk_limited"  # the time law is the jerk-limited one
    TOLERANCE_HELD = "tolerance_held"  # a bound of the tolerance region holds the optimum at these samples
    JOINT_MOVE = "joint_move"  # how a program's joint move was found: straight, or planned around the obstacles
    EXACT_CLEARANCE = "exact_clearance"  # the samples a clearance constraint holds, solved on the exact distance


NOTE_DATA: dict[NoteKind, dict[str, str]] = {
    # the data each kind of note carries (every key optional), with its meaning; SI units
    NoteKind.INITIAL_OPTIMAL: {"value": "the start's objective", "global_value": "the global optimum's objective",
                               "branches": "branches followed to the path's end",
                               "sums": "their criteria summed over the samples",
                               "ended": "how the global optimum's branch ended: fold | unreachable",
                               "ended_sample": "where it ended", "ended_time": "s",
                               "penetrated": "link|obstacle the global optimum comes too close to",
                               "global_clearance": "m, its clearance", "cost": "objective given up to keep clear",
                               "sampled": "configurations sampled on the self-motion manifold"},
    NoteKind.GLOBAL_SEARCH: {},
    NoteKind.BRANCH_SWITCH: {"count": "samples solved by the per-sample optimiser"},
    NoteKind.STEP_WINDOWS: {},
    NoteKind.WINDOW_RETRY: {"status": "the window NLP's Ipopt status"},
    NoteKind.LIMIT_HELD: {},
    NoteKind.NLP_SKIPPED: {},
    NoteKind.NLP_FAILED: {"status": "Ipopt's status", "nlp": "window | whole-path",
                          "budget": "s, the wall time it stopped at (an NLP that keeps the margin)"},
    NoteKind.RESIDUAL_MISSED: {"count": "samples"},
    NoteKind.FALLBACK: {"count": "samples"},
    NoteKind.TASK_ERROR: {"worst": "m | rad"},
    NoteKind.EXACT_CLEARANCE: {"polished": "samples on the exact constraint", "released": "samples it does not "
                               "hold (solved free)", "kept": "samples left on the cover's solution",
                               "slack_before": "m, the largest exact clearance over the margin at a held sample "
                               "before", "slack_after": "m, the same after"},
    NoteKind.TIMING_RETRY: {"over": "limit name -> peak use over the limit (ratio)"},
    NoteKind.TIMING_LIMITS: {"limit": "velocity | acceleration | torque", "ratio": "peak use over the limit"},
    NoteKind.CYCLIC: {"before": "cyclic error |q_N - q_0| before [rad | m]", "after": "after",
                      "joined": "[first, last] sample of the join", "closed": "whether it closed"},
    NoteKind.OBSTACLE_HELD: {"by": "obstacles or link pairs holding the optimum",
                             "how": "continuation | window | whole-path", "solved_again": "samples re-solved"},
    NoteKind.OBSTACLE_DETOUR: {"rise": "relative rise of the summed criterion over the obstacle-free plan",
                               "free": "the obstacle-free plan's summed criterion",
                               "local": "the local plan's summed criterion",
                               "global": "the global search's (null: it found no plan)",
                               "taken": "local | global", "reason": "why the global search found no plan"},
    NoteKind.REPEATED: {"runs": "times the first run is run"},
    NoteKind.REFINED: {"clearance": "m, the trajectory's smallest clearance with half the samples",
                       "excess": "m|rad, how far the joint path left the tolerance region between samples",
                       "chord": "m|rad, the exact rows' chordal error between samples",
                       "time": "s, where", "samples": "samples planned"},
    NoteKind.BRANCH_BLOCKED: {"clearance": "m, the local plan's smallest", "pair": "link|obstacle there",
                              "sample": "where", "taken": "local | global", "reason": "why the global search failed",
                              "evidence": "where it found every branch blocked (the failure is the search's own)"},
    NoteKind.HELD_AT_LIMIT: {"largest": "rad | m, the largest overshoot", "samples": "trajectory samples held",
                             "joints": "the joints held"},
    NoteKind.FEED_SLOWED: {"feed": "m/s", "held": "share of the duration at the feed",
                           "stretches": "[[start, end] s, limit that binds] where the tool is slower"},
    NoteKind.DURATION: {"optimal": "s, the time-optimal law's duration", "duration": "s, the target",
                        "stretch": "target / optimal"},
    NoteKind.JERK_LIMITED: {"optimal": "s, the time-optimal law's duration (no jerk limit)",
                            "duration": "s, the jerk-limited law's", "intervals": "time steps of its jerk profile"},
    NoteKind.TOLERANCE_HELD: {"by": "per bound (e.g. about_axis.max), the samples it holds"},
    NoteKind.JOINT_MOVE: {"segment": "the move's name", "how": "straight | planned",
                          "clearance": "m, the smallest along the move", "planner": "OMPL's planner",
                          "time": "s, OMPL's planning time", "states": "states after simplification",
                          "straight_clearance": "m, the straight line's smallest (it cut into the margin)"},
}


@dataclass(frozen=True)
class Note:
    """One thing worth telling about a plan: its kind, the samples it concerns, its numbers
    (`NOTE_DATA[kind]` names them) and the sentence for a person."""

    kind: NoteKind
    text: str
    samples: tuple[int, ...] = ()
    data: dict[str, Any] = field(default_factory=dict, compare=False)

    def __str__(self) -> str:
        return self.text

    def record(self) -> dict[str, Any]:
        """The note as plain data (JSON-ready: numbers, strings, lists; non-finite numbers None)."""
        return {"kind": self.kind.value, "samples": [int(k) for k in self.samples],
                "data": {k: _plain(v) for k, v in self.data.items()}, "text": self.text}


def _plain(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_plain(x) for x in (v.tolist() if isinstance(v, np.ndarray) else v)]
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v) if np.isfinite(v) else None
    return v if v is None or isinstance(v, str) else str(v)


def cyclic_error(problem: Problem, Q: np.ndarray) -> float | None:
    if not problem.samples.closed:
        return None
    d = Q[-1] - Q[0]
    per = problem.robot.periodic
    d[per] = (d[per] + np.pi) % (2 * np.pi) - np.pi
    return float(np.linalg.norm(d))


def sample_ranges(idx: Sequence[int]) -> str:
    """Sample numbers as ranges: "3-7, 12, 20-22" ("none" when empty)."""
    idx = list(idx)
    if not idx:
        return "none"
    out, start, prev = [], idx[0], idx[0]
    for i in [*idx[1:], None]:
        if i is not None and i == prev + 1:
            prev = i
            continue
        out.append(f"{start}-{prev}" if prev > start else f"{start}")
        if i is not None:
            start = prev = i
    return ", ".join(out)


@dataclass
class StageTimes:
    initial: float = 0.0
    continuation: float = 0.0
    build: float = 0.0
    solve: float = 0.0
    report: float = 0.0
    compared: float = 0.0  # planning the plan compared with and not taken (a costly detour's other search)

    @property
    def total(self) -> float:
        return self.initial + self.continuation + self.build + self.solve + self.report + self.compared

    def as_dict(self) -> dict[str, float]:
        return {"initial": self.initial, "continuation": self.continuation, "build": self.build,
                "solve": self.solve, "report": self.report, "compared": self.compared, "total": self.total}


@dataclass
class PlanResult:
    """A planned joint path with its diagnostics."""

    problem: Problem
    Q: np.ndarray  # N x n model coordinates
    status: PlanStatus
    solver_status: str
    iterations: int
    times: StageTimes
    task_error: np.ndarray  # N, max of position [m] and orientation [rad] error
    residual: np.ndarray  # N x r_left reporting residual Z^T dL/dtheta (top level)
    residual_rel: np.ndarray  # N, relative to |dL/dtheta|
    tracking_error: np.ndarray  # N x k, top-level h - h_d
    sample_class: list[SampleClass]
    fallback: list[int]
    switched: list[int]  # samples solved by the per-sample optimiser (branch switches)
    active_limits: np.ndarray  # N x n bool
    level_integrals: np.ndarray
    form: str
    method: str
    notes: list[Note] = field(default_factory=list)
    clearance: np.ndarray | None = None  # N, m: the smallest distance over the environment's pairs
    clearance_pair: list[str] | None = None  # N, "link|obstacle" or "link|link"
    held_by_obstacle: list[int] = field(default_factory=list)  # a clearance constraint holds the optimum
    held_by_tolerance: list[int] = field(default_factory=list)  # a tolerance bound holds the optimum

    @property
    def messages(self) -> list[str]:
        """The notes as the sentences the command line prints."""
        return [str(n) for n in self.notes]

    def notes_of(self, kind: NoteKind) -> list[Note]:
        return [n for n in self.notes if n.kind is kind]

    @property
    def theta(self) -> np.ndarray:
        return self.problem.robot.theta(self.Q)

    @property
    def worst_task_error(self) -> float:
        return float(self.task_error.max(initial=0.0))

    @property
    def worst_residual(self) -> float:
        """Largest relative stationarity residual where it must vanish: not on fallback
        samples, and not where a joint limit holds the optimum (stationarity is then with
        respect to the bound)."""
        ok = np.asarray(~self.active_limits.any(axis=1))
        ok[self.fallback] = False
        ok[self.held_by_obstacle] = False
        ok[self.held_by_tolerance] = False
        return float(self.residual_rel[ok].max(initial=0.0))

    @property
    def cyclic_error(self) -> float | None:
        """|q_N - q_0| [rad | m; Euclidean, model coordinates, unbounded revolute joints modulo a
        turn] of a closed path; None when the path is not closed."""
        return cyclic_error(self.problem, self.Q)

    @property
    def max_joint_step(self) -> float:
        return float(np.abs(np.diff(self.Q, axis=0)).max(initial=0.0))

    def integrated(self, name: str | None = None) -> float:
        """sum_k L(q_k) of the top level's first objective (or of criterion `name`)."""
        term = next((t for lv in self.problem.levels for t in lv.objectives + lv.directs
                     if name is None or t.bound.name == name), None)
        if term is None:
            raise KeyError(name)
        return float(term.bound.values(self.Q).sum())


@dataclass(frozen=True)
class Solved:
    """What the solve stages hand to `diagnose`."""

    Q: np.ndarray
    task_error: np.ndarray
    solution: NLPSolution
    integrals: np.ndarray
    continuation: ContinuationResult
    fallback: list[int]  # samples the solve stages already know to be fallback
    held_by_obstacle: list[int] = field(default_factory=list)  # stationary with respect to an obstacle
    held_by_tolerance: list[int] = field(default_factory=list)  # stationary with respect to a tolerance bound


def diagnose(problem: Problem, stationarity: StationarityModel | None, form_name: str, method: str,
             solved: Solved, times: StageTimes, notes: list[Note]) -> PlanResult:
    """The plan's per-sample diagnostics, its fallback samples and status."""
    Q = solved.Q
    if stationarity is not None:
        residual, rel = stationarity.residuals(Q, problem.params)
        classes = _classes(stationarity, Q, problem.params, solved.continuation)
    else:
        residual, rel = np.zeros((len(Q), 0)), np.zeros(len(Q))
        classes = ["none"] * len(Q)
    top = problem.levels[0]
    track = np.zeros((len(Q), len(top.directs)))
    for i, t in enumerate(top.directs):
        track[:, i] = t.bound.values(Q) - t.bound.target
    active = JointLimits(problem.robot.bounds).sides(Q) != 0  # the samples the joint limits hold
    fallback = set(solved.fallback)
    if top.directs:
        tol = tolerances.TRACKING_RTOL * np.maximum(1.0, np.abs(top.h_target))
        fallback |= set(np.flatnonzero((np.abs(track) > tol).any(axis=1)).tolist())
    if method == "stationarity":
        miss = (rel > tolerances.RESIDUAL) & ~active.any(axis=1)
        miss[sorted(fallback)] = False
        miss[solved.held_by_obstacle] = False
        miss[solved.held_by_tolerance] = False
        bad = np.flatnonzero(miss).tolist()
        if bad:
            fallback |= set(bad)
            notes.append(Note(NoteKind.RESIDUAL_MISSED, f"{len(bad)} sample(s) missed the optimality condition; "
                              "listed as fallback", tuple(bad), {"count": len(bad)}))
    fallback_list = sorted(fallback)
    if fallback_list:
        notes.append(Note(NoteKind.FALLBACK, f"the top-priority kinematic function could not be met exactly on "
                          f"{len(fallback_list)} sample(s) ({sample_ranges(fallback_list)}); met in the "
                          "least-squares sense there", tuple(fallback_list), {"count": len(fallback_list)}))
    worst = float(solved.task_error.max(initial=0.0))
    if worst > tolerances.TASK:
        notes.append(Note(NoteKind.TASK_ERROR, f"worst task error {worst:.3g} exceeds {tolerances.TASK:g}",
                          (int(np.argmax(solved.task_error)),), {"worst": worst}))
    sol = solved.solution
    return PlanResult(
        problem=problem, Q=Q, status=PlanStatus.FALLBACK if fallback_list else PlanStatus.OPTIMAL,
        solver_status=sol.status, iterations=sol.iterations, times=times, task_error=solved.task_error,
        residual=residual, residual_rel=rel, tracking_error=track, sample_class=classes, fallback=fallback_list,
        switched=list(solved.continuation.optimiser_samples), active_limits=active,
        level_integrals=np.asarray(solved.integrals), form=form_name, method=method, notes=notes,
        held_by_obstacle=list(solved.held_by_obstacle), held_by_tolerance=list(solved.held_by_tolerance))


def _classes(sm: StationarityModel, Q: np.ndarray, P: np.ndarray, cont: ContinuationResult) -> list[SampleClass]:
    """Sample classes: those the continuation's sweeps found at samples the NLP left
    unchanged, the others classified here."""
    same = np.all(Q == cont.Q, axis=1)
    classes: list[SampleClass | None] = [cont.classes.get(k) if same[k] else None for k in range(len(Q))]
    todo = [k for k, c in enumerate(classes) if c is None]
    if todo:
        for k, c in zip(todo, sm.classify(Q[todo], P[todo]), strict=True):
            classes[k] = c
    return [c for c in classes if c is not None]


def repeated(one: PlanResult, problem: Problem, k: int) -> PlanResult:
    """The plan `one` of a closed path's first run, run k times over `problem` (the whole path):
    every cycle returns to the same joints (its last sample is the next cycle's first)."""
    N1 = len(one.Q)
    idx = np.concatenate([np.arange(N1)] + [np.arange(1, N1)] * (k - 1))

    def shifted(samples: Sequence[int]) -> list[int]:
        return sorted({j + c * (N1 - 1) for c in range(k) for j in samples})

    run = one.Q.copy()
    run[-1] = run[0]  # within the cyclic tolerance already: every cycle starts from the same joints
    Q = run[idx]
    notes = [*one.notes, Note(NoteKind.REPEATED, f"the plan of one run ({N1} samples, cyclic error "
                              f"{one.cyclic_error:.3g}) runs {k} times", (), {"runs": k})]
    return dataclasses.replace(
        one, problem=problem, Q=Q, task_error=one.task_error[idx], residual=one.residual[idx],
        residual_rel=one.residual_rel[idx], tracking_error=one.tracking_error[idx],
        sample_class=[one.sample_class[i] for i in idx], fallback=shifted(one.fallback),
        switched=shifted(one.switched), active_limits=one.active_limits[idx],
        level_integrals=np.asarray(one.level_integrals) * k, notes=notes)


def check_start_clearance(problem: Problem) -> None:
    """A given start that penetrates an obstacle or the robot itself ends planning (exit 1)."""
    pr = problem
    if pr.scene is None or pr.q_start is None:
        return
    c = pr.scene.clearance(pr.q_start[None])
    if c.distance[0] < 0:
        link, other = c.pair[0].split("|")
        raise ClearanceError(f"the initial configuration penetrates {other} with {link} "
                             f"(distance {c.distance[0]:.3g} m)", pair=c.pair[0], distance=float(c.distance[0]),
                             sample=0, time=float(pr.samples.t[0]))

def checked_clearance(result: PlanResult) -> PlanResult:
    """The plan's clearance along the path, measured on the collision geometry; a plan that
    comes closer than the margin is not returned. Avoidance (step `obstacles` of `planner.planning`) plans on
    a cover of the links; this check, on the collision geometry itself, keeps any unsafe plan
    from leaving redplan."""
    pr = result.problem
    if pr.scene is None:
        return result
    c = pr.scene.clearance(result.Q)
    result = dataclasses.replace(result, clearance=c.distance, clearance_pair=c.pair)
    bad = np.flatnonzero(c.distance < pr.margin - tolerances.TASK)
    if bad.size:
        k = int(bad[np.argmin(c.distance[bad])])
        link, other = c.pair[k].split("|")
        why = ("no collision-free continuous branch was found near the plan (avoidance keeps a cover of the links "
               "clear: exact capsules for the planar arms, spheres around a URDF robot's collision meshes, larger "
               "than the links, so a gap narrower than the cover is refused)")
        tip = frame_clearance(pr.scene, result.Q[bad], other) if pr.robot.source is None else None
        if tip is not None and tip < pr.scene.link_radius + pr.margin:
            why = (f"the path itself passes {tip:.3g} m from {other}, closer than robot.link_radius plus the margin "
                   f"({pr.scene.link_radius + pr.margin:g} m): no configuration keeps the margin there")
        stopped = [n.text for n in result.notes if n.kind is NoteKind.NLP_FAILED and "budget" in n.data]
        why += "".join(f"; {text}" for text in stopped[:1])
        searched = [n.data["evidence"] for n in result.notes
                    if n.kind is NoteKind.BRANCH_BLOCKED and "evidence" in n.data]
        why += "".join(f"; {text}" for text in searched[:1])
        raise ClearanceError(
            f"the plan brings {link} within {c.distance[k]:.3g} m of {other}, closer than environment.margin "
            f"({pr.margin:g} m), at {bad.size} sample(s) ({sample_ranges(bad.tolist())}); {why}",
            pair=c.pair[k], distance=float(c.distance[k]), sample=k, time=float(pr.samples.t[k]))
    return result
