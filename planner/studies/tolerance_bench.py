"""`redplan bench --tolerance`: tolerant plans against exact ones and against sampling the region.

Per task (the UR5 seam turning about its torch axis, the Panda spray line inside a cone;
`SAMPLES` path samples):
- redplan with the tolerance, and the exact twin (`planner.studies.tolerance_study`): the
  whole plan in process, the start searched afresh, median of the repeats; the top
  objective summed over the samples, in the task's scales as loaded;
- the sampling reference, the way Descartes and RoboDK's tool-axis steps treat a tolerance:
  the region sampled on a grid (the twist on `2^level + 1` values; the cone on `level + 1`
  tilts times `4 * 2^level` azimuths); at every path sample and every grid value the tolerated
  components are fixed there and the objective is minimised over what redundancy is left
  (SLSQP on Pinocchio's kinematics, the objective and its gradient compiled from the task),
  warm-started from the previous sample's best, and the best grid value kept. The grid is
  refined until the summed objective is within `EQUAL` of redplan's or the level reaches
  `LEVELS`; its time at that grid is what redplan is compared against.
"""

from __future__ import annotations

import copy
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin
import yaml
from scipy.optimize import minimize

from planner.errors import InputError
from planner.numerics.codegen import numpy_function
from planner.planning import plan
from planner.planning.planner import planner_for
from planner.studies.endtoend import alternating
from planner.studies.tolerance_study import NEAR_EXACT_TWIST, exact_against_tolerant
from planner.task.load import load_problem
from planner.task.problem import Problem
from planner.task.schema import TaskFile

ROOT = Path(__file__).resolve().parents[2]
TASKS = (("UR5 seam, about_axis +-30 deg", ROOT / "problems" / "tolerance" / "ur5_seam_about_axis.yaml"),
         ("Panda spray line, cone 15 deg", ROOT / "problems" / "tolerance" / "panda_spray_cone.yaml"))
SAMPLES = 100
EQUAL = 1e-3  # relative: the sampling reference's summed objective this close to redplan's counts as equal
LEVELS = 3  # the finest grid level tried
WHOLE_REPEATS = 3  # rounds of the whole commands


