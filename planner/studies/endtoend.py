"""`redplan bench --end-to-end`: what users run, timed (issue 18's targets).

- every problem in problems/robots (`initial: optimal` mostly) and
  problems/obstacles as written, in one process, per stage: load (task file to problem), initial optimum,
  continuation, NLP (build and solve), report, the plan compared with and not taken (a costly
  detour's other search), timing, write;
- whole processes: `redplan check` and `redplan plan` of case 3.2 with a warm
  compile cache and with an empty one, against a bare
  `python -c "import casadi, pinocchio"`; `redplan plan` of every problem in
  problems/robots with a warm cache and an empty one;
- a Panda pose line at 1000 and 5000 samples, as written (gravity) and with each
  of `PANDA_CRITERIA` alone at the top (whole plan, start search included,
  in-process);
- the optimal start of every problem with `initial: optimal`: the batched search
  against the per-start Ipopt search it replaced and against a dense reference (the
  batched search from 10x the starts, another seed); for one free direction also
  against the global search's sweep of the self-motion manifold at s_0 (its best node
  polished), with the certificate of the traced curves (`planner.solve.manifold`);
- collision cases: each obstacle task against the same task without its environment
  (plan time, in-process, functions built), and the exact clearance check (coal on
  the collision meshes) per sample;
- `redplan batch problems/robots --criteria gravity,manipulability,joint_limits`:
  the issue's "today" is the code of `BASELINE_REVISION`, the revision the issue was
  filed against, run on its own task files (`git archive` into a temporary folder, its
  own compiled functions cached like the current code's) next to the current code on
  the same files, alternately; and the current code on today's problems/robots with the
  per-start search (`initial.search: per-start`) and the batched one.

Whole processes run with Python's bytecode cache, as an installed package has it (a
machine that sets PYTHONDONTWRITEBYTECODE compiles every module of redplan in every
process otherwise), after one untimed run; `redplan check` and `redplan plan` of case 3.2 and the
bare import they are measured against run in turn, seven rounds.

The targets are stated next to the measured figures; nothing here asserts them.
"""

from __future__ import annotations

import functools
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import casadi as ca
import numpy as np
import yaml

from planner import tolerances
from planner.criteria.base import Sense
from planner.errors import PlanningError
from planner.io.hdf5 import write_plan
from planner.numerics.codegen import DEFERRED_MARKER
from planner.planning import plan, planner_for
from planner.solve.globalsearch import dynamic_programming, node_costs, sweep_manifold
from planner.solve.initial import StartBatch, initial_optimum_reference, initial_search
from planner.solve.manifold import representative, trace
from planner.task.load import load_problem
from planner.task.schema import TaskEntry, TaskFile
from planner.timing import time_plan

ROOT = Path(__file__).resolve().parents[2]
PROCESS_REPEATS = 7  # rounds of the whole-process ratios (check and plan of case 3.2 against a bare import)


def _stages(task: Path, samples: int | None = None) -> dict[str, float]:
    t0 = time.perf_counter()
    problem = load_problem(task, samples=samples)
    load = time.perf_counter() - t0
    result = plan(problem)
    t0 = time.perf_counter()
    timed = time_plan(result)
    timing = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        write_plan(Path(d) / "p.h5", result, timed)
        write = time.perf_counter() - t0
    s = result.times
    return {"load": load, "initial": s.initial, "continuation": s.continuation, "nlp": s.build + s.solve,
            "report": s.report, "compared": s.compared, "timing": timing, "write": write,
            "total": load + s.total + timing + write}


def _bytecode_env(env: dict[str, str] | None = None) -> dict[str, str]:
    """The environment with Python's bytecode cache on, kept out of the source tree."""
    out = {**(os.environ if env is None else env), "PYTHONPYCACHEPREFIX": str(Path(tempfile.gettempdir()) /
                                                                              "redplan-bench-pycache")}
    out.pop("PYTHONDONTWRITEBYTECODE", None)
    return out


def _process(args: list[str], env: dict[str, str] | None = None, repeats: int = 3, cwd: Path = ROOT, *,
             warm: bool = True) -> float:
    """Median wall time of `repeats` runs of a command, after one untimed run where `warm`."""
    times = [_wall(args, env, cwd) for _ in range(repeats + warm)]
    return statistics.median(times[warm:])


def _wall(args: list[str], env: dict[str, str] | None = None, cwd: Path = ROOT) -> float:
    t0 = time.perf_counter()
    subprocess.run(args, cwd=cwd, env=_bytecode_env(env), capture_output=True, check=False)
    return time.perf_counter() - t0


