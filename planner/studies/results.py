"""Regenerate `results/` from `problems/` with the project's own pipeline.

`regenerate()` plans every task file as written (plan file + standard figure),
runs the criteria batches and writes `results/README.md`: one table row per
problem with numbers formatted so that a rerun on any machine prints the same
text (tiny residuals are shown as bounds, not as rounding noise).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from planner.api import run
from planner.batch.run import run_batch
from planner.diagnostics import NoteKind, PlanResult, sample_ranges
from planner.errors import PlannerError
from planner.io.viewer import view_plan
from planner.planning import plan
from planner.studies.patent import markdown as patent_markdown
from planner.studies.patent import patent_rows
from planner.studies.program_results import plan_program_problem
from planner.studies.result_rows import HEADER, ProblemRow, bound, sig
from planner.studies.tolerance_study import exact_against_tolerant
from planner.task.load import holds_program, load_problem

log = logging.getLogger(__name__)

#: criteria the batches plan for and score on
PATENT_BATCH = ["gravity", "mechanical_advantage", "compliance", "sensitivity", "impact", "manipulability",
                "ee_mass"]
ROBOT_BATCH = ["gravity", "manipulability", "joint_limits"]


#: the notes results/README.md lists under "Where a plan cannot hold its kinematic function"
MAX_COMMITTED_PAGE = 5 * 2**20  # bytes: larger viewer pages are regenerated, not committed
RESULT_NOTES = (NoteKind.RESIDUAL_MISSED, NoteKind.BRANCH_SWITCH, NoteKind.STEP_WINDOWS, NoteKind.LIMIT_HELD,
                NoteKind.OBSTACLE_HELD)


def plan_problem(task: Path, out_dir: Path, group: str) -> ProblemRow:

    out = out_dir / f"{task.stem}.h5"
    fig = out_dir / f"{task.stem}.png"
    try:
        o = run(task, output=out, plot=fig)
        page = view_plan(out, out_dir / f"{task.stem}.html")
    except PlannerError as exc:
        return ProblemRow(group, task.stem, "?", "?", f"failed: {exc}", "", "", "", "", "", "", [], "")
    r = o.result
    pr = r.problem
    top = pr.levels[0].first
    vals = top.values(r.Q)
    crit = "; ".join(f"{lv.priority}: {', '.join(lv.names)}" for lv in pr.levels)
    notes = [str(n) for n in r.notes if n.kind in RESULT_NOTES]
    obstacles = _against_obstacle_free(task, r) if pr.scene is not None else ""
    tolerance = exact_against_tolerant(task).sentence() if pr.taskspace.region is not None else ""
    return ProblemRow(
        group=group, name=task.stem, robot=pr.robot.name, criteria=crit, status=r.status,
        task_error=bound(r.worst_task_error), residual=bound(r.worst_residual),
        duration=sig(o.timed.duration, 4) if o.timed else "-",
        start=f"{sig(vals[0])} {top.criterion.unit}", end=f"{sig(vals[-1])} {top.criterion.unit}",
        fallback=sample_ranges(r.fallback) if r.fallback else "none", notes=notes,
        figure=f"{group}/{fig.name}", page=f"{group}/{page.name}", page_bytes=page.stat().st_size,
        cyclic="-" if r.cyclic_error is None else bound(r.cyclic_error),
        integral=float(vals.sum()),
        obstacles=obstacles, tolerance=tolerance,
    )


def _against_obstacle_free(task: Path, r: PlanResult) -> str:
    """The same task planned without its environment, measured among its obstacles: its
    smallest clearance (negative: penetration) and summed criterion, next to this plan's."""
    pr = r.problem
    assert pr.scene is not None
    free = plan(load_problem(task, overrides=lambda t: t.model_copy(update={"environment": None})))
    c = pr.scene.clearance(free.Q)
    k = int(c.distance.argmin())
    crit = pr.levels[0].first
    mine, top = float(crit.values(r.Q).sum()), float(crit.values(free.Q).sum())
    change = f" ({100 * (mine / top - 1):+.2g} %)" if top else ""
    kept = float(np.min(r.clearance)) if r.clearance is not None else float("nan")
    return (f"without its environment the plan comes to {c.distance[k]:.4g} m ({c.pair[k]}, sample {k}); with it "
            f"{kept:.4g} m for a margin of {pr.margin:g} m; {crit.name} summed over the samples {sig(mine)} "
            f"against {sig(top)}{change}")