class SampledRegion:
    """The sampling reference for one problem (module docstring)."""

    def __init__(self, problem: Problem) -> None:
        self.pr = problem
        form = planner_for(problem).formulation
        cost = form.top_cost(form.q, form.p)
        self.cost = numpy_function(ca.Function("cost", [form.q, form.p], [cost, ca.gradient(cost, form.q)]))
        self.model, self.data = problem.robot.model, problem.robot.model.createData()
        self.fid = problem.robot.frame_id(problem.taskspace.frame)
        self.axis = "xyz".index(problem.taskspace.spec.axis)
        self.rows = ["xyz".index(c) for c in problem.taskspace.spec.positions]

    def offsets(self, level: int) -> list[np.ndarray]:
        """The grid's rotations O of the target about its own axes (R_target = R_d O)."""
        reg = self.pr.taskspace.spec.tolerance
        assert reg is not None
        a = np.eye(3)[self.axis]
        if reg.twist_tolerated and reg.about_axis is not None:
            return [pin.exp3(a * t) for t in np.linspace(*reg.about_axis, 2**level + 1)]
        u = np.eye(3)[(self.axis + 1) % 3]
        out = [np.eye(3)]
        for alpha in np.linspace(0, float(reg.cone or 0.0), level + 2)[1:]:
            for phi in np.linspace(0, 2 * np.pi, 4 * 2**level, endpoint=False):
                out.append(pin.exp3(pin.exp3(a * phi) @ u * alpha))
        return out

    def _rows(self, q: np.ndarray, k: int, O: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The task at sample k with its target turned by O, and its Jacobian: positions, then the
        full rotation (3 rows) or, with orientation: axis, the axis's two components across its
        target direction."""
        pq = self.pr.robot.pin_q(q)
        pin.computeJointJacobians(self.model, self.data, pq)
        pin.updateFramePlacements(self.model, self.data)
        M = self.data.oMf[self.fid]
        J = pin.getFrameJacobian(self.model, self.data, self.fid, pin.LOCAL_WORLD_ALIGNED) @ self.pr.robot.S
        s = self.pr.samples
        e, Je = [M.translation[self.rows] - s.positions[k]], [J[self.rows]]
        if s.rotations is not None:
            Rt = s.rotations[k] @ O
            e.append(pin.log3(M.rotation @ Rt.T))
            Je.append(J[3:])
        else:
            assert s.directions is not None  # orientation: axis
            d = O @ (s.directions[k] / np.linalg.norm(s.directions[k]))
            ra = M.rotation[:, self.axis]
            b1 = np.cross(d, np.eye(3)[int(np.argmin(np.abs(d)))])
            b1 /= np.linalg.norm(b1)
            b2 = np.cross(d, b1)
            e.append(np.array([b1 @ ra, b2 @ ra]))
            Je.append(np.vstack([np.cross(ra, b) for b in (b1, b2)]) @ J[3:])
        return np.concatenate(e), np.vstack(Je)

    def at(self, k: int, q0: np.ndarray, offsets: list[np.ndarray]) -> tuple[float, np.ndarray]:
        """The best of the grid at sample k: (objective, q)."""
        p = self.pr.params[k]
        lo, hi = self.pr.robot.bounds.lower, self.pr.robot.bounds.upper
        bounds = [(a if np.isfinite(a) else None, b if np.isfinite(b) else None) for a, b in zip(lo, hi, strict=True)]
        best = (np.inf, q0)
        for O in offsets:
            cons = {"type": "eq", "fun": lambda x, O=O: self._rows(x, k, O)[0],
                    "jac": lambda x, O=O: self._rows(x, k, O)[1]}
            res = minimize(lambda x: tuple(np.ravel(v) if i else float(v[0, 0])
                                           for i, v in enumerate(self.cost(x, p))), q0, jac=True,
                           constraints=[cons], bounds=bounds, method="SLSQP",
                           options={"ftol": 1e-12, "maxiter": 200})
            if np.abs(self._rows(res.x, k, O)[0]).max() < 1e-8 and res.fun < best[0]:
                best = (float(res.fun), res.x)
        return best

    def path(self, q0: np.ndarray, level: int) -> tuple[float, float]:
        """(summed objective, seconds) of the whole path at grid `level`."""
        offsets = self.offsets(level)
        t0 = time.perf_counter()
        total, q = 0.0, q0
        for k in range(self.pr.samples.N):
            value, q = self.at(k, q, offsets)
            total += value
        return total, time.perf_counter() - t0


def run_tolerance_bench(repeats: int = 3, progress: Callable[[str], None] | None = None) -> list[dict[str, Any]]:
    rows = []
    for name, path in TASKS:
        if progress:
            progress(f"tolerance: {name}")
        pairs = [exact_against_tolerant(path, samples=SAMPLES) for _ in range(repeats)]
        ours = pairs[0]
        t_tol = statistics.median(p.tolerant_seconds for p in pairs)
        t_exact = statistics.median(p.exact_seconds for p in pairs)
        problem = load_problem(path, samples=SAMPLES)
        start = plan(problem).Q[0]  # the sampling reference starts where redplan does
        t_given = _from_start(path, start, repeats)
        whole = whole_commands(path)
        ref = SampledRegion(problem)
        for level in range(1, LEVELS + 1):
            if progress:
                progress(f"tolerance: {name}: sampling, level {level}")
            value, seconds = ref.path(start, level)
            if value <= ours.tolerant + EQUAL * abs(ours.tolerant):
                break
        rows.append({"task": name, "samples": SAMPLES, "tolerant_s": t_tol, "tolerant": ours.tolerant,
                     "exact_s": t_exact, "exact": ours.exact, "exact_twin": ours.twin,
                     "sampled_s": seconds, "sampled": value, "grid": len(ref.offsets(level)),
                     "sampled_gap": (value - ours.tolerant) / max(abs(ours.tolerant), 1e-300),
                     "speedup": seconds / t_tol, "given_s": t_given, "speedup_given": seconds / t_given,
                     "whole": whole})
    return rows


def _from_start(path: Path, start: np.ndarray, repeats: int) -> float:
    """The median time of redplan's whole plan of `path` from the given start `start` (as the
    sampling reference is given it: no start search)."""

    def given(task: TaskFile) -> TaskFile:
        unit = 180 / np.pi if task.angle_unit == "deg" else 1.0
        return task.model_copy(update={"initial": task.initial.model_copy(
            update={"angles": [float(x * unit) for x in start]})})

    problem = load_problem(path, samples=SAMPLES, overrides=given)
    plan(problem)  # its functions built
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        plan(problem)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def whole_commands(path: Path, repeats: int = WHOLE_REPEATS) -> dict[str, float]:
    """`redplan -q plan` of the task (`SAMPLES` samples) and of its exact twin as whole
    processes, in turn (`planner.studies.endtoend.alternating`): as written (a task planned
    again: the start search's answer reused from the disk cache) and with `initial.reuse: false`
    (the start searched in every run)."""
    raw = yaml.safe_load(path.read_text())
    raw.pop("output", None)
    raw["path"]["samples"] = SAMPLES
    exact = copy.deepcopy(raw)
    exact["path"].pop("tolerance", None)
    commands: dict[str, list[str]] = {}
    with tempfile.TemporaryDirectory() as d:
        for name, task in (("tolerant", raw), ("exact", exact)):
            for reuse in (True, False):
                key = name if reuse else f"{name}, searched"
                file = Path(d) / f"{name}_{int(reuse)}.yaml"
                _write_task(file, task, reuse)
                commands[key] = [sys.executable, "-m", "cli.main", "-q", "plan", str(file), "-o",
                                 str(file.with_suffix(".h5"))]
        return alternating(commands, repeats)


def _write_task(file: Path, task: dict[str, Any], reuse: bool) -> None:
    """The task as a file, `initial.reuse` set; an exact twin that leaves no redundancy (a 6-joint
    arm's 6-D pose) keeps the twist within `NEAR_EXACT_TWIST`, as `exact_against_tolerant` does."""
    task = copy.deepcopy(task)
    initial = task.get("initial")
    task["initial"] = {**(initial if isinstance(initial, dict) else {"optimal": True}), "reuse": reuse}
    file.write_text(yaml.safe_dump(task, sort_keys=False))
    try:
        load_problem(file)
    except InputError:
        if "tolerance" in task["path"]:
            raise
        task["path"]["tolerance"] = {"about_axis": list(NEAR_EXACT_TWIST)}
        file.write_text(yaml.safe_dump(task, sort_keys=False))


def tolerance_markdown(rows: list[dict[str, Any]]) -> str:
    lines = ["## Tolerance regions (whole plan in process; median of the repeats)", "",
             "| task | N | redplan tolerant [s] | objective | exact [s] | exact objective (twin) | "
             "sampling reference [s] | grid points | its objective (gap) | redplan faster | "
             "redplan from the reference's start [s] | faster, same start |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    lines += [f"| {r['task']} | {r['samples']} | {r['tolerant_s']:.3g} | {r['tolerant']:.6g} | {r['exact_s']:.3g} | "
              f"{r['exact']:.6g} ({r['exact_twin']}) | {r['sampled_s']:.3g} | {r['grid']} | "
              f"{r['sampled']:.6g} ({100 * r['sampled_gap']:+.3g} %) | {r['speedup']:.3g}x | "
              f"{r['given_s']:.3g} | {r['speedup_given']:.3g}x |" for r in rows]
    lines += ["", "redplan's tolerant plan searches its start (`initial: optimal`, the disk cache of earlier "
              "answers off); the sampling reference is given redplan's start, as is the plan in the last two "
              "columns.", "",
              f"`redplan -q plan` of the task and of its exact twin, whole processes in turn (median of "
              f"{WHOLE_REPEATS}) [s]: as written (planned again, the start search's answer reused) and with "
              "`initial.reuse: false` (the start searched in every run):", "",
              "| task | tolerant | exact | ratio | tolerant, searched | exact, searched | ratio |",
              "|---|---|---|---|---|---|---|"]
    for r in rows:
        w = r.get("whole")
        if w:
            lines.append(f"| {r['task']} | {w['tolerant']:.2f} | {w['exact']:.2f} | "
                         f"{w['tolerant'] / w['exact']:.2f}x | "
                         f"{w['tolerant, searched']:.2f} | {w['exact, searched']:.2f} | "
                         f"{w['tolerant, searched'] / w['exact, searched']:.2f}x |")
    return "\n".join(lines) + "\n"
