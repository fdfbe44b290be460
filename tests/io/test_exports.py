"""Execution exports (CSV, JSON, ROS 2 bag) and the 3-D viewer page ."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from cli.main import cli
from planner.io.exporters import export_plan
from planner.io.planfile import read_plan
from tests.helpers import PATENT


def invoke(*args) -> tuple[int, str]:
    res = CliRunner().invoke(cli, list(map(str, args)))
    out = res.output + (res.stderr if res.stderr_bytes is not None else "")
    assert "Traceback" not in out, out
    return res.exit_code, out


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("plan")
    task = folder / "task.yaml"
    task.write_text((PATENT / "case_3_2_gravity.yaml").read_text().replace("samples: 200", "samples: 60")
                    .replace("output: ../../results/patent/case_3_2_gravity.h5", ""))
    out = folder / "p.h5"
    code, text = invoke("plan", task, "-o", out)
    assert code == 0, text
    return out


def _trajectory(plan: Path) -> np.ndarray:
    d = read_plan(plan).data
    return np.column_stack([d["trajectory/t"], d["trajectory/q"], d["trajectory/qd"], d["trajectory/qdd"],
                            d["trajectory/tau"], d["trajectory/tcp_speed"]])


def test_csv_round_trip(plan_file, tmp_path):
    out = tmp_path / "p.csv"
    code, text = invoke("export", plan_file, "-o", out)
    assert code == 0, text
    with out.open() as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["t"] + [f"{k}.q{j}" for k in ("q", "qd", "qdd", "tau") for j in (1, 2, 3)] + ["tcp_speed"]
    np.testing.assert_allclose(np.array(rows[1:], dtype=float), _trajectory(plan_file), rtol=0, atol=1e-9)


def test_json_round_trip_with_metadata(plan_file, tmp_path):
    out = export_plan(plan_file, tmp_path / "p.json")
    doc = json.loads(out.read_text())
    assert doc["format"] == "redplan-export" and doc["robot"] == "planar3r" and doc["joint_names"] == ["q1", "q2", "q3"]
    assert doc["status"] in ("optimal", "fallback") and "torque" in doc["limits"] and "planar3r" in doc["task"]
    traj = _trajectory(plan_file)
    np.testing.assert_allclose(doc["trajectory"]["t"], traj[:, 0], atol=1e-9)
    np.testing.assert_allclose(doc["trajectory"]["tau"], traj[:, 10:13], atol=1e-9)
    np.testing.assert_allclose(doc["trajectory"]["tcp_speed"], traj[:, 13], atol=1e-9)


def test_ros2_bag_read_back_by_rosbags(plan_file, tmp_path):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    out = tmp_path / "bag"
    code, text = invoke("export", plan_file, "-o", out, "--format", "ros2-bag")
    assert code == 0, text
    ts = get_typestore(Stores.ROS2_HUMBLE)
    traj = _trajectory(plan_file)
    with Reader(out) as reader:
        assert "storage_identifier: mcap" in (out / "metadata.yaml").read_text()
        topics = {c.topic: c for c in reader.connections}
        assert topics["/joint_trajectory"].msgtype == "trajectory_msgs/msg/JointTrajectory"
        assert topics["/joint_states"].msgcount == len(traj)
        states, stamps = [], []
        for con, _, raw in reader.messages():
            msg = ts.deserialize_cdr(raw, con.msgtype)
            if con.topic == "/joint_trajectory":
                assert list(msg.joint_names) == ["q1", "q2", "q3"]
                assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (0, 0)  # start on receipt
                first = msg.points[0].time_from_start
                assert (first.sec, first.nanosec) == (0, 0)
                got = np.array([[p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec, *p.positions,
                                 *p.velocities, *p.accelerations, *p.effort] for p in msg.points])
                np.testing.assert_allclose(got, traj, rtol=0, atol=1e-9)
            else:
                states.append([*msg.position, *msg.velocity, *msg.effort])
                stamps.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)  # integer ns
    np.testing.assert_allclose(np.array(states), np.hstack([traj[:, 1:7], traj[:, 10:]]), atol=1e-9)
    np.testing.assert_allclose((np.array(stamps) - stamps[0]) * 1e-9, traj[:, 0], atol=1e-9)
    # an earlier export is replaced; a folder that is not one is not
    assert invoke("export", plan_file, "-o", out, "--format", "ros2-bag")[0] == 0
    other = tmp_path / "notabag"
    other.mkdir()
    (other / "keep.txt").write_text("x")
    code, text = invoke("export", plan_file, "-o", other, "--format", "ros2-bag")
    assert code == 2 and "not an earlier ros2-bag export" in text and (other / "keep.txt").exists()


@pytest.mark.parametrize("args,says", [
    (["-o", "x.txt"], "--format"),
    (["-o", "x.csv", "--format", "yaml"], "ros2-bag"),
])
def test_bad_export_arguments_name_the_field(plan_file, tmp_path, args, says):
    args = [str(tmp_path / a) if a.startswith("x.") else a for a in args]
    code, text = invoke("export", plan_file, *args)
    assert code == 2 and says in text
    assert not list(tmp_path.iterdir())


def test_export_refuses_what_is_not_a_plan_or_not_an_export(plan_file, tmp_path):
    notes = tmp_path / "notes.csv"
    notes.write_text("my spreadsheet\n")
    code, text = invoke("export", plan_file, "-o", notes)
    assert code == 2 and "not an earlier csv export" in text and notes.read_text() == "my spreadsheet\n"
    code, text = invoke("export", notes, "-o", tmp_path / "out.csv")
    assert code == 2 and "PLAN" in text and not (tmp_path / "out.csv").exists()


def test_batch_exports_next_to_each_plan(tmp_path):
    task = tmp_path / "t.yaml"
    task.write_text((PATENT / "case_3_3_inertia.yaml").read_text().replace("samples: 200", "samples: 20")
                    .replace("output: ../../results/patent/case_3_3_inertia.h5", ""))
    code, text = invoke("batch", task, "-o", tmp_path / "b", "--workers", "1", "--export", "csv")
    assert code == 0, text
    assert (tmp_path / "b" / "t__as_written.csv").read_text().startswith("t,q.q1")


def test_the_viewer_page_is_self_contained(plan_file, tmp_path):
    out = tmp_path / "p.html"
    code, text = invoke("view", plan_file, "-o", out)
    assert code == 0, text
    html = out.read_text()
    assert "MeshCat.Viewer" in html and "handle_command_bytearray" in html
    # nothing is loaded from elsewhere: no external script, stylesheet, image or fetch
    for pattern in ('src="http', "src='http", 'href="http', "fetch(\"http", "import(\"http"):
        assert pattern not in html


def test_the_viewer_replaces_its_own_pages_only(plan_file, tmp_path):
    page = tmp_path / "p.html"
    assert invoke("view", plan_file, "-o", page)[0] == 0
    assert invoke("view", plan_file, "-o", page)[0] == 0  # an earlier page
    mine = tmp_path / "mine.html"
    mine.write_text("<html>my notes</html>")
    code, text = invoke("view", plan_file, "-o", mine)
    assert code == 2 and "not a redplan view page" in text and mine.read_text() == "<html>my notes</html>"
    code, text = invoke("view", plan_file, "-o", tmp_path / "p.png")
    assert code == 2 and ".html" in text


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


def _render(page: Path, tmp_path: Path) -> tuple[np.ndarray, list[str]]:
    """Headless Debian chromium: the screenshot of `page` and the URLs the page itself asked for
    (the browser's own background requests, "not an origin", do not count; every URL fails
    anyway: the proxy is a closed port)."""
    from matplotlib.image import imread

    shot, netlog = tmp_path / f"{page.stem}.png", tmp_path / f"{page.stem}.net.json"
    browser = _chromium()
    assert browser is not None, "CI installs Debian's chromium"
    subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                    "--disable-background-networking", "--disable-component-update", "--disable-sync",
                    f"--user-data-dir={tmp_path / ('profile-' + page.stem)}", "--proxy-server=http://127.0.0.1:9",
                    "--window-size=800,600", "--virtual-time-budget=8000", f"--screenshot={shot}",
                    f"--log-net-log={netlog}", page.as_uri()], check=True, capture_output=True, timeout=120)
    log = json.loads(netlog.read_text())
    start = log["constants"]["logEventTypes"]["URL_REQUEST_START_JOB"]
    jobs = [e.get("params", {}) for e in log["events"] if e["type"] == start]
    asked = [p["url"] for p in jobs if "url" in p and p.get("initiator") != "not an origin"
             and not p["url"].startswith(("file:", "data:", "blob:"))]
    return imread(shot)[..., :3], asked


needs_chromium = pytest.mark.skipif(_chromium() is None and not os.environ.get("CI"),
                                    reason="Debian's chromium is not installed")


@needs_chromium
def test_the_network_check_sees_a_page_that_fetches(tmp_path):
    page = tmp_path / "leaky.html"
    page.write_text('<html><body><img src="http://example.invalid/x.png"></body></html>')
    _, asked = _render(page, tmp_path)
    assert any("example.invalid" in u for u in asked)


@needs_chromium
def test_the_viewer_page_shows_the_robot_in_a_headless_browser_with_no_network(plan_file, tmp_path):
    """Rendered by a real browser from disk: the screenshot is not a blank canvas (the robot's
    links are drawn), and the page asks the network for nothing."""
    page = tmp_path / "p.html"
    assert invoke("view", plan_file, "-o", page)[0] == 0
    img, asked = _render(page, tmp_path)
    # the sky and the floor are smooth gradients; the robot adds pixels far from their row's colour
    off_background = np.abs(img - np.median(img, axis=1, keepdims=True)).max(axis=2) > 0.15
    assert off_background.mean() > 0.002, "the page shows no robot"
    assert asked == []


MIXED_UV_OBJ = """mtllib link.mtl
o cube
v -0.05 -0.05 0
v 0.05 -0.05 0
v 0.05 0.05 0
v -0.05 0.05 0
v -0.05 -0.05 0.3
v 0.05 -0.05 0.3
v 0.05 0.05 0.3
v -0.05 0.05 0.3
vt 0 0
vt 1 0
vt 1 1
vn 0 0 1
o textured
usemtl white
f 5/1/1 6/2/1 7/3/1
f 5/1/1 7/3/1 8/1/1
o plain
usemtl grey
f 1//1 2//1 6//1
f 1//1 6//1 5//1
f 2 3 7
f 2 7 6
f 3 4 8
f 3 8 7
f 4 1 5
f 4 5 8
"""


@needs_chromium
def test_a_robot_whose_obj_mixes_textured_and_plain_groups_is_drawn(tmp_path):
    """three.js cannot merge an OBJ's objects where some have texture coordinates and others not
    (the pybullet Panda's hand and wrist meshes: its page drew nothing). The page's copies of
    the meshes leave texture coordinates out, and the robot is drawn."""
    (tmp_path / "link.obj").write_text(MIXED_UV_OBJ)
    (tmp_path / "link.mtl").write_text("newmtl white\nKd 0.9 0.9 0.9\nnewmtl grey\nKd 0.5 0.5 0.5\n")
    _three_link_arm(tmp_path, ('<mesh filename="link.obj"/>',) * 3)
    assert invoke("plan", tmp_path / "t.yaml", "-o", tmp_path / "p.h5")[0] == 0
    page = tmp_path / "p.html"
    assert invoke("view", tmp_path / "p.h5", "-o", page)[0] == 0
    img, _ = _render(page, tmp_path)
    off_background = np.abs(img - np.median(img, axis=1, keepdims=True)).max(axis=2) > 0.15
    assert off_background.mean() > 0.002, "the page shows no robot"


CRAFTED_DAE = """<?xml version="1.0" encoding="utf-8"?>
<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">
  <asset><unit name="meter" meter="1"/><up_axis>Z_UP</up_axis></asset>
  <library_images><image id="a"><init_from>/etc/passwd</init_from></image>
    <image id="b"><init_from>{secret}</init_from></image></library_images>
  <library_geometries><geometry id="g"><mesh>
    <source id="p"><float_array id="pa" count="12">0 0 0 0.1 0 0 0 0.1 0 0 0 0.3</float_array>
      <technique_common><accessor source="#pa" count="4" stride="3"><param name="X" type="float"/>
        <param name="Y" type="float"/><param name="Z" type="float"/></accessor></technique_common></source>
    <vertices id="v"><input semantic="POSITION" source="#p"/></vertices>
    <triangles count="4"><input semantic="VERTEX" source="#v" offset="0"/><p>0 2 1 0 1 3 0 3 2 1 2 3</p></triangles>
  </mesh></geometry></library_geometries>
  <library_visual_scenes><visual_scene id="s"><node id="n"><instance_geometry url="#g"/></node></visual_scene>
  </library_visual_scenes><scene><instance_visual_scene url="#s"/></scene>
</COLLADA>
"""


def _page_bytes(page: Path) -> bytes:
    """Everything the page's commands carry, decoded from their base64."""
    import base64
    import re

    return b"".join(base64.b64decode(m) for m in re.findall(r"atob\('([^']*)'\)", page.read_text()))


def test_the_page_embeds_only_triangles_never_a_file_a_mesh_names(tmp_path):
    """A robot whose COLLADA mesh names /etc/passwd and a private file as its textures, whose OBJ
    names a material file with that file as its map, and whose STL is in millimetres (scale
    0.001): the page carries none of those files' bytes (raw or base64), draws every link from
    its loaded triangles, at the file's scale."""
    import base64

    import pinocchio as pin

    from planner.io.viewer import _page_meshes
    from planner.model.robotfile import file_geometry
    from planner.task.load import load_problem

    secret = tmp_path / "secret.txt"
    secret.write_text("PRIVATE-KEY-0123456789-do-not-share\n" * 20)
    (tmp_path / "a.dae").write_text(CRAFTED_DAE.format(secret=secret))
    (tmp_path / "b.mtl").write_text(f"newmtl m\nKd 0.5 0.5 0.5\nmap_Kd {secret}\n")
    (tmp_path / "b.obj").write_text("mtllib b.mtl\nusemtl m\n" + MIXED_UV_OBJ.split("o textured")[0]
                                    + "f 1 2 6\nf 1 6 5\nf 2 3 7\nf 2 7 6\n")
    _stl_mm(tmp_path / "c.stl")
    meshes = ('<mesh filename="a.dae"/>', '<mesh filename="b.obj"/>',
              '<mesh filename="c.stl" scale="0.001 0.001 0.001"/>')
    _three_link_arm(tmp_path, meshes)
    assert invoke("plan", tmp_path / "t.yaml", "-o", tmp_path / "p.h5")[0] == 0
    page = tmp_path / "p.html"
    assert invoke("view", tmp_path / "p.h5", "-o", page)[0] == 0
    carried = _page_bytes(page) + page.read_bytes()
    for private in (secret.read_bytes(), Path("/etc/passwd").read_bytes()[:64]):
        assert private[:32] not in carried and base64.b64encode(private)[:32] not in carried
    assert b"_meshfile" not in _page_bytes(page)  # no mesh file's text or bytes: triangles only
    pr = load_problem(tmp_path / "t.yaml")
    geom = _page_meshes(file_geometry(pr.robot, pin.GeometryType.VISUAL))
    assert [o.meshPath for o in geom.geometryObjects] == ["", "", ""]
    assert all(np.array_equal(o.meshScale, np.ones(3)) for o in geom.geometryObjects)
    extent = np.ptp(np.asarray(geom.geometryObjects[2].geometry.vertices()), axis=0)
    np.testing.assert_allclose(extent, [0.1, 0.1, 0.3], rtol=1e-6)  # 100 x 100 x 300 mm


def _stl_mm(path: Path) -> None:
    """A binary STL of a 100 x 100 x 300 mm box, in millimetres."""
    import itertools

    corners = np.array(list(itertools.product([0, 100], [0, 100], [0, 300])), dtype=np.float32)
    faces = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1), (2, 3, 7), (2, 7, 6),
             (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)]
    rec = np.zeros(len(faces), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["v"] = corners[np.array(faces)]
    path.write_bytes(b"\0" * 80 + np.uint32(len(faces)).tobytes() + rec.tobytes())


def _three_link_arm(folder: Path, visuals: tuple[str, str, str]) -> None:
    """arm.urdf (three revolute joints, link i drawn by visuals[i]) and a 20-sample task t.yaml."""
    joints, links = [], ['<link name="base"/>']
    for i, (axis, mesh) in enumerate(zip(("0 0 1", "0 1 0", "0 1 0"), visuals, strict=True), start=1):
        links.append(f'<link name="l{i}"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" '
                     f'ixy="0" ixz="0" iyz="0"/></inertial><visual><geometry>{mesh}</geometry></visual></link>')
        joints.append(f'<joint name="j{i}" type="revolute"><parent link="{"base" if i == 1 else f"l{i - 1}"}"/>'
                      f'<child link="l{i}"/><origin xyz="0 0 {0 if i == 1 else 0.3}"/><axis xyz="{axis}"/>'
                      '<limit lower="-2.9" upper="2.9" effort="10" velocity="2"/></joint>')
    (folder / "arm.urdf").write_text('<robot name="arm">' + "".join(links + joints) + "</robot>")
    task = {"robot": {"model": "arm.urdf", "tool": {"parent": "l3", "position": [0, 0, 0.3]}},
            "path": {"coordinates": ["x", "z"], "time": [0, 1], "samples": 20,
                     "line": {"start": [0.3, 0.4], "end": [0.35, 0.4]}},
            "initial": "optimal", "redundancy": {"tasks": [{"criterion": "manipulability"}]},
            "timing": {"acceleration_limit": [5, 5, 5]}}
    (folder / "t.yaml").write_text(yaml.safe_dump(task))


def test_a_killed_bag_export_leaves_no_work_folder_for_the_next(plan_file, tmp_path):
    """SIGKILL during a bag export leaves its hidden work folder; the next export to the same
    destination removes it (its process is gone)."""
    import subprocess
    import sys

    out = tmp_path / "bag"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    stale = tmp_path / f".bag.{int(dead.stdout)}.abcd"
    (stale / "bag").mkdir(parents=True)
    (tmp_path / ".bag.notapid").mkdir()  # not ours: kept
    code, text = invoke("export", plan_file, "-o", out, "--format", "ros2-bag")
    assert code == 0, text
    assert not stale.exists() and (tmp_path / ".bag.notapid").exists()
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".bag")) == [".bag.notapid"]


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("args", [["export", "{plan}", "-o", "{out}/t.csv"],
                                  ["export", "{plan}", "-o", "{out}/t.json"],
                                  ["export", "{plan}", "-o", "{out}/bag", "--format", "ros2-bag"],
                                  ["view", "{plan}", "-o", "{out}/p.html"],
                                  ["plot", "{plan}", "-o", "{out}/p.png"]],
                         ids=["csv", "json", "bag", "view", "plot"])
