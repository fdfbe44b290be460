"""The standard plan figure, drawn from a plan file (matplotlib, Agg backend).

Panels: configuration snapshots (stick figures in the plane for planar arms,
link polylines with the task frame in 3-D for spatial arms), task tracking,
the kinematic function along the path, joint angles, joint velocity and torque
use against their limits, and the TOPP-RA path-speed profile. A task's obstacles
are drawn in the plane of a planar arm's snapshots, and the smallest clearance
is in the title. matplotlib is
imported here only, so numerical modules never pay for it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from planner import tolerances
from planner.io.destination import written
from planner.io.planfile import PlanFile


def _mpl():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_plan(plan: PlanFile, out: str | Path, *, snapshots: int = 9, field: str = "--plot") -> Path:
    """The standard figure: snapshots, tracking (with a tolerance region: each tolerated
    component against its bounds), kinematic function, joints, limits, path speed."""
    plt = _mpl()
    out = Path(out)
    fig = plt.figure(figsize=(15, 9), constrained_layout=True)
    gs = fig.add_gridspec(2, 3)
    title = f"{plan.attrs.get('name', '')} - {plan.attrs['robot']} ({plan.attrs['status']})"
    if "path/clearance" in plan.data:
        title += f", smallest clearance {float(np.min(plan.data['path/clearance'])):.3g} m"
    fig.suptitle(title)
    _snapshots(fig, gs[0, 0], plan, snapshots, plt)
    (_deviation if "path/deviation" in plan.data else _tracking)(fig.add_subplot(gs[0, 1]), plan)
    _kinematic_function(fig.add_subplot(gs[0, 2]), plan)
    _joints(fig.add_subplot(gs[1, 0]), plan)
    _limits(fig.add_subplot(gs[1, 1]), plan)
    _path_speed(fig.add_subplot(gs[1, 2]), plan)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        with written(out, field) as tmp:
            fig.savefig(tmp, dpi=90, format=out.suffix.lstrip(".").lower() or "png")
    finally:
        plt.close(fig)
    return out


def _snapshots(fig: Any, cell: Any, plan: PlanFile, snapshots: int, plt: Any) -> None:
    d = plan.data
    t, pts = d["path/t"], d["path/link_points"]
    planar = bool(np.allclose(pts[..., 2], pts[0, 0, 2]))
    idx = np.unique(np.linspace(0, len(t) - 1, min(snapshots, len(t))).round().astype(int))
    colors = plt.cm.viridis(np.linspace(0, 1, len(idx)))
    if planar:
        ax = fig.add_subplot(cell)
        base = np.zeros((1, 3))
        for c, k in zip(colors, idx, strict=True):
            p = np.vstack([base, pts[k]]) if not np.allclose(pts[k, 0], 0) else pts[k]
            ax.plot(p[:, 0], p[:, 1], "-o", color=c, ms=3, lw=1.5, label=f"t = {t[k]:.2f} s")
        ax.plot(pts[:, -1, 0], pts[:, -1, 1], "k:", lw=1, label="tip path")
        draw_obstacles(ax, plan, plt)
        ax.set_aspect("equal")
    else:
        ax = fig.add_subplot(cell, projection="3d")
        for c, k in zip(colors, idx, strict=True):
            p = np.vstack([np.zeros((1, 3)), pts[k]])
            ax.plot(p[:, 0], p[:, 1], p[:, 2], "-o", color=c, ms=2, lw=1.2)
        ax.plot(pts[:, -1, 0], pts[:, -1, 1], pts[:, -1, 2], "k:", lw=1)
        if draw_obstacles_3d(ax, plan):
            ax.legend(fontsize=6, loc="upper left")
        ax.set_zlabel("z [m]")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("configuration snapshots")
    if planar and len(idx) <= 10:
        ax.legend(fontsize=6, loc="best")


def _plan_obstacles(plan: PlanFile) -> tuple[list[Any], list[str], float]:
    """The plan's task obstacles (meshes left out), the names of its mesh obstacles, its margin [m]."""
    from planner.task.problem import task_obstacles
    from planner.task.schema import parse_task
    from planner.task.yamlsafe import load_yaml

    text = plan.attrs.get("task", "")
    if not text:
        return [], [], 0.0
    task = parse_task(load_yaml(text, source="the plan's task"), source="the plan's task")
    if task.environment is None:
        return [], [], 0.0
    meshes = [ob.name for ob in task.environment.obstacles if ob.shape == "mesh"]
    specs = task_obstacles(task, np.pi / 180 if task.angle_unit == "deg" else 1.0, Path("."), meshes=False)
    return specs, meshes, float(task.environment.margin)


