"""The end-to-end bench's targets and its markdown report (`planner.studies.endtoend`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from planner.studies.endtoend import BATCH_CRITERIA, DENSE, PANDA_SAMPLES, WITHIN_REFERENCE

FAIL_WITHIN = 10.0  # s: a failing obstacle task says so within this (issue 34)


def _no_worse(a: float, b: float) -> bool:
    """a at most b, within the tolerance that makes two optima the same."""
    return a <= b + 1e-6 * max(1.0, abs(b))


def targets(e2e: dict[str, Any]) -> list[tuple[str, str, bool]]:
    """(target, measured, met) for issue 18's targets that this benchmark measures."""
    return [*_process_targets(e2e), *_start_targets(e2e), *_collision_targets(e2e), *_panda_targets(e2e),
            *_failing_targets(e2e)]


def _failing_targets(e2e: dict[str, Any]) -> Rows:
    """(issue 34) a failing obstacle task ends within 10 s, exit 1, naming the link and the obstacle."""
    f = e2e.get("failing")
    if not f:
        return []
    ok = f["seconds"] <= FAIL_WITHIN and f["exit"] == 1 and f["evidence"]
    return [(f"(issue 34) a failing obstacle task (the Panda post task, the post across the forearm) fails within "
             f"{FAIL_WITHIN:g} s with the evidence (whole process)",
             f"{f['seconds']:.3g} s, exit {f['exit']}, " + ("names the link, the post and the samples" if f["evidence"]
                                                           else "without the evidence"), ok)]


Rows = list[tuple[str, str, bool]]


def _process_targets(e2e: dict[str, Any]) -> Rows:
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
    base = e2e.get("baseline_batch")
    if base:
        old, new = base["baseline"], base["current"]
        rows.append((f"`redplan batch problems/robots --criteria {BATCH_CRITERIA}` at least 3x faster than "
                     f"today's (the code of {base['revision']}, on its {base['tasks']} task files)",
                     f"{old:.1f} s / {new:.1f} s = {old / new:.2f}x", old >= 3 * new))
    return rows


def _start_targets(e2e: dict[str, Any]) -> Rows:
    rows: Rows = []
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
    return rows


def _collision_targets(e2e: dict[str, Any]) -> Rows:
    rows = []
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
        if name.startswith("panda_pose_line_post"):
            rows.append(_exact_target(name, c))
        if name.startswith("panda"):
            rows.append(("(issue 16) with an obstacle, a Panda task plans within 5x the obstacle-free time",
                         f"{name}: {c['with']:.2f} s / {c['without']:.2f} s = {c['with'] / c['without']:.0f}x "
                         f"({c['samples']} samples)", c["with"] <= 5 * c["without"]))
    return rows


EXACT_WITHIN = 2e-4  # issue 34: the summed criterion within this of the exact-geometry per-sample optimiser
HELD_WITHIN = 1e-3  # m: issue 34: the clearance at held samples within this of the margin


def _exact_target(name: str, c: dict[str, Any]) -> tuple[str, str, bool]:
    """(issue 34) held samples at the margin on the exact geometry, the criterion at its per-sample optimum."""
    ratio = c["exact_plan"] / c["exact_reference"]
    slack = c["held_slack"]
    return (f"(issue 34) {name}: clearance at held samples within {1e3 * HELD_WITHIN:g} mm of the margin and the "
            f"summed criterion within {100 * EXACT_WITHIN:g} % of an exact-geometry per-sample optimiser "
            "(SLSQP on coal's distances, from the plan)",
            f"held samples at most {1e3 * slack:.3g} mm over the margin; {ratio:.6f} x the optimiser's sum "
            f"({c['exact_failed']} samples unsolved)",
            bool(slack <= HELD_WITHIN and ratio <= 1 + EXACT_WITHIN and not c["exact_failed"]))


def _panda_targets(e2e: dict[str, Any]) -> Rows:
    rows = []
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
    lines += _start_lines(e2e) + _collision_lines(e2e) + _batch_lines(e2e)
    lines += ["", "Targets (issue 18):", "", "| target | measured | met |", "|---|---|---|"]
    lines += [f"| {t} | {m} | {'yes' if ok else 'no'} |" for t, m, ok in targets(e2e)]
    return "\n".join(lines) + "\n"


def _start_lines(e2e: dict[str, Any]) -> list[str]:
    lines: list[str] = []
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
    return lines


def _collision_lines(e2e: dict[str, Any]) -> list[str]:
    lines: list[str] = []
    if e2e.get("collision"):
        lines += ["", "Collision cases: the obstacle task and the same task without its environment, plan time "
                  "in-process (functions built, median of two) [s]; the exact clearance check per sample; the "
                  "obstacle-free plan's clearance (negative: penetration) next to the avoiding plan's; the "
                  "references (r = 1): per sample over the whole swept manifold, continuous (dynamic programming "
                  "over the sweep), and per sample over the free arc of the traced curve through the plan's "
                  "configuration (its own branch); and the exact-geometry per-sample optimiser (SLSQP on coal's "
                  "distances, started from the plan; the plan's top cost summed over its), with the largest "
                  "clearance over the margin at a sample a clearance constraint holds:", "",
                  "| task | samples | with obstacles | without | ratio | clearance check per sample [ms] | "
                  "clearance without / with [m] (margin) | integrated criterion with / without | "
                  "with / per-sample constrained reference (its steps above max_step) | "
                  "with / continuous constrained reference | with / reference on its own branch | "
                  "without / per-sample reference | with / exact-geometry per-sample optimiser | "
                  "held samples over the margin [mm] |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        lines += [f"| {name} | {c['samples']} | {c['with']:.3f} | {c['without']:.3f} | "
                  f"{c['with'] / c['without']:.1f} | {1e3 * c['check_per_sample']:.3f} | "
                  f"{c['free_clearance']:.4f} / {c['clearance']:.4f} ({c['margin']:g}) | "
                  f"{c['integral'] / c['free_integral']:.4f} | {c['summed'] / c['reference']:.4f} "
                  f"({c.get('reference_jumps', 0)}) | "
                  f"{c['summed'] / c.get('continuous_reference', np.nan):.4f}"
                  + (f" ({c['summed'] / c['fine_continuous_reference']:.4f} at {c['fine_grid']} values per joint)"
                     if np.isfinite(c.get("fine_continuous_reference", np.nan)) else "") + " | "
                  f"{c['summed'] / c.get('branch_reference', np.nan):.4f} | "
                  f"{c['free_summed'] / c['free_reference']:.4f} | "
                  f"{c.get('exact_plan', np.nan) / c.get('exact_reference', np.nan):.6f} | "
                  f"{1e3 * c.get('held_slack', np.nan):.3g} |"
                  for name, c in e2e["collision"].items()]
    return lines


def _batch_lines(e2e: dict[str, Any]) -> list[str]:
    lines: list[str] = []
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
    return lines
