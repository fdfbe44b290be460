"""A program's plan: its runs planned, its joint moves found, and the table of its segments.

Every run is planned as one path (`planner.planning.plan`), so its segments join with equal
joints and its redundancy resolution is continuous across them; a run after a joint move with
`to: optimal` starts at its own optimal start (the start search over the whole run: chosen for
the run's segments together, not for its first alone). The joint moves then connect where each
part ends to where the next begins (`planner.planning.joint_move`).

The program's path samples are the runs' samples one after the other; the table gives every
segment (generated approaches and retreats too) its first and last path sample there
(-1 for a joint move, which has none).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from planner import tolerances
from planner.diagnostics import Note, NoteKind, PlanResult, PlanStatus
from planner.errors import JointMoveError
from planner.planning.joint_move import JointPath, plan_joint_move
from planner.task.program import JointMove, Program, Run


@dataclass(frozen=True)
class Row:
    """One segment of the plan: its name, kind (path | approach | retreat | joint), its position
    in the task file's program, and its first and last path sample (-1: a joint move)."""

    name: str
    kind: str
    index: int
    path_first: int
    path_last: int


@dataclass
class ProgramPlan:
    """The planned program: the runs' plans (in order), its joint moves, its table and its notes."""

    program: Program
    runs: list[Run]
    results: list[PlanResult]
    moves: list[JointPath]
    rows: list[Row]
    notes: list[Note] = field(default_factory=list)

    @property
    def status(self) -> PlanStatus:
        """Fallback where any run's plan is, else optimal."""
        fallback = any(r.status == PlanStatus.FALLBACK for r in self.results)
        return PlanStatus.FALLBACK if fallback else PlanStatus.OPTIMAL

    @property
    def offsets(self) -> list[int]:
        """Each run's first sample among the program's path samples."""
        return run_offsets(self.runs)


def run_offsets(runs: list[Run]) -> list[int]:
    """Each run's first sample among the program's path samples (the runs' samples one after the other)."""
    return [int(x) for x in np.cumsum([0] + [r.problem.samples.N for r in runs[:-1]])]


def plan_moves(program: Program, runs: list[Run], results: list[PlanResult]
               ) -> tuple[list[JointPath], list[PlanResult]]:
    """Every joint move, from where the part before it ends to where the part after it begins,
    and the runs' plans as the moves took them: a run at its optimal start after a move is
    taken on the joints' turns nearest the move's start where a move there is found
    (`on_nearest_turns`), else as planned."""
    moves: list[JointPath] = []
    first = runs[0].problem
    results = list(results)
    q_end = program.q_initial
    k = 0  # runs passed
    for part in program.parts:
        if isinstance(part, Run):
            q_end = results[k].Q[-1]
            k += 1
            continue
        assert q_end is not None  # a program starts from initial.angles before a joint move
        if part.to is not None:
            moves.append(plan_joint_move(part.name, first.robot, first.scene, first.margin, q_end, part.to,
                                         part.time_budget))
            q_end = part.to
            continue
        near = on_nearest_turns(results[k], q_end)
        candidates = [near, results[k]] if near is not results[k] else [results[k]]
        for i, candidate in enumerate(candidates):
            try:
                moves.append(plan_joint_move(part.name, first.robot, first.scene, first.margin, q_end,
                                             candidate.Q[0], part.time_budget))
            except JointMoveError:
                if i + 1 == len(candidates):
                    raise
                continue
            results[k] = candidate
            break
        q_end = results[k].Q[0]
    return moves, results


def table(program: Program, runs: list[Run]) -> list[Row]:
    """The program's rows in order: every run's pieces, every joint move."""
    rows: list[Row] = []
    placed = iter(zip(runs, run_offsets(runs), strict=True))
    for part in program.parts:
        if isinstance(part, JointMove):
            rows.append(Row(part.name, "joint", part.index, -1, -1))
            continue
        run, offset = next(placed)
        rows += [Row(p.name, p.kind, p.index, offset + p.first, offset + p.last) for p in run.pieces]
    return rows


def move_notes(moves: list[JointPath]) -> list[Note]:
    out = []
    for m in moves:
        said = ("straight in joint space" if m.how == "straight" else
                f"around the obstacles (RRT-Connect, {m.data.get('states', 0)} states after simplification; the "
                f"straight line came to {m.data.get('straight_clearance', float('nan')):.4g} m)")
        clear = "" if m.clearance is None else f", clearance {m.clearance:.4g} m"
        out.append(Note(NoteKind.JOINT_MOVE, f"joint move {m.name}: {said}{clear}", (),
                        {"segment": m.name, "how": m.how, "clearance": m.clearance, **m.data}))
    return out


def on_nearest_turns(result: PlanResult, near: np.ndarray) -> PlanResult:
    """The plan moved by whole turns, joint by joint, to start nearest `near` (where a joint move
    to it begins): for revolute joints whose limits leave room for it along the whole plan and
    which no limit holds, and only where every criterion's values stay the same (a criterion of
    the joint angles themselves, such as joint_limits, keeps the plan as it is)."""
    pr, Q = result.problem, result.Q
    robot = pr.robot
    shift = np.zeros(robot.n)
    for j in robot.joints:
        i = j.idx_v
        turns = np.round((near[i] - Q[0, i]) / (2 * np.pi))
        moved = Q[:, i] + 2 * np.pi * turns
        if j.kind == "prismatic" or turns == 0 or result.active_limits[:, i].any():
            continue
        if np.all(moved >= robot.lower[i]) and np.all(moved <= robot.upper[i]):
            shift[i] = 2 * np.pi * turns
    if not shift.any():
        return result
    moved_Q = Q + shift
    same = all(np.allclose(t.bound.values(moved_Q), t.bound.values(Q), rtol=tolerances.SAME_OPTIMUM_RTOL,
                           atol=tolerances.TINY) for t in pr.terms)
    return dataclasses.replace(result, Q=moved_Q) if same else result


def shifted(note: Note, offset: int) -> Note:
    """The note with its samples counted among the program's path samples."""
    return dataclasses.replace(note, samples=tuple(int(s) + offset for s in note.samples))