def _alternating(commands: dict[str, list[str]], repeats: int = PROCESS_REPEATS) -> dict[str, float]:
    """Median wall time of each command over `repeats` rounds that run every command once, in
    turn, after one untimed round: a ratio of two of them sees the same machine state (this
    machine's bare import drifts by a fifth between minutes)."""
    times: dict[str, list[float]] = {name: [] for name in commands}
    for i in range(repeats + 1):
        for name, args in commands.items():
            t = _wall(args)
            if i:
                times[name].append(t)
    return {name: statistics.median(t) for name, t in times.items()}


POLISH_SPARE = 1e-6  # m
# the Panda pose line's criteria at its large sample counts (issue 18: "any criterion"): every one of
# the catalogue that optimises with its default parameters, by its sense (None: its default);
# joint_inertia tracks by default, and clearance needs obstacles
PANDA_CRITERIA: dict[str, Sense | None] = {
    "gravity": None, "payload_gravity": None, "joint_inertia": "min", "inertia_coupling": None, "ee_mass": None,
    "mechanical_advantage": None, "velocity_ratio": None, "sensitivity": None, "compliance": None, "impact": None,
    "manipulability": None, "joint_limits": None, "posture": None}
PANDA_SAMPLES = (1000, 5000)
REFERENCE_GRID = 180  # values per joint of the collision cases' sweep references
FINE_NODES_PER_STEP = 10  # sweep nodes to a joint step of max_step, for the continuous reference
WITHIN_REFERENCE = 1.01  # issue 16: a plan's summed criterion at most this times its constrained reference
DENSE = 10  # the dense reference draws this many times a problem's starts
BATCH_CRITERIA = "gravity,manipulability,joint_limits"
# obstacle tasks and the same task without its environment (None: the task itself without it), at
# their samples (None: as written)
COLLISION_CASES: tuple[tuple[str, str | None, int | None], ...] = (
    ("robots/panda_pose_line_post.yaml", "robots/panda_pose_line_gravity.yaml", None),
    ("robots/panda_pose_line_post.yaml", "robots/panda_pose_line_gravity.yaml", 100),
    ("robots/xarm7_circle_pillar.yaml", "robots/xarm7_circle_gravity.yaml", None),
    ("robots/panda_self_collision.yaml", "robots/panda_joint_inertia.yaml", None),
    ("obstacles/case_3_2_post.yaml", "patent/case_3_2_gravity.yaml", None),
    ("obstacles/case_3_2_post_global.yaml", "patent/case_3_2_gravity.yaml", None),
    ("obstacles/case_3_1_post.yaml", None, None))


def _with_criterion(task: TaskFile, *, criterion: str, sense: Sense | None = None) -> TaskFile:
    """The task with `criterion` (default parameters; its default sense, or `sense`) as its only
    additional task."""
    tasks = [TaskEntry(criterion=criterion, sense=sense)]
    return task.model_copy(update={"redundancy": task.redundancy.model_copy(update={"tasks": tasks})})


def _without_environment(task: TaskFile) -> TaskFile:
    return task.model_copy(update={"environment": None})


def _plan_time(task: Path, samples: int | None = None, *,
               overrides: Callable[[TaskFile], TaskFile] | None = None) -> tuple[float, Any]:
    """Median plan time of two runs after a first (functions built), and the last result."""
    problem = load_problem(task, samples=samples, overrides=overrides)
    plan(problem)
    times, result = [], None
    for _ in range(2):
        t0 = time.perf_counter()
        result = plan(problem)
        times.append(time.perf_counter() - t0)
    return statistics.median(times), result


def _criterion_sum(result: Any) -> float:
    """The top criterion summed over the plan's samples (a tracked one too: its values)."""
    return float(result.problem.levels[0].first.values(result.Q).sum())


def _summed_cost(result: Any, Q: np.ndarray | None = None) -> float:
    """sum_k of the top level's objective at the plan's samples, or at Q (another plan of the same
    samples: the objective's scales are this plan's); the units of `_constrained_reference`."""
    pr = result.problem
    form = planner_for(pr).formulation
    return float(np.sum(form.top_costs(result.Q if Q is None else Q, pr.params)))