def draw_obstacles_3d(ax: Any, plan: PlanFile) -> int:
    """The task's obstacles in a 3-D axes: sphere centres, capsule and cylinder axes, box
    edges (radii in the legend); the number drawn."""
    specs, meshes, _ = _plan_obstacles(plan)
    for name in meshes:
        ax.plot([], [], [], color="tab:red", label=f"obstacle {name} (mesh)")
    for spec in specs:
        c, R = spec.placement.translation, spec.placement.rotation
        label = f"obstacle {spec.name}" + (f" (r = {spec.radius:g} m)" if spec.radius else "")
        if spec.kind == "sphere":
            ax.scatter(*c, color="tab:red", s=60, alpha=0.5, label=label)
        elif spec.kind in ("capsule", "cylinder"):
            ends = np.array([c - 0.5 * spec.length * R[:, 2], c + 0.5 * spec.length * R[:, 2]])
            ax.plot(ends[:, 0], ends[:, 1], ends[:, 2], color="tab:red", lw=4, alpha=0.5, label=label)
        else:
            h = np.asarray(spec.shape.halfSide)
            corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * h @ R.T + c
            for i in range(8):
                for j in range(i + 1, 8):
                    if bin(i ^ j).count("1") == 1:  # corners differing in one coordinate: an edge
                        ax.plot(*corners[[i, j]].T, color="tab:red", lw=1, alpha=0.6)
            ax.plot([], [], [], color="tab:red", label=label)
    return len(specs)


def draw_obstacles(ax: Any, plan: PlanFile, plt: Any) -> int:
    """The task's spheres (circles), capsules and cylinders (outlines of their diameter) and
    boxes (footprints) in the x-y plane; the number drawn. Meshes are named in the legend only."""
    from scipy.spatial import ConvexHull

    specs, meshes, _ = _plan_obstacles(plan)
    for name in meshes:
        ax.plot([], [], color="tab:red", label=f"obstacle {name} (mesh)")
    for spec in specs:
        style = {"color": "tab:red", "alpha": 0.35, "label": f"obstacle {spec.name}"}
        c, R = spec.placement.translation, spec.placement.rotation
        if spec.kind == "sphere":
            ax.add_patch(plt.Circle(c[:2], spec.radius, **style))
        elif spec.kind in ("capsule", "cylinder"):
            ends = np.array([c - 0.5 * spec.length * R[:, 2], c + 0.5 * spec.length * R[:, 2]])[:, :2]
            (x0, y0), (x1, y1) = ends
            d = np.array([y0 - y1, x1 - x0]) / max(np.hypot(x1 - x0, y1 - y0), tolerances.TINY) * spec.radius
            ax.add_patch(plt.Polygon(np.array([ends[0], ends[1], ends[1], ends[0]]) + np.array([d, d, -d, -d]),
                                     **style))
            if spec.kind == "capsule":
                for end in ends:
                    ax.add_patch(plt.Circle(end, spec.radius, color="tab:red", alpha=0.35))
        else:  # a box: its x-y footprint, rotation included
            hx, hy, hz = spec.shape.halfSide
            box = np.array([[x, y, z] for x in (-hx, hx) for y in (-hy, hy) for z in (-hz, hz)])
            xy = (box @ R.T + c)[:, :2]
            ax.add_patch(plt.Polygon(xy[ConvexHull(xy).vertices], **style))
    return len(specs)


