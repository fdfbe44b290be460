"""`redplan view`: a plan as one self-contained HTML page.

The page is MeshCat's viewer (three.js, shipped inside the `meshcat` package as
`main.min.js`) with the scene embedded: the robot's visual meshes loaded by
Pinocchio's `MeshcatVisualizer` (built-in planar arms: a cylinder per link), the
end-effector path as a line, and the timed trajectory as a MeshCat animation
(play/pause and a time slider in the viewer's controls, camera orbit with the
mouse). Nothing is fetched when it opens: the script and every mesh are inside.

MeshCat normally streams commands to a server process; here a recording window
keeps them in MeshCat's own scene tree and writes the page the server's static
export would write, so no server, socket or network is involved.
"""

from __future__ import annotations

import base64
import contextlib
import itertools
import logging
import types
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from planner.errors import OutputError, shown
from planner.io.destination import check_destination, written
from planner.io.planfile import PlanFile, read_plan
from planner.model.collision import planar_link_geometry
from planner.model.robotfile import file_geometry
from planner.model.robots import Robot

GENERATOR = "redplan view"  # the page's marker: an existing page is replaced only when it has it
MAX_FRAMES = 400  # animation frames (the trajectory is resampled to at most this many)
ROBOT_NODE = "robot"
log = logging.getLogger(__name__)

LINK_RADIUS = 0.05  # m, the built-in planar arms' links


class RecordingWindow:
    """A MeshCat window that keeps the scene instead of sending it to a server."""

    def __init__(self) -> None:
        from meshcat.servers.tree import SceneTree

        self.tree = SceneTree()

    def send(self, command: Any) -> None:
        import umsgpack
        from meshcat.servers.tree import find_node

        data = command.lower()
        node = find_node(self.tree, [p for p in data["path"].split("/") if p])
        packed = umsgpack.packb(data)
        kind = data["type"]
        if kind == "set_object":
            node.object, node.properties = packed, []
        elif kind == "set_transform":
            node.transform = packed
        elif kind == "set_property":
            node.properties.append(packed)
        elif kind == "set_animation":
            node.animation = packed

    def commands(self) -> Iterator[bytes]:
        from meshcat.servers.tree import walk

        for node in walk(self.tree):
            yield from [b for b in (node.object, *node.properties, node.transform, node.animation) if b]

    def html(self, title: str) -> str:
        from meshcat.servers.zmqserver import VIEWER_ROOT

        script = (Path(VIEWER_ROOT) / "main.min.js").read_text()
        calls = "\n".join(
            "viewer.handle_command_bytearray(Uint8Array.from(atob('"
            + base64.b64encode(c).decode() + "'), ch => ch.charCodeAt(0)));" for c in self.commands())
        return _PAGE.format(title=title.replace("<", "&lt;"), script=script, commands=calls, generator=GENERATOR)


_PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><meta name="generator" content="{generator}"><title>{title}</title>
<style>body {{ margin: 0; }} #meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#title {{ position: absolute; left: 8px; bottom: 8px; font: 13px sans-serif; color: #333; }}</style></head>
<body>
<div id="meshcat-pane"></div>
<div id="title">{title}</div>
<script>{script}</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
{commands}
</script>
</body>
</html>
"""


def _geometry(robot: Robot) -> pin.GeometryModel:
    """The robot's visual geometry: its URDF's (locked joints removed as its model was), or a
    cylinder per link of a built-in planar arm."""
    if robot.source is None:
        return _planar_links(robot)
    return file_geometry(robot, pin.GeometryType.VISUAL)


def _planar_links(robot: Robot) -> pin.GeometryModel:
    import coal

    geom = planar_link_geometry(robot, lambda length: coal.Cylinder(LINK_RADIUS, length))
    for jid, obj in enumerate(geom.geometryObjects, start=1):
        obj.meshColor = np.array([0.2 + 0.2 * (jid % 3), 0.45, 0.8, 1.0])
    return geom


def _frames(plan: PlanFile) -> tuple[np.ndarray, np.ndarray, float]:
    """Model configurations of the animation frames, their times and the frame rate."""
    d = plan.data
    t, Q = d["trajectory/t"], d["trajectory/q"]
    if not len(t):  # no timing: the path at one sample per frame over its own time
        t, Q = d["path/t"] - d["path/t"][0], d["path/q"]
    count = min(len(t), MAX_FRAMES)
    times = np.linspace(t[0], t[-1], count) if count > 1 else t[:1]
    frames = np.column_stack([np.interp(times, t, Q[:, j]) for j in range(Q.shape[1])])
    rate = (count - 1) / (times[-1] - times[0]) if count > 1 and times[-1] > times[0] else 30.0
    return frames, times, float(rate)


def view_plan(plan_path: str | Path, out: str | Path, *, force: bool = False) -> Path:
    """Write the 3-D page of the plan file at `plan_path` to `out` (.html); returns `out`. An
    existing file there is replaced only when it is an earlier page (or with `force`)."""
    out = Path(out)
    check_destination(out, kind="file", protect=[Path(plan_path)], field="--output")
    if out.is_file() and not force and not _is_page(out):
        raise OutputError(f"{shown(str(out))} exists and is not a redplan view page; it is not replaced "
                          "(delete it, choose another name, or pass --force)", field="--output")
    with _stable_ids():
        return _view_plan(plan_path, out)


def _is_page(path: Path) -> bool:
    try:
        with path.open(encoding="utf-8", errors="replace") as f:
            return f'content="{GENERATOR}"' in f.read(300)
    except OSError:
        return False


@contextlib.contextmanager
def _stable_ids() -> Iterator[None]:
    """MeshCat names every geometry and material by a fresh uuid1; numbered ones instead make
    the page of the same plan the same bytes every time (no churn in results/)."""
    import meshcat.geometry as mg

    counter = itertools.count(1)
    original = mg.uuid
    mg.uuid = types.SimpleNamespace(uuid1=lambda: uuid.UUID(int=next(counter)))  # type: ignore[assignment]
    try:
        yield
    finally:
        mg.uuid = original


def _view_plan(plan_path: str | Path, out: Path) -> Path:
    if out.suffix.lower() not in (".html", ".htm"):
        raise OutputError(f"the viewer page must end in .html, got {shown(str(out))}", field="--output")
    check_destination(out, kind="file", protect=[Path(plan_path)], field="--output")
    plan = read_plan(plan_path)
    robot, task = _robot_of(plan)
    return _write_page(plan, robot, task, _page_meshes(_geometry(robot)), out)


def _page_meshes(geom: pin.GeometryModel) -> pin.GeometryModel:
    """The geometry as the page embeds it: files that are not mesh data left out, and every mesh
    drawn from the triangles already loaded for the model (pinocchio's MeshcatVisualizer does so
    for a geometry object without a mesh file; the vertices carry the file's scale, so
    `meshScale` becomes one). The page thus holds binary triangles only: about a third of the
    size of OBJ or COLLADA text, no texture coordinates (three.js cannot merge an OBJ's groups
    where some have them and others not, and draws nothing), no COLLADA up-axis left to
    interpret (three.js misplaced parts of the UR5), and no file a mesh names (textures, material
    files: a crafted robot file may name any file of the disk). Meshes show the robot file's
    material colours."""
    import coal

    for name in _not_meshes(geom):
        geom.removeGeometryObject(name)
    for obj in geom.geometryObjects:
        if obj.meshPath and isinstance(obj.geometry, coal.BVHModelBase):
            obj.meshPath = ""
            obj.meshScale = np.ones(3)
    return geom


def _not_meshes(geom: pin.GeometryModel) -> list[str]:
    """The geometry objects whose file is not mesh data of a known format (a crafted robot file
    may name any file): left out of the page, which embeds the files it draws, with a warning."""
    from planner.errors import InputError
    from planner.model.meshes import check_mesh_file

    out = []
    for obj in geom.geometryObjects:
        path = Path(obj.meshPath) if obj.meshPath else None
        if path is None or not path.exists():  # a primitive shape
            continue
        try:
            check_mesh_file(path, "robot.model")
        except InputError as exc:
            log.warning("the page leaves out %s: %s", obj.name, exc.message)
            out.append(obj.name)
    return out


def _write_page(plan: PlanFile, robot: Robot, task: Any, geom: pin.GeometryModel, out: Path) -> Path:
    import meshcat
    import meshcat.geometry as g
    from meshcat.animation import Animation
    from pinocchio.visualize import MeshcatVisualizer

    for ob in _obstacles(task, plan):  # static: attached to the world, drawn in red
        obj = pin.GeometryObject(f"obstacle_{ob.name}", 0, ob.placement, ob.shape)
        obj.meshColor = np.array([0.85, 0.2, 0.15, 0.8])
        geom.addGeometryObject(obj)
    window = RecordingWindow()
    vis = meshcat.Visualizer(window=window)
    viz = MeshcatVisualizer(robot.model, geom, geom)
    viz.initViewer(viewer=vis)
    viz.loadViewerModel(rootNodeName=ROBOT_NODE)
    if "program/name" in plan.data:
        _segment_lines(vis, plan, robot)
    else:
        tip = plan["path/link_points"][:, -1, :]
        vis["path"].set_object(g.Line(g.PointsGeometry(tip.T.astype(np.float32)),
                                      g.LineBasicMaterial(color=0x222222)))
    frames, _, rate = _frames(plan)
    data, gdata = robot.model.createData(), geom.createData()
    names = [viz.getViewerNodeName(o, pin.GeometryType.VISUAL) for o in geom.geometryObjects]
    scales = [np.diag([*o.meshScale, 1.0]) for o in geom.geometryObjects]  # a mesh file's own scale
    anim = Animation(default_framerate=rate)
    for i, q in enumerate(frames):
        pin.forwardKinematics(robot.model, data, robot.pin_q(q))
        pin.updateGeometryPlacements(robot.model, data, geom, gdata)
        with anim.at_frame(vis, i) as frame:
            for name, M, S in zip(names, gdata.oMg, scales, strict=True):
                frame[name].set_transform(M.homogeneous @ S)
        if i == 0:
            for name, M, S in zip(names, gdata.oMg, scales, strict=True):
                vis[name].set_transform(M.homogeneous @ S)
    vis.set_animation(anim, play=False)
    points = plan["path/link_points"].reshape(-1, 3)
    if robot.source is None:  # a built-in planar arm moves in the vertical x-y plane: y up on screen
        up = pin.utils.rotate("x", np.pi / 2)
        for node in (ROBOT_NODE, "path"):
            vis[node].set_transform(pin.SE3(up, np.zeros(3)).homogeneous)
        points = points @ up.T
    _camera(vis, points)
    title = f"{plan.attrs.get('name', '')} - {plan.attrs['robot']} ({plan.attrs['status']})"
    with written(out, "--output") as tmp:
        tmp.write_text(window.html(title))
    return out


SEGMENT_COLOURS = (0x1F77B4, 0xFF7F0E, 0x2CA02C, 0xD62728, 0x9467BD, 0x8C564B, 0xE377C2, 0x7F7F7F, 0xBCBD22,
                   0x17BECF)  # matplotlib's tab10, in turn per segment
SEGMENT_POINTS = 200  # the most points of one segment's line


def _segment_lines(vis: Any, plan: PlanFile, robot: Robot) -> None:
    """A program's task-frame path along its trajectory, one line per segment in its colour
    (`path/<segment name>`), joint moves dashed in the viewer's legend sense: thinner lines."""
    import meshcat.geometry as g

    from planner.io.planfile import program_table

    q = plan["trajectory/q"]
    if not len(q):
        q = plan["path/q"]
    for i, row in enumerate(program_table(plan)):
        lo, hi = row["trajectory_first"], row["trajectory_last"]
        if lo < 0:
            if row["path_first"] < 0:
                continue
            lo, hi, Q = row["path_first"], row["path_last"], plan["path/q"]
        else:
            Q = q
        idx = np.unique(np.linspace(lo, hi, min(SEGMENT_POINTS, hi - lo + 1)).round().astype(int))
        tip = np.array([robot.frame_placement(Q[k]).translation for k in idx])
        vis["path"][f"{i:02d}_{row['name']}"].set_object(
            g.Line(g.PointsGeometry(tip.T.astype(np.float32)),
                   g.LineBasicMaterial(color=SEGMENT_COLOURS[i % len(SEGMENT_COLOURS)],
                                       linewidth=1 if row["kind"] == "joint" else 3)))