def _constrained_reference(result: Any) -> tuple[float, float, float, int]:
    """The references of issue 16 (r = 1), from a dense sweep of the self-motion manifold at every
    sample: the smallest top-level objective among the configurations that keep the margin (exact
    clearance; the best such node polished, `_polished`) and among all the nodes, summed; no
    continuity between samples, so no plan can be below them (up to the sweep's resolution), and a
    plan that must switch branches is well above them.
    Third, the continuous one: the least sum over sweep nodes that keep the margin, joined by steps
    of at most max_step (dynamic programming; from the task's start where it gives one): what a
    plan that switches branches can reach, up to the sweep's resolution. Fourth, how often the
    per-sample reference's minimisers of neighbouring samples are more than max_step apart: a
    motion cannot follow it there (it jumps between branches of the self-motion manifold)."""
    pr = result.problem
    planner = planner_for(pr)
    form = planner.formulation
    nodes = sweep_manifold(form, grid=REFERENCE_GRID, seeds=4)
    costs = node_costs(form, nodes)  # inf where a node does not keep the margin
    everywhere = node_costs(form, nodes, extra=None)
    clear_total, total, minimisers = 0.0, 0.0, []
    for k, (K, cost) in enumerate(zip(nodes, costs, strict=True)):
        if not np.isfinite(cost).any():
            return float("nan"), float("nan"), float("nan"), 0
        best = int(np.argmin(cost))
        clear_total += min(float(cost[best]), _polished(planner, K[best], k))
        total += float(everywhere[k].min())
        minimisers.append(K[best])
    steps = np.abs(np.diff(pr.robot.wrap(np.array(minimisers)), axis=0))
    steps = np.where(pr.robot.periodic, np.minimum(steps, 2 * np.pi - steps), steps)
    jumps = int((steps.max(axis=1) > pr.options.max_step).sum())
    return clear_total, total, _continuous(result, form, nodes, costs), jumps


def _continuous(result: Any, form: Any, nodes: list[np.ndarray], costs: list[np.ndarray]) -> float:
    """The least summed top-level objective over sweep nodes that keep the margin (`costs`: inf
    where not), neighbouring samples' nodes at most max_step apart, from the task's start where
    it gives one: a motion, so an upper bound on the best one, to within the sweep's resolution
    (the steps between nodes are restricted to the nodes: a coarse sweep lags a branch that moves
    at max_step). NaN where no such motion joins the samples."""
    pr = result.problem
    if pr.q_start is not None:  # the task gives its start: the reference starts there too
        nodes, costs = [result.Q[:1], *nodes[1:]], [form.top_costs(result.Q[:1], pr.params[0]), *costs[1:]]
    try:
        choice = dynamic_programming(nodes, costs, pr.options.max_step, pr.robot.periodic)
    except PlanningError:
        return float("nan")
    return float(sum(costs[k][i] for k, i in enumerate(choice)))


def _fine_grid(problem: Any) -> int:
    """Values per joint of a sweep whose nodes are FINE_NODES_PER_STEP to a step of max_step."""
    return max(REFERENCE_GRID, math.ceil(2 * np.pi * FINE_NODES_PER_STEP / problem.options.max_step))


def _fine_continuous_reference(result: Any) -> float:
    """`_continuous` over a sweep at `_fine_grid` values per joint: where the per-sample
    reference cannot be followed, the continuous one is the measure, and a coarse sweep would
    make it easy to meet."""
    form = planner_for(result.problem).formulation
    nodes = sweep_manifold(form, grid=_fine_grid(result.problem), seeds=4)
    return _continuous(result, form, nodes, node_costs(form, nodes))


def _polished(planner: Any, q0: np.ndarray, k: int) -> float:
    """The top-level objective at sample k at a constrained optimum from the sweep node q0, where
    it converges on the path, within the limits and keeps the margin (exact clearance); else inf.
    A sweep node next to an active clearance constraint lies up to a grid step inside it. A planar
    arm: min top_cost s.t. the task, the joint limits and every clearance row of its capsules
    (`CollisionScene.symbolic`: exact against spheres) >= 0, by Ipopt; a URDF robot: the
    per-sample optimiser (`planner.solve.optimiser`, its cover's smooth minimum >= 0)."""
    pr, form = planner.problem, planner.formulation
    if pr.robot.source is None and pr.scene is not None:
        polisher = form.built(PolishKey(pr.margin), lambda: ExactPolisher.of(form))
        lbx, ubx = pr.robot.bounds.nlp_box()
        sol = polisher.solver(x0=q0, p=pr.params[k], lbx=lbx, ubx=ubx, lbg=polisher.lbg, ubg=polisher.ubg)
        q, ok = pr.robot.wrap(np.array(sol["x"]).ravel(), ref=q0), bool(polisher.solver.stats()["success"])
    else:
        q, ok = planner.solver.optimiser.optimise(q0, pr.params[k], q0, 0.0)
    e_pos, e_rot = pr.task_errors(q[None], np.array([k]))
    if (not ok or max(e_pos[0], e_rot[0]) > tolerances.TASK or not pr.robot.bounds.contains(q[None])[0]
            or (pr.scene is not None and not pr.scene.keeps(q[None], pr.margin)[0])):
        return float("inf")
    return float(form.top_costs(q[None], pr.params[k])[0])


class PolishKey(NamedTuple):
    margin: float