def _tracking(ax: Any, plan: PlanFile) -> None:
    d = plan.data
    t, y, yd = d["path/t"], d["path/y"], d["path/y_desired"]
    labels = plan.dataset_attrs["path/y"].get("labels", [str(i) for i in range(y.shape[1])])
    for i in range(y.shape[1]):
        (line,) = ax.plot(t, y[:, i], label=f"{labels[i]}")
        ax.plot(t, yd[:, i], "--", color=line.get_color(), lw=1)
    ax2 = ax.twinx()
    ax2.semilogy(t, np.maximum(d["path/task_error"], tolerances.LOG_PLOT_FLOOR), "k:", lw=0.8)
    ax2.set_ylabel("task error [m | rad]")
    ax.set_title("task tracking (dashed: desired)")
    ax.set_xlabel("t [s]")
    ax.legend(fontsize=7)


def _deviation(ax: Any, plan: PlanFile) -> None:
    """Each tolerated component's deviation against its bounds (metres, and radians on a second
    axis where both kinds are tolerated), the samples a bound holds dotted."""
    d, a = plan.data, plan.group_attrs.get("path", {})
    t, dev = d["path/t"], d["path/deviation"]
    held = np.flatnonzero([bool(s) for s in d["path/tolerance_active"]])
    names = [str(n) for n in plan.dataset_attrs["path/deviation"].get("labels", [])]
    angle = [n in ("about_axis", "cone") for n in names]
    rad = ax.twinx() if any(angle) and not all(angle) else ax
    for j, name in enumerate(names):
        axis = rad if angle[j] else ax
        (line,) = axis.plot(t, dev[:, j], label=name)
        for bound in (float(a["tolerance_lower"][j]), float(a["tolerance_upper"][j])):
            if np.isfinite(bound):
                axis.axhline(bound, color=line.get_color(), ls="--", lw=0.8)
        if len(held):
            axis.plot(t[held], dev[held, j], ".", color=line.get_color(), ms=3)
    ax.set_ylabel("angle deviation [rad]" if all(angle) else "position deviation [m]")
    handles, labels = ax.get_legend_handles_labels()
    if rad is not ax:
        rad.set_ylabel("angle deviation [rad]")
        more = rad.get_legend_handles_labels()
        handles, labels = handles + more[0], labels + more[1]
    ax.set_title("tolerance region: deviation and bounds (dashed; dots: a bound holds)")
    ax.set_xlabel("t [s]")
    ax.legend(handles, labels, fontsize=7)


def _kinematic_function(ax: Any, plan: PlanFile) -> None:
    d = plan.data
    t, phi = d["path/t"], d["path/phi"]
    plabels = plan.dataset_attrs["path/phi"].get("labels", [])
    for i in range(phi.shape[1]):
        ax.plot(t, phi[:, i], label=plabels[i] if i < len(plabels) else f"phi{i + 1}")
    fb = d.get("solver/fallback_samples", np.zeros(0, dtype=int))
    if len(fb):
        ax.plot(t[fb], np.zeros(len(fb)), "rx", ms=4, label="fallback samples")
    ax.set_title("kinematic function along the path")
    ax.set_xlabel("t [s]")
    ax.legend(fontsize=7, loc="upper left")
    if "path/clearance" in d:  # the smallest clearance along the path, on its own axis
        cl = ax.twinx()
        cl.plot(t, d["path/clearance"], color="tab:red", lw=1.2, label="smallest clearance")
        margin = _plan_obstacles(plan)[2]
        cl.axhline(margin, color="tab:red", ls="--", lw=0.8, label=f"margin {margin:g} m")
        held = np.flatnonzero(d.get("path/held_by_obstacle", np.zeros(0)))
        if len(held):
            cl.plot(t[held], d["path/clearance"][held], "r.", ms=3, label="held by an obstacle")
        cl.set_ylabel("clearance [m]", color="tab:red")
        cl.legend(fontsize=7, loc="upper right")