def problem_rows(problems: Path, out: Path, only: Sequence[str] | None = None,
                 progress: Callable[[str], None] | None = None) -> list[ProblemRow]:
    rows = []
    for group in ("patent", "robots", "obstacles", "files", "tolerance", "programs"):
        folder = problems / group
        for task in sorted(folder.glob("*.yaml")):
            if only and task.stem not in only:
                continue
            if progress:
                progress(f"{group}/{task.stem}")
            (out / group).mkdir(parents=True, exist_ok=True)
            if holds_program(task):
                rows.append(plan_program_problem(task, out / group, group))
            else:
                rows.append(plan_problem(task, out / group, group))
    return rows


def table(rows: Sequence[ProblemRow]) -> str:
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    lines += ["| " + " | ".join(r.cells()) + " |" for r in rows]
    return "\n".join(lines)


def _patent_section(rows: Sequence[ProblemRow], out: Path) -> list[str]:
    """The patent's numbers next to redplan's, and the cost of making case 3.2 cyclic."""
    parts = ["## The patent's case studies, side by side", "",
             "Patent values as its text reports them; redplan's from the plan files here (`planner/studies/patent.py`"
             " computes every number, rerun with `redplan results`). Angles are absolute link angles.", ""]
    try:
        parts.append(patent_markdown(patent_rows(out)))
    except (PlannerError, OSError, KeyError) as exc:  # a partial regeneration (--only)
        parts.append(f"(not computed: {exc})")
    by = {r.name: r for r in rows}
    plain, cyc = by.get("case_3_2_gravity"), by.get("case_3_2_gravity_cyclic")
    if plain and cyc:
        cost = cyc.integral / plain.integral - 1 if plain.integral else float("nan")
        parts += ["", "### Cyclic motion", "",
                  f"Case 3.2 ends at the mirror elbow (cyclic error {plain.cyclic} rad): the circle cannot simply be "
                  f"driven again. With `redundancy.cyclic: true` (`case_3_2_gravity_cyclic`) it ends where it starts "
                  f"(cyclic error {cyc.cyclic} rad); the samples that give way are its fallback samples "
                  f"({cyc.fallback}): the elbow flips back in the second switch window, where links 1 and 2 align. "
                  f"The cost of cyclicity: the summed criterion goes from {plain.integral:.10g} to "
                  f"{cyc.integral:.10g} ({100 * cost:+.2g} %). `path.repeat: k` runs such a plan k times, "
                  "returning to the same joints every cycle."]
    return parts


def readme(rows: Sequence[ProblemRow], batches: dict[str, Path], out: Path = Path("results")) -> str:
    parts = [
        "# Results",
        "",
        "Everything here is produced by the project's own commands; regenerate it all with",
        "",
        "```bash",
        "redplan results            # plans, figures, batches and this page (bench: redplan bench)",
        "```",
        "",
        "Plan files (`*.h5`) are not committed (they are rebuilt by the command); figures, batch "
        "summaries and benchmark tables are. Task error is the worst over all samples (m or rad); "
        "residual is the worst relative stationarity residual |Z^T dL/dtheta| / max |dL/dtheta| on samples "
        "that are neither fallback nor held by a joint limit; tiny values are shown as bounds so that the "
        "page is identical on every machine. Durations are TOPP-RA's time-optimal durations.",
        "",
        table(rows),
        "",
        "## Where a plan cannot hold its kinematic function",
        "",
    ]
    any_note = False
    for r in rows:
        if r.notes:
            any_note = True
            parts.append(f"- **{r.group}/{r.name}**: " + "; ".join(r.notes) + ".")
    if not any_note:
        parts.append("Every plan holds its kinematic function on every sample.")
    parts += _compared(rows, "obstacles", "Obstacles: the plan without its environment, and with it",
                       "Clearances measured with coal on the robot's collision geometry (URDF meshes; planar arms: "
                       "capsules), among the task's obstacles and between the robot's own links.")
    parts += _compared(rows, "tolerance", "Tolerance regions: the plan inside its region, and exact",
                       "Each tolerance task planned as written and with its rows exact (`planner/studies/"
                       "tolerance_study.py`; both in process, the start searched afresh).")
    parts += _compared(rows, "program", "Programs: a whole job as one plan",
                       "Each program planned as one plan (`redplan plan`): its runs of Cartesian segments, its "
                       "joint moves, one timed trajectory; clearance measured with coal at every trajectory sample.")
    parts += [""] + _patent_section(rows, out) + [
        "",
        "In the patent's case 3.2 the arm holds th3 = 90 deg until that becomes unreachable (t ~ 1.2 s); "
        "the optimum then moves onto the branch where links 1 and 2 are aligned (th1 = th2), which is a "
        "square-root singularity of the joint motion at both ends, and returns to th3 = 90 deg for the "
        "second half of the circle. Around both switches the joints would have to move "
        "faster than `max_step` per sample, so there the criterion is minimised directly under the joint "
        "step bound: those are the fallback samples, marked with red crosses in the figure's kinematic-"
        "function panel. Case 3.1 has the same structure when link 1 can no longer stay vertical.",
        "",
        "## Batches: every plan scored on every criterion",
        "",
    ]
    for name, folder in batches.items():
        parts += [f"### {name}", "", f"[summary table]({folder.name}/summary.md), "
                  f"[csv]({folder.name}/summary.csv)", "", f"![{name} cross-evaluation]({folder.name}/summary.png)", ""]
    return "\n".join(parts + _figures_section(rows))