class ExactPolisher(NamedTuple):
    """Ipopt on min top_cost(q; p) s.t. e(q; p) = 0, rows(q) >= 0 (a planar arm's clearance rows
    at the margin + POLISH_SPARE: Ipopt's optimum on the margin may lie a rounding error inside
    it), and the bounds of its g."""

    solver: Any
    lbg: np.ndarray
    ubg: np.ndarray

    @classmethod
    def of(cls, form: Any) -> ExactPolisher:
        pr = form.problem
        g = ca.vertcat(form.e, pr.scene.symbolic(pr.sym, pr.margin + POLISH_SPARE)(form.q))
        m = form.e.shape[0]
        opts: dict[str, Any] = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-12,
                "ipopt.max_iter": 200}
        nlp = {"x": form.q, "p": form.p, "f": form.top_cost(form.q, form.p), "g": g}
        return cls(ca.nlpsol("polish", "ipopt", nlp, opts), np.zeros(g.shape[0]),
                   np.concatenate([np.zeros(m), np.full(g.shape[0] - m, np.inf)]))


def _branch_reference(result: Any) -> float:
    """The reference of issue 16 on the plan's own branch (r = 1): at every sample the
    self-motion curve through the plan's configuration is traced (`planner.solve.manifold`),
    and the least top-level objective is taken over its arc that holds the plan's configuration
    and keeps the margin (exact clearance) within the joint limits, the arc ending at the first
    node either way that does not; summed. What the plan could have at each sample without
    passing an obstacle or a limit on the way; no continuity between samples."""
    pr = result.problem
    planner = planner_for(pr)
    form = planner.formulation
    rows = StartBatch(planner.solver, pr.params[0]).constraint_rows
    hd = planner.solver.optimiser.hd
    total = 0.0
    for k0 in range(0, len(result.Q), 50):  # a few calls of 50 seeds: the trace's nodes fit in memory
        ks = np.arange(k0, min(k0 + 50, len(result.Q)))
        for k, tr in zip(ks, trace(form, rows, result.Q[ks], pr.params[ks], hd), strict=True):
            X = representative(form, tr.nodes)
            keep = pr.robot.bounds.contains(X) & pr.scene.keeps(X, pr.margin)
            arc = tr.arc(keep)
            total += float(form.top_costs(X[arc], pr.params[k]).min())
    return total


def _collision_case(with_env: Path, without: Path | None, samples: int | None) -> dict[str, float]:
    """`without` None: the task itself without its environment."""
    t_with, result = _plan_time(with_env, samples)
    t_without, free = (_plan_time(with_env, samples, overrides=_without_environment) if without is None
                       else _plan_time(without, samples))
    scene = result.problem.scene
    t0 = time.perf_counter()
    scene.clearance(result.Q, remembered=False)
    per_sample = (time.perf_counter() - t0) / len(result.Q)
    one = result.problem.r == 1
    reference, free_reference, continuous, jumps = (_constrained_reference(result) if one
                                                    else (float("nan"), float("nan"), float("nan"), 0))
    branch = _branch_reference(result) if one else float("nan")
    summed = _summed_cost(result)
    fine = float("nan")
    if one and not summed <= WITHIN_REFERENCE * reference:  # missed: measure the continuous reference
        fine = _fine_continuous_reference(result)
    return {"with": t_with, "without": t_without, "check_per_sample": per_sample, "reference": reference,
            "branch_reference": branch, "continuous_reference": continuous, "reference_jumps": jumps,
            "fine_continuous_reference": fine, "fine_grid": _fine_grid(result.problem),
            "summed": summed, "free_reference": free_reference,
            "free_summed": _summed_cost(result, free.Q),
            "clearance": float(result.clearance.min()), "margin": result.problem.margin,
            "free_clearance": float(scene.clearance(free.Q).distance.min()),
            "integral": _criterion_sum(result), "free_integral": _criterion_sum(free),
            "samples": len(result.Q)}


def _start_search(task: Path) -> dict[str, float] | None:
    """The batched start search against the per-start one and a dense reference (None: the task
    gives its start)."""
    problem = load_problem(task, samples=5)
    if problem.q_start is not None:
        return None
    solver = planner_for(problem).solver
    starts = problem.options.starts
    initial_search(solver, starts=starts)  # builds the mapped functions
    t0 = time.perf_counter()
    fast = initial_search(solver, starts=starts)
    t_fast = time.perf_counter() - t0
    t0 = time.perf_counter()
    ref = initial_optimum_reference(solver, starts=starts)
    t_ref = time.perf_counter() - t0
    dense = initial_search(solver, starts=DENSE * starts, seed=1)
    out = {"batched": fast.value, "batched_time": t_fast, "per_start": ref.value, "per_start_time": t_ref,
           "dense": dense.value, "starts": starts}
    if fast.certificate is not None:
        cert = fast.certificate
        out.update(sweep=_sweep_reference(solver), curves=cert.curves, closed=cert.closed, traced=cert.nodes)
    return out


