"""`redplan bench --end-to-end`: what users run, timed (issue 18's targets).

- every problem in problems/robots (`initial: optimal` mostly) and
  problems/obstacles as written, in one process, per stage: load (task file to problem), initial optimum,
  continuation, NLP (build and solve), report, the plan compared with and not taken (a costly
  detour's other search), timing, write;
- whole processes: `redplan check` and `redplan plan` of case 3.2 with a warm
  compile cache and with an empty one, against a bare
  `python -c "import casadi, pinocchio"`; `redplan plan` of every problem in
  problems/robots with a warm cache and an empty one; `redplan plan` of the Panda post
  task with a post across the forearm (`BLOCKING_POST`), which must fail fast with the evidence;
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
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

from planner.criteria.base import Sense
from planner.io.hdf5 import write_plan
from planner.numerics.codegen import DEFERRED_MARKER
from planner.planning import plan, planner_for
from planner.planning.tolerance import region_starts
from planner.solve.constraints import tolerance_of
from planner.solve.initial import StartSearch, initial_optimum_reference, initial_search
from planner.studies.e2e_references import (
    branch_reference,
    constrained_reference,
    criterion_sum,
    fine_continuous_reference,
    fine_grid,
    summed_cost,
    sweep_reference,
)
from planner.studies.exact_reference import exact_reference
from planner.task.load import holds_program, load_problem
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


def alternating(commands: dict[str, list[str]], repeats: int = PROCESS_REPEATS) -> dict[str, float]:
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


# the Panda pose line's criteria at its large sample counts (issue 18: "any criterion"): every one of
# the catalogue that optimises with its default parameters, by its sense (None: its default);
# joint_inertia tracks by default, and clearance needs obstacles
PANDA_CRITERIA: dict[str, Sense | None] = {
    "gravity": None, "payload_gravity": None, "joint_inertia": "min", "inertia_coupling": None, "ee_mass": None,
    "mechanical_advantage": None, "velocity_ratio": None, "sensitivity": None, "compliance": None, "impact": None,
    "manipulability": None, "joint_limits": None, "posture": None}
PANDA_SAMPLES = (1000, 5000)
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
    ("obstacles/case_3_1_post.yaml", None, None),
    ("files/arm7_line_post.yaml", "files/arm7_line.yaml", None))  # a robot from its own file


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
    reference, free_reference, continuous, jumps = (constrained_reference(result) if one
                                                    else (float("nan"), float("nan"), float("nan"), 0))
    branch = branch_reference(result) if one else float("nan")
    summed = summed_cost(result)
    exact = exact_reference(result)
    held = result.held_by_obstacle
    slack = float((result.clearance[held] - result.problem.margin).max()) if held else float("nan")
    fine = float("nan")
    if one and not summed <= WITHIN_REFERENCE * reference:  # missed: measure the continuous reference
        fine = fine_continuous_reference(result)
    return {"with": t_with, "without": t_without, "check_per_sample": per_sample, "reference": reference,
            "branch_reference": branch, "continuous_reference": continuous, "reference_jumps": jumps,
            "fine_continuous_reference": fine, "fine_grid": fine_grid(result.problem),
            "summed": summed, "free_reference": free_reference,
            "free_summed": summed_cost(result, free.Q),
            "clearance": float(result.clearance.min()), "margin": result.problem.margin,
            "free_clearance": float(scene.clearance(free.Q).distance.min()),
            "integral": criterion_sum(result), "free_integral": criterion_sum(free),
            "samples": len(result.Q), "exact_reference": exact.total, "exact_plan": exact.plan_total,
            "exact_failed": exact.failed, "held_slack": slack}


def _start_search(task: Path) -> dict[str, float] | None:
    """The batched start search against the per-start one and a dense reference (None: the task
    gives its start)."""
    problem = load_problem(task, samples=5)
    if problem.q_start is not None:
        return None
    planner = planner_for(problem)
    solver, region = planner.solver, tolerance_of(planner.constraints)
    starts = problem.options.starts

    def search(count: int, seed: int = 0) -> StartSearch:
        """The batched search, inside the tolerance region where the task has one (as the plan)."""
        found = initial_search(solver, starts=count, seed=seed)
        return found if region is None else region_starts(planner, found, seed=seed)

    search(starts)  # builds the mapped functions
    t0 = time.perf_counter()
    fast = search(starts)
    t_fast = time.perf_counter() - t0
    t0 = time.perf_counter()
    ref = initial_optimum_reference(solver, starts=starts)  # the per-sample optimiser: the region's bounds too
    t_ref = time.perf_counter() - t0
    dense = search(DENSE * starts, seed=1)
    out = {"batched": fast.value, "batched_time": t_fast, "per_start": ref.value, "per_start_time": t_ref,
           "dense": dense.value, "starts": starts}
    if fast.certificate is not None:
        cert = fast.certificate
        out.update(sweep=sweep_reference(solver, region), curves=cert.curves, closed=cert.closed, traced=cert.nodes)
    return out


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


BLOCKING_POST = {"name": "post", "shape": "cylinder", "start": [0.25, 0.12, 0.0], "end": [0.25, 0.12, 1.0],
                 "radius": 0.1}  # across the Panda pose line's forearm for most of the line


def _failing(out: Path) -> dict[str, Any]:
    """`redplan plan` (whole process, warm cache) of the Panda post task with a post no branch
    keeps clear of: its time, exit code and whether the message names the link and the post."""
    import yaml

    d = yaml.safe_load((ROOT / "problems" / "robots" / "panda_pose_line_post.yaml").read_text())
    d.pop("output", None)
    d["environment"]["obstacles"] = [BLOCKING_POST]
    task = out / "panda_blocked.yaml"
    task.write_text(yaml.safe_dump(d))
    args = [sys.executable, "-m", "cli.main", "plan", str(task), "-o", str(out / "blocked.h5")]
    t0 = time.perf_counter()
    res = subprocess.run(args, capture_output=True, text=True, check=False)
    seconds = time.perf_counter() - t0
    return {"seconds": seconds, "exit": res.returncode, "message": res.stderr.strip()[-400:],
            "evidence": "panda_link" in res.stderr and "post" in res.stderr and "sample" in res.stderr}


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
    say = progress or (lambda _: None)
    out: dict[str, Any] = {"problems": {}, "process": {}, "panda": {}, "starts": {}, "batch": {}}
    groups = ("robots", "obstacles", "files")
    tasks = [t for group in groups for t in sorted((ROOT / "problems" / group).glob("*.yaml"))]
    for task in tasks:
        say(f"end to end: {task.stem}")
        _stages(task)  # builds the problem's functions (compiled code from the cache)
        runs = [_stages(task) for _ in range(2)]
        out["problems"][task.stem] = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
    out["whole"] = {}
    with tempfile.TemporaryDirectory() as d:
        for task in sorted((ROOT / "problems" / "robots").glob("*.yaml")):
            say(f"whole process: {task.stem}")
            out["whole"][task.stem] = _whole_process(task, Path(d))
        say("a failing obstacle task")
        _failing(Path(d))  # untimed: the task's functions compiled
        out["failing"] = _failing(Path(d))
    out["process"] = _processes()
    out["panda"] = _panda(say)
    for task in sorted((ROOT / "problems").glob("*/*.yaml")):
        if holds_program(task):  # a program's runs each search their own start
            continue
        say(f"start search: {task.stem}")
        found = _start_search(task)
        if found is not None:
            out["starts"][task.stem] = found
    out["collision"] = {}
    for with_env, without, samples in COLLISION_CASES:
        say(f"collision case: {with_env}")
        name = Path(with_env).stem + (f" ({samples} samples)" if samples else "")
        out["collision"][name] = _collision_case(ROOT / "problems" / with_env,
                                                 None if without is None else ROOT / "problems" / without, samples)
    for search in ("per-start", "batched"):
        say(f"batch problems/robots, initial.search: {search}")
        with tempfile.TemporaryDirectory() as d:
            out["batch"][search] = _batch(ROOT / "problems" / "robots", search, Path(d))
    say(f"batch problems/robots of {BASELINE_REVISION}: that code and this one")
    with tempfile.TemporaryDirectory() as d:
        out["baseline_batch"] = _baseline_batch(Path(d))
    return out


def _processes() -> dict[str, float]:
    """`redplan check` and `redplan plan` of case 3.2 against a bare import, and a plan on an empty
    cache, whole processes."""
    redplan = [sys.executable, "-m", "cli.main"]
    case = str(ROOT / "problems" / "patent" / "case_3_2_gravity.yaml")
    with tempfile.TemporaryDirectory() as d:
        target = str(Path(d) / "p.h5")
        proc = alternating({"import casadi, pinocchio": [sys.executable, "-c", "import casadi, pinocchio"],
                             "redplan check 3.2": [*redplan, "check", case],
                             "redplan plan 3.2 (warm cache)": [*redplan, "-q", "plan", case, "-o", target]})
        cold = {**os.environ, "REDPLAN_CACHE": str(Path(d) / "cold")}
        times = []
        for i in range(2):
            cold["REDPLAN_CACHE"] = str(Path(d) / f"cold{i}")
            times.append(_process([*redplan, "-q", "plan", case, "-o", target], env=cold, repeats=1, warm=False))
            _settle(Path(cold["REDPLAN_CACHE"]))
        proc["redplan plan 3.2 (empty cache)"] = statistics.median(times)
    return proc


def _panda(say: Callable[[str], None]) -> dict[str, list[dict[str, float]]]:
    """The Panda pose line at PANDA_SAMPLES under each of PANDA_CRITERIA, whole plan in-process."""
    pose = ROOT / "problems" / "robots" / "panda_pose_line_gravity.yaml"
    out: dict[str, list[dict[str, float]]] = {}
    for criterion, sense in PANDA_CRITERIA.items():
        out[criterion] = []
        for N in PANDA_SAMPLES:
            say(f"end to end: panda pose line, {criterion}, N = {N}")
            problem = load_problem(pose, samples=N, overrides=None if criterion == "gravity" else
                                   functools.partial(_with_criterion, criterion=criterion, sense=sense))
            plan(problem)
            t0 = time.perf_counter()
            r = plan(problem)
            out[criterion].append({"samples": N, "total": time.perf_counter() - t0, "initial": r.times.initial})
    return out