def test_a_file_size_limit_is_exit_2_and_keeps_the_earlier_file(plan_file, tmp_path, args):
    """ulimit -f stops the write: exit 2 naming the destination, the earlier output byte for
    byte as it was, no temporary or work folder left beside it."""
    import resource
    import sys

    out = tmp_path / "out"
    argv = [a.format(plan=plan_file, out=out) for a in args]
    assert invoke(*argv)[0] == 0
    before = _snapshot(out)

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (2_000, 2_000))

    proc = subprocess.run([sys.executable, "-m", "cli.entry", *argv], preexec_fn=limit, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert "cannot write" in proc.stderr and "--output" in proc.stderr and "Traceback" not in proc.stderr
    assert _snapshot(out) == before and not [p for p in out.iterdir() if p.name.startswith(".")]


def test_ctrl_c_while_the_command_is_imported_is_exit_130(plan_file, tmp_path):
    """SIGINT that arrives while `redplan`'s modules are imported (the first half second of every
    command) ends the command with exit 130 and one line, not a traceback from inside an import."""
    import sys

    script = ("import builtins, os, signal, sys\n"
              "real = builtins.__import__\n"
              "def hook(name, *a, **k):\n"
              "    if name == 'cli.main':\n"
              "        os.kill(os.getpid(), signal.SIGINT)\n"
              "    return real(name, *a, **k)\n"
              "builtins.__import__ = hook\n"
              f"sys.argv = ['redplan', 'export', {str(plan_file)!r}, '-o', {str(tmp_path / 't.csv')!r}]\n"
              "from cli.entry import main\n"
              "main()\n")
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 130, proc.stderr
    assert proc.stderr.strip() == "error: interrupted; no file was written or replaced"
    assert not list(tmp_path.iterdir())