def _sweep_reference(solver: Any) -> float:
    """The least objective at s_0 over the global search's sweep of the self-motion manifold
    (`sweep_manifold`, every joint fixed at 120 values), its best nodes within the limits polished
    by the per-sample optimiser: a reference for one free direction that no start search draws."""
    pr = solver.form.problem
    p0 = pr.params[0]
    nodes = sweep_manifold(solver.form, grid=120)[0]
    nodes = nodes[pr.robot.bounds.contains(nodes)]
    values = np.array([solver.optimiser.objective(q, p0) for q in nodes])
    best = float(values.min()) if len(values) else float("nan")
    for i in np.argsort(values)[:4]:
        q, ok = solver.optimiser.optimise(nodes[i], p0, nodes[i], 0.0)
        if ok:
            best = min(best, float(solver.optimiser.objective(q, p0)))
    return best


def _batch(folder: Path, search: str, out: Path) -> float:
    """Wall time of `redplan batch` over copies of the tasks in `folder` with `initial.search`."""
    tasks = out / f"tasks-{search}"
    tasks.mkdir(parents=True)
    for task in sorted(folder.glob("*.yaml")):
        data = yaml.safe_load(task.read_text())
        if data.get("initial") in ("optimal", {"optimal": True}):
            data["initial"] = {"optimal": True, "search": search}
        data.pop("output", None)
        (tasks / task.name).write_text(yaml.safe_dump(data, sort_keys=False))
    return _process([sys.executable, "-m", "cli.main", "-q", "batch", str(tasks), "--criteria", BATCH_CRITERIA,
                     "-o", str(out / f"batch-{search}")], repeats=1, warm=False)


def _whole_process(task: Path, out: Path) -> dict[str, float]:
    """`redplan plan` of one task as a whole process: with the compile cache warm (median of two
    after an untimed run), and with an empty one (the functions run in CasADi's virtual machine;
    once the plan is written a detached child generates their code and starts the compilers,
    which are stopped then, so they load no later measurement)."""
    args = [sys.executable, "-m", "cli.main", "-q", "plan", str(task), "-o", str(out / f"{task.stem}.h5")]
    warm = _process(args, repeats=2)
    cache = out / f"cold-{task.stem}"
    cold = _process(args, env={**os.environ, "REDPLAN_CACHE": str(cache)}, repeats=1, warm=False)
    _settle(cache)
    return {"warm": warm, "cold": cold}


def _settle(cache: Path) -> None:
    """After a plan on the empty cache `cache`: its detached child has started the compilers
    (its marker is gone, at most a minute), and they are stopped: they load no later measurement."""
    t0 = time.perf_counter()
    while list((cache / "codegen").glob(f"{DEFERRED_MARKER}*")) and time.perf_counter() - t0 < 60:
        time.sleep(0.05)
    subprocess.run(["pkill", "-f", str(cache)], capture_output=True, check=False)


BASELINE_REVISION = "c192f0b"  # the code issue 18 was filed against ("today's")


def _baseline_batch(out: Path, rounds: int = 2) -> dict[str, Any] | None:
    """`redplan batch` of BASELINE_REVISION's problems/robots by that revision's code and by the
    current code, alternately after one untimed run of each (median wall times); None where the
    revision is not at hand (no git, or a copy without the history)."""
    tree = out / "baseline"
    tree.mkdir(parents=True)
    try:
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", BASELINE_REVISION], capture_output=True,
                                 check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
    except (OSError, subprocess.CalledProcessError):
        return None
    tasks = str(tree / "problems" / "robots")

    then = {**os.environ, "PYTHONPATH": str(tree)}
    runs: dict[str, list[float]] = {"baseline": [], "current": []}
    for i in range(rounds + 1):
        for key, env, cwd in (("baseline", then, tree), ("current", None, ROOT)):
            args = [sys.executable, "-m", "cli.main", "-q", "batch", tasks, "--criteria", BATCH_CRITERIA,
                    "-o", str(out / f"{key}{i}")]
            t = _process(args, env=env, repeats=1, cwd=cwd, warm=False)
            if i:  # the first run of each fills its compile cache
                runs[key].append(t)
    return {"revision": BASELINE_REVISION, "tasks": len(list((tree / "problems" / "robots").glob("*.yaml"))),
            **{k: statistics.median(v) for k, v in runs.items()}}