def _joints(ax: Any, plan: PlanFile) -> None:
    ax.plot(plan.data["path/t"], np.degrees(plan.data["path/theta"]))
    ax.set_title(f"joint angles theta ({plan.attrs['joint_coordinates']})")
    ax.set_xlabel("t [s] (path time)")
    ax.set_ylabel("deg")
    ax.legend(plan.attrs["joint_names"], fontsize=6, ncol=2)


def _limits(ax: Any, plan: PlanFile) -> None:
    """Velocity and torque use against their limits along the timed trajectory."""
    d = plan.data
    tt = d["trajectory/t"]
    if not len(tt):
        ax.text(0.5, 0.5, "no timing", ha="center", va="center", transform=ax.transAxes)
        ax.set_title("joint velocity and torque")
        return
    n = d["trajectory/qd"].shape[1]
    vl = d.get("trajectory/velocity_limit", np.full(n, np.inf))
    tl = d.get("trajectory/torque_limit", np.full(n, np.inf))
    for j in range(n):
        (line,) = ax.plot(tt, d["trajectory/qd"][:, j] / vl[j], lw=1)
        if np.isfinite(tl[j]):
            ax.plot(tt, d["trajectory/tau"][:, j] / tl[j], "--", color=line.get_color(), lw=1)
    ax.axhline(1, color="k", lw=0.8)
    ax.axhline(-1, color="k", lw=0.8)
    ax.set_title("qd / limit (solid), tau / limit (dashed)")
    ax.set_xlabel("t [s] (timed trajectory)")
    _segments(ax, plan)


def _segments(ax: Any, plan: PlanFile) -> None:
    """A program's segments as shaded spans of the timed trajectory, each named at its top."""
    from planner.io.planfile import program_table

    tt = plan.data["trajectory/t"]
    for i, row in enumerate(program_table(plan)):
        if row["trajectory_first"] < 0:
            continue
        t0, t1 = float(tt[row["trajectory_first"]]), float(tt[row["trajectory_last"]])
        ax.axvspan(t0, t1, color=f"C{i % 10}", alpha=0.12 if row["kind"] != "joint" else 0.05, lw=0)
        ax.text(0.5 * (t0 + t1), 1.0, row["name"], rotation=90, fontsize=6, ha="center", va="top",
                transform=ax.get_xaxis_transform())


def _path_speed(ax: Any, plan: PlanFile) -> None:
    """The task frame's speed against its limit and the feed (where the plan has a frame
    speed limit or a feed), else TOPP-RA's path speed profile, or the criteria along the path
    without timing."""
    d = plan.data
    ta = plan.group_attrs.get("trajectory", {})
    if "trajectory/tcp_speed" in d and len(d["trajectory/tcp_speed"]) and \
            ("tcp_speed_limit" in ta or "feed_limit" in ta):
        ax.plot(d["trajectory/t"], d["trajectory/tcp_speed"], label="TCP speed")
        for key, label, style in (("tcp_speed_limit", "limit", "--"), ("feed_limit", "feed", ":")):
            if key in ta:
                ax.axhline(float(ta[key]), color="red" if key == "tcp_speed_limit" else "green", ls=style,
                           label=f"{label} {float(ta[key]):.4g} m/s")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("TCP speed [m/s]")
        ax.set_title(f"task frame speed (duration {ta['duration']:.3f} s, {ta.get('method', '')})")
        ax.legend(fontsize=6)
        return
    if "trajectory/grid_s" in d and len(d["trajectory/grid_s"]):
        ax.plot(d["trajectory/grid_s"], d["trajectory/grid_sd"])
        ax.set_xlabel("s")
        ax.set_ylabel("ds/dt [1/s]")
        ax.set_title(f"TOPP-RA path speed (duration {plan.group_attrs['trajectory']['duration']:.3f} s)")
        return
    crit = plan.criteria
    for name in list(crit)[:6]:
        v = crit[name]
        ax.plot(d["path/t"], v / (np.abs(v).max() or 1), label=name)
    ax.set_title("criteria along the path (normalised)")
    ax.legend(fontsize=6)