def _camera(vis: Any, points: np.ndarray) -> None:
    """Look at the middle of everything the plan moves through, from the front (-y), far
    enough to see all of it; the mouse orbits from there."""
    lo, hi = np.vstack([points, np.zeros((1, 3))]).min(axis=0), points.max(axis=0)
    centre, size = 0.5 * (lo + hi), float(np.linalg.norm(hi - lo)) + 0.5
    vis["/Cameras/default"].set_transform(pin.SE3(np.eye(3), centre).homogeneous)
    # the camera's own position is in three.js axes (y up): world (x, -y, z) is (x, z, y)
    vis["/Cameras/default/rotated/<object>"].set_property("position", [0.15 * size, 0.3 * size, 0.95 * size])


def _obstacles(task: Any, plan: PlanFile) -> list[Any]:
    """The task's obstacles, mesh files relative to the task's folder (`task_dir`) as when planning."""
    from planner.task.problem import task_obstacles

    return task_obstacles(task, np.pi / 180 if task.angle_unit == "deg" else 1.0, _task_dir(plan))


def _task_dir(plan: PlanFile) -> Path:
    """Where the plan's task resolved its relative files (plans written before `task_dir`: the
    plan's own folder)."""
    return Path(str(plan.attrs.get("task_dir") or Path(str(plan.path)).resolve().parent))


def _robot_of(plan: PlanFile) -> tuple[Robot, Any]:
    """The plan's robot as its task file loaded it (model, locks, tool, coordinates; relative
    files from the task's folder, `task_dir`), and the task. A robot file that changed since
    planning (`robot_sha256`) is refused: the page would show another robot."""
    from planner.task.problem import task_robot
    from planner.task.schema import parse_task
    from planner.task.yamlsafe import load_yaml

    task = parse_task(load_yaml(plan.attrs.get("task", ""), source="the plan's task"), source="the plan's task")
    robot = task_robot(task, _task_dir(plan))
    planned = str(plan.attrs.get("robot_sha256", ""))
    if planned and robot.sha256 is not None and robot.sha256 != planned:
        raise OutputError(f"the robot file {shown(str(robot.source))} changed since {shown(str(plan.path))} was "
                          "planned (robot_sha256 differs): plan the task again", field="PLAN")
    if list(robot.joint_names) != list(plan.attrs["joint_names"]):
        raise OutputError(f"the robot {robot.name} loaded for {shown(str(plan.path))} has joints "
                          f"{robot.joint_names}, the plan {plan.attrs['joint_names']}", field="PLAN")
    return robot, task