def run_end_to_end(progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    out: dict[str, Any] = {"problems": {}, "process": {}, "panda": {}, "starts": {}, "batch": {}}
    tasks = [t for group in ("robots", "obstacles") for t in sorted((ROOT / "problems" / group).glob("*.yaml"))]
    for task in tasks:
        if progress:
            progress(f"end to end: {task.stem}")
        _stages(task)  # builds the problem's functions (compiled code from the cache)
        runs = [_stages(task) for _ in range(2)]
        out["problems"][task.stem] = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
    out["whole"] = {}
    with tempfile.TemporaryDirectory() as d:
        for task in sorted((ROOT / "problems" / "robots").glob("*.yaml")):
            if progress:
                progress(f"whole process: {task.stem}")
            out["whole"][task.stem] = _whole_process(task, Path(d))
    redplan = [sys.executable, "-m", "cli.main"]
    case = str(ROOT / "problems" / "patent" / "case_3_2_gravity.yaml")
    with tempfile.TemporaryDirectory() as d:
        target = str(Path(d) / "p.h5")
        proc = out["process"]
        proc.update(_alternating({"import casadi, pinocchio": [sys.executable, "-c", "import casadi, pinocchio"],
                                  "redplan check 3.2": [*redplan, "check", case],
                                  "redplan plan 3.2 (warm cache)": [*redplan, "-q", "plan", case, "-o", target]}))
        cold = {**os.environ, "REDPLAN_CACHE": str(Path(d) / "cold")}
        times = []
        for i in range(2):
            cold["REDPLAN_CACHE"] = str(Path(d) / f"cold{i}")
            times.append(_process([*redplan, "-q", "plan", case, "-o", target], env=cold, repeats=1, warm=False))
            _settle(Path(cold["REDPLAN_CACHE"]))
        proc["redplan plan 3.2 (empty cache)"] = statistics.median(times)
    pose = ROOT / "problems" / "robots" / "panda_pose_line_gravity.yaml"
    for criterion, sense in PANDA_CRITERIA.items():
        out["panda"][criterion] = []
        for N in PANDA_SAMPLES:
            if progress:
                progress(f"end to end: panda pose line, {criterion}, N = {N}")
            problem = load_problem(pose, samples=N, overrides=None if criterion == "gravity" else
                                   functools.partial(_with_criterion, criterion=criterion, sense=sense))
            plan(problem)
            t0 = time.perf_counter()
            r = plan(problem)
            out["panda"][criterion].append({"samples": N, "total": time.perf_counter() - t0,
                                            "initial": r.times.initial})
    for task in sorted((ROOT / "problems").glob("*/*.yaml")):
        if progress:
            progress(f"start search: {task.stem}")
        found = _start_search(task)
        if found is not None:
            out["starts"][task.stem] = found
    out["collision"] = {}
    for with_env, without, samples in COLLISION_CASES:
        if progress:
            progress(f"collision case: {with_env}")
        name = Path(with_env).stem + (f" ({samples} samples)" if samples else "")
        out["collision"][name] = _collision_case(ROOT / "problems" / with_env,
                                                 None if without is None else ROOT / "problems" / without, samples)
    for search in ("per-start", "batched"):
        if progress:
            progress(f"batch problems/robots, initial.search: {search}")
        with tempfile.TemporaryDirectory() as d:
            out["batch"][search] = _batch(ROOT / "problems" / "robots", search, Path(d))
    if progress:
        progress(f"batch problems/robots of {BASELINE_REVISION}: that code and this one")
    with tempfile.TemporaryDirectory() as d:
        out["baseline_batch"] = _baseline_batch(Path(d))
    return out


def _no_worse(a: float, b: float) -> bool:
    """a at most b, within the tolerance that makes two optima the same."""
    return a <= b + 1e-6 * max(1.0, abs(b))


def targets(e2e: dict[str, Any]) -> list[tuple[str, str, bool]]:
    """(target, measured, met) for issue 18's targets that this benchmark measures."""
    rows = []
    worst = max((p["initial"] / max(p["total"] - p["initial"] - p["load"], 1e-9), name)
                for name, p in e2e["problems"].items())
    rows.append(("initial: optimal costs at most the rest of the plan on every robot problem",
                 f"worst ratio {worst[0]:.1f} ({worst[1]})", worst[0] <= 1.0))
    proc = e2e["process"]
    base = proc["import casadi, pinocchio"]
    for name, limit in (("redplan plan 3.2 (warm cache)", 4.0), ("redplan check 3.2", 2.0)):
        ratio = proc[name] / base
        rows.append((f"`{name}` at most {limit:g}x a bare import of casadi and pinocchio",
                     f"{proc[name]:.2f} s / {base:.2f} s = {ratio:.2f}x", ratio <= limit))
    cold, warm = proc["redplan plan 3.2 (empty cache)"], proc["redplan plan 3.2 (warm cache)"]
    rows.append(("a first plan on an empty cache at most 2x the warm whole process (case 3.2)",
                 f"{cold:.2f} s / {warm:.2f} s = {cold / warm:.1f}x", cold <= 2 * warm))
    starts = e2e.get("starts", {})
    if starts:
        for key, against in (("per_start", "the 48-start per-start Ipopt search"),
                             ("dense", f"the dense reference ({DENSE}x the starts)")):
            worse = [name for name, s in starts.items() if not _no_worse(s["batched"], s[key])]
            rows.append((f"the batched start search at least as good as {against} on every problem",
                         f"{len(starts) - len(worse)} of {len(starts)}" + (f" (worse: {', '.join(worse)})"
                                                                           if worse else ""), not worse))
    one = {name: s for name, s in starts.items() if "sweep" in s}
    if one:
        open_ = [name for name, s in one.items() if not s["closed"]]
        rows.append(("one free direction: every self-motion curve through the starts traced round (the start "
                     "certified over them) on every such problem",
                     f"{len(one) - len(open_)} of {len(one)}" + (f" (open: {', '.join(open_)})" if open_ else ""),
                     not open_))
        worse = [name for name, s in one.items() if not _no_worse(s["batched"], s["sweep"])]
        rows.append(("one free direction: the start at least as good as the sweep of the self-motion manifold "
                     "(every joint at 120 values, polished) on every such problem",
                     f"{len(one) - len(worse)} of {len(one)}" + (f" (worse: {', '.join(worse)})" if worse else ""),
                     not worse))
    base = e2e.get("baseline_batch")
    if base:
        old, new = base["baseline"], base["current"]
        rows.append((f"`redplan batch problems/robots --criteria {BATCH_CRITERIA}` at least 3x faster than "
                     f"today's (the code of {base['revision']}, on its {base['tasks']} task files)",
                     f"{old:.1f} s / {new:.1f} s = {old / new:.2f}x", old >= 3 * new))
    for name, c in e2e.get("collision", {}).items():
        if np.isfinite(c.get("reference", np.nan)):
            ratio = c["summed"] / c["reference"]
            jumps = c.get("reference_jumps", 0)
            text = f"per sample {ratio:.4f}" + (f" (its minimisers jump at {jumps} steps)" if jumps else "")
            met = ratio <= WITHIN_REFERENCE
            fine = c.get("fine_continuous_reference", np.nan)
            if not met and np.isfinite(fine):
                # no motion follows the per-sample reference where the best one found is above it
                followable = fine <= WITHIN_REFERENCE * c["reference"]
                cont = c["summed"] / fine
                text += (f"; continuous {cont:.4f} ({c['fine_grid']} values per joint; the best motion found is "
                         f"{fine / c['reference']:.3g}x the per-sample reference)")
                met = not followable and cont <= WITHIN_REFERENCE
            rows.append((f"(issue 16) {name}: integrated criterion within 1 % of the constrained reference: per "
                         "sample (a bound below every plan), or where no motion comes within 1 % of that, the "
                         "continuous one (the least over motions of steps at most max_step through a fine sweep)",
                         text, met))
        if name.startswith("panda"):
            rows.append(("(issue 16) with an obstacle, a Panda task plans within 5x the obstacle-free time",
                         f"{name}: {c['with']:.2f} s / {c['without']:.2f} s = {c['with'] / c['without']:.0f}x "
                         f"({c['samples']} samples)", c["with"] <= 5 * c["without"]))
    totals = {c: [v["total"] for v in runs] for c, runs in e2e["panda"].items()}  # at PANDA_SAMPLES
    worst = max(totals, key=lambda c: totals[c][0])
    rows.append((f"Panda pose line at {PANDA_SAMPLES[0]} samples, any criterion ({', '.join(totals)}), whole plan "
                 "under 0.5 s", f"worst {totals[worst][0]:.2f} s ({worst}); gravity {totals['gravity'][0]:.2f} s",
                 totals[worst][0] < 0.5))
    steep = max(totals, key=lambda c: totals[c][1] / totals[c][0])
    growth = totals[steep][1] / totals[steep][0]
    rows.append((f"planning time at most linear from {PANDA_SAMPLES[0]} to {PANDA_SAMPLES[1]} samples",
                 f"at most {growth:.1f}x for {PANDA_SAMPLES[1] // PANDA_SAMPLES[0]}x the samples ({steep})",
                 growth <= PANDA_SAMPLES[1] / PANDA_SAMPLES[0]))
    return rows


def markdown(e2e: dict[str, Any]) -> str:
    lines = ["## End to end (what users run)", "",
             "Robot and obstacle problems as written, in one process, after a first plan built their functions "
             "(median of two) [s]:", "",
             "| problem | load | initial optimum | continuation | NLP | report | compared plan | timing | write "
             "| total |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name, p in e2e["problems"].items():
        lines.append(f"| {name} | " + " | ".join(f"{p[k]:.3f}" for k in (
            "load", "initial", "continuation", "nlp", "report", "compared", "timing", "write", "total")) + " |")
    lines += ["", "Whole processes [s]:", "", "| command | wall time |", "|---|---|"]
    lines += [f"| {k} | {v:.2f} |" for k, v in e2e["process"].items()]
    if e2e.get("whole"):
        lines += ["", "`redplan -q plan` of every robot problem as written, whole process [s] (empty cache: the "
                  "functions run in the virtual machine while detached compilers build them):", "",
                  "| problem | warm cache | empty cache |", "|---|---|---|"]
        lines += [f"| {k} | {v['warm']:.2f} | {v['cold']:.2f} |" for k, v in e2e["whole"].items()]
    lines += ["", "Panda pose line, whole plan in-process (start search included; functions built), as written "
              "(gravity) and with each other criterion alone at the top, default parameters (joint_inertia "
              "minimised: it tracks by default) [s]:", "",
              "| criterion | samples | total | of which the initial optimum |", "|---|---|---|---|"]
    lines += [f"| {c} | {v['samples']} | {v['total']:.3f} | {v['initial']:.3f} |"
              for c, runs in e2e["panda"].items() for v in runs]
    if e2e.get("starts"):
        lines += ["", "Optimal start (`initial: optimal`), the top level's objective at s_0 and the search's time "
                  "(in-process, functions built) [s]:", "",
                  "| problem | starts | batched | time | per-start Ipopt | time | dense reference | "
                  "r = 1: sweep reference | traced curves (nodes), closed |",
                  "|---|---|---|---|---|---|---|---|---|"]
        lines += [f"| {name} | {s['starts']} | {s['batched']:.10g} | {s['batched_time']:.3f} | {s['per_start']:.10g} | "
                  f"{s['per_start_time']:.3f} | {s['dense']:.10g} | "
                  + (f"{s['sweep']:.10g} | {s['curves']} ({s['traced']}), {'yes' if s['closed'] else 'no'} |"
                     if "sweep" in s else " | |") for name, s in e2e["starts"].items()]
    if e2e.get("collision"):
        lines += ["", "Collision cases: the obstacle task and the same task without its environment, plan time "
                  "in-process (functions built, median of two) [s]; the exact clearance check per sample; the "
                  "obstacle-free plan's clearance (negative: penetration) next to the avoiding plan's; the "
                  "references (r = 1): per sample over the whole swept manifold, continuous (dynamic programming "
                  "over the sweep), and per sample over the free arc of the traced curve through the plan's "
                  "configuration (its own branch):", "",
                  "| task | samples | with obstacles | without | ratio | clearance check per sample [ms] | "
                  "clearance without / with [m] (margin) | integrated criterion with / without | "
                  "with / per-sample constrained reference (its steps above max_step) | "
                  "with / continuous constrained reference | with / reference on its own branch | "
                  "without / per-sample reference |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        lines += [f"| {name} | {c['samples']} | {c['with']:.3f} | {c['without']:.3f} | "
                  f"{c['with'] / c['without']:.1f} | {1e3 * c['check_per_sample']:.3f} | "
                  f"{c['free_clearance']:.4f} / {c['clearance']:.4f} ({c['margin']:g}) | "
                  f"{c['integral'] / c['free_integral']:.4f} | {c['summed'] / c['reference']:.4f} "
                  f"({c.get('reference_jumps', 0)}) | "
                  f"{c['summed'] / c.get('continuous_reference', np.nan):.4f}"
                  + (f" ({c['summed'] / c['fine_continuous_reference']:.4f} at {c['fine_grid']} values per joint)"
                     if np.isfinite(c.get("fine_continuous_reference", np.nan)) else "") + " | "
                  f"{c['summed'] / c.get('branch_reference', np.nan):.4f} | "
                  f"{c['free_summed'] / c['free_reference']:.4f} |"
                  for name, c in e2e["collision"].items()]
    if e2e.get("batch"):
        lines += ["", f"`redplan batch problems/robots --criteria {BATCH_CRITERIA}` (whole process, 2 workers) [s]:",
                  "", "| initial.search | wall time |", "|---|---|"]
        lines += [f"| {k} | {v:.1f} |" for k, v in e2e["batch"].items()]
    base = e2e.get("baseline_batch")
    if base:
        lines += ["", f"The same batch of the {base['tasks']} task files of revision {base['revision']} (the code "
                  "issue 18 was filed against), by that code and by this one, alternately (whole process, "
                  "2 workers, median of two after one untimed run each) [s]:", "",
                  "| code | wall time |", "|---|---|",
                  f"| {base['revision']} | {base['baseline']:.1f} |", f"| this | {base['current']:.1f} |"]
    lines += ["", "Targets (issue 18):", "", "| target | measured | met |", "|---|---|---|"]
    lines += [f"| {t} | {m} | {'yes' if ok else 'no'} |" for t, m, ok in targets(e2e)]
    return "\n".join(lines) + "\n"
