"""A plan file's summary as data: what `redplan inspect` prints, and prints as JSON with --json."""

from __future__ import annotations

from typing import Any

import numpy as np

from planner.io.planfile import PlanFile, program_table


def plan_summary(p: PlanFile) -> dict[str, Any]:
    """Every number `redplan inspect` reports, as plain data (SI units; None where n/a)."""
    a, s, tr = p.attrs, p.group_attrs.get("solver", {}), p.group_attrs.get("trajectory", {})
    classes, counts = np.unique(p["path/sample_class"], return_counts=True)
    return {
        "file": str(p.path), "name": a.get("name"), "format": a["format"], "format_version": a["format_version"],
        "redplan_version": a["redplan_version"], "created": a["created"], "robot": a["robot"], "frame": a["frame"],
        "joint_names": list(a["joint_names"]), "joint_coordinates": a["joint_coordinates"], "status": a["status"],
        "solver": {"status": s.get("status"), "iterations": s.get("iterations"), "form": s.get("form"),
                   "method": s.get("method"), "worst_task_error": s.get("worst_task_error"),
                   "worst_residual": s.get("worst_residual"),
                   "times": {k[5:]: v for k, v in s.items() if k.startswith("time_")}},
        "samples": len(p["path/t"]), "fallback_samples": [int(k) for k in p["solver/fallback_samples"]],
        "cyclic_error": p.group_attrs.get("path", {}).get("cyclic_error"),
        "clearance": _clearance(p),
        "tolerance": _tolerance(p),
        "sample_classes": {str(c): int(n) for c, n in zip(classes, counts, strict=True)},
        "trajectory": {"method": tr.get("method"), "duration": tr.get("duration", 0.0),
                       "samples": len(p["trajectory/t"]),
                       "usage": {k[6:]: v for k, v in tr.items() if k.startswith("usage_")},
                       "peak_tcp_speed": _peak(p.data.get("trajectory/tcp_speed")),
                       "frame_limits": {k[:-6]: v for k, v in tr.items() if k.endswith("_limit")
                                        and k.startswith(("tcp_", "feed"))}},
        "criteria": {name: {"start": float(v[0]), "end": float(v[-1]), "sum": float(v.sum()),
                            "unit": p.units[f"path/criteria/{name}"]} for name, v in p.criteria.items()},
        "notes": p.notes,
        "program": _program(p),
    }


def _program(p: PlanFile) -> list[dict[str, Any]]:
    """A program's segments with the times of their first and last trajectory samples (None: no trajectory)."""
    t = p["trajectory/t"]
    return [{**r, "t_first": float(t[r["trajectory_first"]]) if r["trajectory_first"] >= 0 else None,
             "t_last": float(t[r["trajectory_last"]]) if r["trajectory_last"] >= 0 else None}
            for r in program_table(p)]


def _peak(v: np.ndarray | None) -> float | None:
    return float(np.max(v)) if v is not None and len(v) else None


def _clearance(p: PlanFile) -> dict[str, Any] | None:
    if "path/clearance" not in p.data:
        return None
    d, pairs = p["path/clearance"], p["path/clearance_pair"]
    k = int(np.argmin(d))
    traj = p.data.get("trajectory/clearance")
    along = float(np.min(traj)) if traj is not None and len(traj) else None
    return {"smallest": float(d[k]), "sample": k, "pair": str(pairs[k]), "trajectory": along}


def _tolerance(p: PlanFile) -> dict[str, Any] | None:
    """Per tolerated component: the largest deviation used and its bounds; the samples a bound
    holds."""
    if "path/deviation" not in p.data:
        return None
    a = p.group_attrs.get("path", {})
    dev, active = p["path/deviation"], p["path/tolerance_active"]
    out: dict[str, Any] = {"frame": a.get("tolerance_frame"), "held_samples": int(sum(1 for s in active if s)),
                           "components": {}}
    for j, name in enumerate(a.get("tolerance_components", [])):
        col = dev[:, j]
        k = int(np.argmax(np.abs(col)))
        out["components"][str(name)] = {"largest": float(col[k]), "sample": k,
                                        "lower": float(a["tolerance_lower"][j]),
                                        "upper": float(a["tolerance_upper"][j])}
    return out