def _compared(rows: Sequence[ProblemRow], field: str, title: str, intro: str) -> list[str]:
    """A section of one sentence per problem that has the comparison `field` (none without)."""
    have = [r for r in rows if getattr(r, field)]
    if not have:
        return []
    return ["", f"## {title}", "", intro, "", *(f"- **{r.group}/{r.name}**: {getattr(r, field)}." for r in have)]


def _figures_section(rows: Sequence[ProblemRow]) -> list[str]:
    parts = ["## Figures and 3-D pages", "",
              f"Each problem has its figure and a 3-D page (`redplan view`: the robot, its path and the timed "
              f"trajectory animated; open it from disk, no network needed). Pages larger than "
              f"{MAX_COMMITTED_PAGE // 2**20} MB (robots with visual meshes) are not committed: `redplan results` "
              "writes them.", ""]
    for r in rows:
        if r.figure:
            big = " (regenerate with `redplan results`)" if r.page_bytes > MAX_COMMITTED_PAGE else ""
            link = f"[3-D page]({r.page}){big}" if r.page else ""
            parts += [f"### {r.group}/{r.name}", "", link, "", f"![{r.name}]({r.figure})", ""]
    parts += ["## Benchmarks", "", "See [bench/bench.md](bench/bench.md) (produced by `redplan bench`).", ""]
    return parts


def regenerate(problems: Path = Path("problems"), out: Path = Path("results"), *, only: Sequence[str] | None = None,
               batch: bool = True, workers: int = 0, progress: Callable[[str], None] | None = None) -> Path:
    rows = problem_rows(problems, out, only, progress)
    batches: dict[str, Path] = {}
    if batch:
        for group, crits in (("patent", PATENT_BATCH), ("robots", ROBOT_BATCH)):
            folder = out / f"batch_{group}"
            if progress:
                progress(f"batch {group}")
            tasks = sorted((problems / group).glob("*.yaml"))
            if only:
                tasks = [t for t in tasks if t.stem in only]
            if tasks:
                run_batch(tasks, crits, folder, workers=workers)
                batches[f"{group} problems x {', '.join(crits)}"] = folder
    path = out / "README.md"
    path.write_text(readme(rows, batches, out))
    big = sorted(r.page for r in rows if r.page and r.page_bytes > MAX_COMMITTED_PAGE)
    (out / ".gitignore").write_text("# written by `redplan results`: 3-D pages too large to commit\n"
                                    + "".join(f"/{p}\n" for p in big))
    return path


def table_rows(readme_text: str) -> dict[str, list[str]]:
    """Problem rows of a results README, by problem name (for comparisons)."""
    out = {}
    for line in readme_text.splitlines():
        if line.startswith("| `"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            out[cells[0].strip("`")] = cells
    return out
