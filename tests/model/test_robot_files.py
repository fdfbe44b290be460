"""Robots from their own files (URDF and MJCF made here): the planned chain, locks and mimic
joints, a tool frame, soft limits, a payload, package paths, and missing or placeholder data
refused or reported instead of used."""

from __future__ import annotations

import logging

import numpy as np
import pinocchio as pin
import pytest
import yaml
from click.testing import CliRunner

from cli.main import cli
from planner.model.sources import load_robot

LINK = """  <link name="{name}">{inertial}
    <collision><origin xyz="0 0 {half}"/><geometry>{shape}</geometry></collision>
  </link>"""
INERTIAL = """
    <inertial><origin xyz="0 0 {half}"/><mass value="{mass}"/>
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>"""
JOINT = """  <joint name="{name}" type="{kind}">
    <parent link="{parent}"/><child link="{child}"/><origin xyz="0 0 {z}"/><axis xyz="{axis}"/>
    <limit lower="{lo}" upper="{hi}" effort="{effort}" velocity="{velocity}"/>{extra}
  </joint>"""


def arm_urdf(*, masses: bool = True, effort: str = "50", velocity: str = "2", lower4: str = "-2.5",
             mesh: str | None = None) -> str:
    """A 4-joint arm with a two-finger gripper (finger 2 mimics finger 1)."""
    box = '<box size="0.06 0.06 0.25"/>'
    links = [("base", box)] + [(f"link{i}", box) for i in range(1, 5)] + [("hand", '<box size="0.1 0.1 0.05"/>'),
                                                                           ("finger1", '<box size="0.01 0.01 0.04"/>'),
                                                                           ("finger2", '<box size="0.01 0.01 0.04"/>')]
    if mesh is not None:
        links[1] = ("link1", f'<mesh filename="{mesh}"/>')
    out = ['<?xml version="1.0"?>', '<robot name="arm4">']
    for name, shape in links:
        inertial = INERTIAL.format(half=0.12, mass=1.0) if masses else ""
        out.append(LINK.format(name=name, inertial=inertial, half=0.12, shape=shape))
    axes = ["0 0 1", "0 1 0", "0 1 0", "1 0 0"]
    parent = "base"
    for i in range(1, 5):
        extra = ('\n    <safety_controller soft_lower_limit="-2.8" soft_upper_limit="2.8" k_position="10" '
                 'k_velocity="1"/>' if i == 1 else "")
        lo = lower4 if i == 4 else "-2.9"
        hi = lower4 if i == 4 and lower4 == "0" else "2.9"
        out.append(JOINT.format(name=f"j{i}", kind="revolute", parent=parent, child=f"link{i}", z=0.25,
                                axis=axes[i - 1], lo=lo, hi=hi, effort=effort, velocity=velocity, extra=extra))
        parent = f"link{i}"
    out.append('  <joint name="wrist" type="fixed"><parent link="link4"/><child link="hand"/>'
               '<origin xyz="0 0 0.25"/></joint>')
    for k in (1, 2):
        extra = '\n    <mimic joint="f1" multiplier="1" offset="0"/>' if k == 2 else ""
        out.append(JOINT.format(name=f"f{k}", kind="prismatic", parent="hand", child=f"finger{k}", z=0.05,
                                axis="0 1 0" if k == 1 else "0 -1 0", lo=0, hi=0.04, effort=20, velocity=0.2,
                                extra=extra))
    out.append("</robot>")
    return "\n".join(out)


def _write(tmp_path, text: str, name: str = "arm4.urdf"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _task(model: str, **robot) -> dict:
    return {"robot": {"model": model, **robot},
            "path": {"coordinates": ["x", "y", "z"], "time": [0, 2], "samples": 40,
                     "line": {"start": [0.35, -0.1, 0.7], "end": [0.35, 0.1, 0.65]}},
            "initial": "optimal", "redundancy": {"tasks": [{"criterion": "manipulability"}]},
            "timing": {"acceleration_limit": [5, 5, 5, 5]}}


def _run(tmp_path, d: dict, *args: str):
    task = tmp_path / "task.yaml"
    task.write_text(yaml.safe_dump(d))
    return CliRunner().invoke(cli, [*args, str(task)] if args[0] == "check" else
                              [args[0], str(task), "-o", str(tmp_path / "p.h5")])


def test_joints_off_the_chain_are_locked_and_a_mimic_follows_its_leader(tmp_path):
    path = _write(tmp_path, arm_urdf())
    r = load_robot(str(path), frame="hand", lock={"f1": 0.02})
    assert r.joint_names == ["j1", "j2", "j3", "j4"]
    assert r.locked == {"f1": 0.02, "f2": 0.02}  # f2 = 1 * f1 + 0
    r0 = load_robot(str(path), frame="hand")
    assert r0.locked == {"f1": 0.0, "f2": 0.0}
    r2 = load_robot(str(path), frame="finger2", lock={"f1": 0.01})  # on the chain, its leader locked
    assert r2.joint_names == ["j1", "j2", "j3", "j4"] and r2.locked["f2"] == 0.01 and not r2.couplings


def _coupled_arm(folder) -> None:
    """arm5m.urdf: five revolute joints, j5 mimics j4 (q5 = -q4 + 0.1), masses and collision
    cylinders; t.yaml: a position line under gravity, so r = 5 - 3 - 1 = 1."""
    links, joints = ['<link name="base"/>'], []
    for i, ax in enumerate(["0 0 1", "0 1 0", "0 1 0", "0 1 0", "0 1 0"], start=1):
        links.append(f'<link name="l{i}"><inertial><origin xyz="0 0 0.1"/><mass value="{3 - 0.4 * i}"/><inertia '
                     'ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>')
        mimic = '<mimic joint="j4" multiplier="-1" offset="0.1"/>' if i == 5 else ""
        joints.append(f'<joint name="j{i}" type="revolute"><parent link="{"base" if i == 1 else f"l{i - 1}"}"/>'
                      f'<child link="l{i}"/><origin xyz="0 0 {0.1 if i == 1 else 0.25}"/><axis xyz="{ax}"/>'
                      f'<limit lower="-2.5" upper="2.5" effort="50" velocity="2"/>{mimic}</joint>')
    links.append('<link name="tip"/>')
    joints.append('<joint name="tipj" type="fixed"><parent link="l5"/><child link="tip"/><origin xyz="0 0 0.2"/>'
                  "</joint>")
    (folder / "arm5m.urdf").write_text('<robot name="arm5m">' + "".join(links + joints) + "</robot>")
    (folder / "t.yaml").write_text(yaml.safe_dump({
        "robot": {"model": "arm5m.urdf", "frame": "tip"},
        "path": {"coordinates": ["x", "y", "z"], "time": [0, 2], "samples": 50,
                 "line": {"start": [0.4, 0.1, 0.5], "end": [0.4, -0.1, 0.5]}},
        "initial": "optimal", "redundancy": {"tasks": [{"criterion": "gravity"}]},
        "timing": {"acceleration_limit": [5, 5, 5, 5, 5]}}))


def test_a_mimic_joint_on_the_chain_follows_its_planned_leader_and_the_plan_stays_optimal(tmp_path):
    """j5 mimics j4 on the planned chain: it is planned, coupled to j4 exactly (path and timed
    trajectory), it is not a spare joint, and the plan is the gravity optimum under the coupling
    (an independent per-sample optimiser on Pinocchio's numerics, from the plan and from 30
    random starts, finds nothing lower)."""
    import h5py
    import pinocchio as pin
    from scipy.optimize import minimize

    _coupled_arm(tmp_path)
    res = CliRunner().invoke(cli, ["plan", str(tmp_path / "t.yaml"), "-o", str(tmp_path / "p.h5")])
    assert res.exit_code == 0, res.output
    with h5py.File(tmp_path / "p.h5") as f:
        Q, T = f["path/q"][:], f["trajectory/q"][:]
    assert np.abs(Q[:, 4] + Q[:, 3] - 0.1).max() < 1e-9 and np.abs(T[:, 4] + T[:, 3] - 0.1).max() < 1e-9
    model = pin.buildModelFromUrdf(str(tmp_path / "arm5m.urdf"))
    data, tip = model.createData(), model.getFrameId("tip")

    def gravity(q):
        g = pin.computeGeneralizedGravity(model, data, q)
        return float(g @ g)

    def position(q):
        pin.framesForwardKinematics(model, data, q)
        return data.oMf[tip].translation.copy()

    rng = np.random.default_rng(0)
    for k in (0, 25, 49):
        target = position(Q[k])
        cons = [{"type": "eq", "fun": lambda q, t=target: position(q) - t},
                {"type": "eq", "fun": lambda q: q[4] + q[3] - 0.1}]
        found = [minimize(gravity, x0, constraints=cons, bounds=[(-2.5, 2.5)] * 5, method="SLSQP",
                          options={"maxiter": 500, "ftol": 1e-12})
                 for x0 in [Q[k], *rng.uniform(-2.5, 2.5, (30, 5))]]
        best = min(r.fun for r in found if r.success and np.abs(position(r.x) - target).max() < 1e-8
                   and abs(r.x[4] + r.x[3] - 0.1) < 1e-8)
        assert gravity(Q[k]) <= best * (1 + 1e-9), (k, gravity(Q[k]), best)


def test_a_base_starts_the_chain_and_a_tool_frame_is_added(tmp_path):
    from planner.model.robotfile import FileOptions, Tool

    path = _write(tmp_path, arm_urdf())
    r = load_robot(str(path), frame="hand", base="link1")
    assert r.joint_names == ["j2", "j3", "j4"] and "j1" in r.locked
    tool = Tool("hand", (0.0, 0.0, 0.1), (0.0, np.pi / 2, 0.0), "tcp")
    t = load_robot(str(path), **vars(FileOptions(tool=tool)))
    assert t.frame == "tcp"
    q = np.array([0.3, -0.4, 0.5, 0.2])
    hand, tcp = t.frame_placement(q, "hand"), t.frame_placement(q)
    expected = hand * pin.SE3(pin.rpy.rpyToMatrix(np.array([0.0, np.pi / 2, 0.0])), np.array([0.0, 0.0, 0.1]))
    np.testing.assert_allclose(tcp.homogeneous, expected.homogeneous, atol=1e-12)


def test_soft_limits_by_default_hard_on_request_and_their_sources(tmp_path):
    path = _write(tmp_path, arm_urdf())
    soft = load_robot(str(path), frame="hand")
    hard = load_robot(str(path), frame="hand", limits="hard")
    assert soft.upper[0] == pytest.approx(2.8) and hard.upper[0] == pytest.approx(2.9)
    assert soft.limit_sources == ("soft", "file", "file", "file")
    assert soft.with_limits({"j2": (-1.0, 1.0)}).limit_sources == ("soft", "task", "file", "file")


def test_a_payload_adds_its_weight_to_the_gravity_torque(tmp_path):
    from planner.model.robotfile import Payload

    path = _write(tmp_path, arm_urdf())
    q = np.array([0.3, -0.4, 0.5, 0.2])
    plain = load_robot(str(path), frame="hand")
    heavy = load_robot(str(path), frame="hand", payload=Payload(2.0, (0.0, 0.0, 0.05)))
    g = []
    for r in (plain, heavy):
        data = r.model.createData()
        g.append(pin.computeGeneralizedGravity(r.model, data, r.pin_q(q)))
    data = plain.model.createData()
    fid = plain.model.getFrameId("hand")
    pin.computeJointJacobians(plain.model, data, plain.pin_q(q))
    pin.framesForwardKinematics(plain.model, data, plain.pin_q(q))
    # the payload's weight at its centre of mass, 5 cm along the hand's z axis
    com = data.oMf[fid].act(np.array([0.0, 0.0, 0.05]))
    J = pin.getFrameJacobian(plain.model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
    r = com - data.oMf[fid].translation
    Jc = J - np.cross(r, pin.getFrameJacobian(plain.model, data, fid, pin.LOCAL_WORLD_ALIGNED)[3:].T).T
    np.testing.assert_allclose(g[1] - g[0], -Jc.T @ (2.0 * plain.model.gravity.linear), atol=1e-10)


def test_missing_masses_are_refused_for_the_criteria_that_need_them(tmp_path):
    _write(tmp_path, arm_urdf(masses=False))
    res = _run(tmp_path, {**_task("arm4.urdf", frame="hand"),
                          "redundancy": {"tasks": [{"criterion": "gravity"}]}}, "check")
    assert res.exit_code == 2 and "redundancy.tasks[0].criterion" in res.output, res.output
    assert "link1, link2, link3, link4" in res.output and "no <inertial>" in res.output
    res = _run(tmp_path, {**_task("arm4.urdf", frame="hand"), "timing": {
        "acceleration_limit": [5] * 4, "torque_limit": [10] * 4}}, "check")
    assert res.exit_code == 2 and "timing.torque_limit" in res.output, res.output
    res = _run(tmp_path, _task("arm4.urdf", frame="hand"), "plan")
    assert res.exit_code == 0, res.output


def test_zero_and_implausible_drive_limits_are_not_given_and_said(tmp_path, caplog):
    path = _write(tmp_path, arm_urdf(effort="0", velocity="100"))
    with caplog.at_level(logging.WARNING):
        r = load_robot(str(path), frame="hand")
    assert np.all(np.isinf(r.effort_limit))
    assert 'effort="0"' in caplog.text and "implausible" in caplog.text
    _write(tmp_path, arm_urdf(velocity="0"))
    res = _run(tmp_path, _task("arm4.urdf", frame="hand"), "check")
    assert res.exit_code == 2 and "timing.velocity_limit" in res.output, res.output


def test_a_free_joint_with_equal_limits_is_refused_unless_given_a_range_or_locked(tmp_path):
    path = _write(tmp_path, arm_urdf(lower4="0"))
    assert load_robot(str(path), frame="hand").placeholder_limits == ["j4"]  # listed, not used as a range
    res = _run(tmp_path, _task("arm4.urdf", frame="hand"), "check")
    assert res.exit_code == 2 and "robot.joint_limits.j4" in res.output and "placeholder" in res.output, res.output
    given = _task("arm4.urdf", frame="hand", joint_limits={"j4": [-90, 90]})
    res = _run(tmp_path, given, "check")
    assert res.exit_code == 0 and "j4 [-1.5708, 1.5708] (task)" in res.output, res.output
    assert load_robot(str(path), frame="hand", lock={"j4": 0.0}).joint_names == ["j1", "j2", "j3"]


def test_check_rejects_what_plan_would_before_any_planning(tmp_path):
    _write(tmp_path, arm_urdf())
    res = _run(tmp_path, {**_task("arm4.urdf", frame="hand"), "timing": {"acceleration_limit": [5, 5]}}, "check")
    assert res.exit_code == 2 and "timing.acceleration_limit" in res.output, res.output
    res = _run(tmp_path, {**_task("arm4.urdf", frame="hand"), "timing": {}}, "plan")
    assert res.exit_code == 2 and "timing.acceleration_limit" in res.output, res.output
    res = _run(tmp_path, _task("arm4.urdf", frame="hand"), "check")
    assert res.exit_code == 0, res.output
    assert "locked: f1 = 0, f2 = 0" in res.output and "j1 [-2.8, 2.8] (soft)" in res.output
    assert "j1: link1_0" in res.output


def test_package_meshes_resolve_through_package_paths(tmp_path):
    pkg = tmp_path / "pkgs" / "arm_meshes"
    pkg.mkdir(parents=True)
    (pkg / "link1.stl").write_text(_cube_stl(0.03))
    robot_dir = tmp_path / "robot"
    robot_dir.mkdir()
    _write(robot_dir, arm_urdf(mesh="package://arm_meshes/link1.stl"))
    task = _task("robot/arm4.urdf", frame="hand")
    task["environment"] = {"obstacles": [{"name": "ball", "shape": "sphere", "center": [0.8, 0.8, 0.2],
                                          "radius": 0.05}]}
    res = _run(tmp_path, task, "check")
    assert res.exit_code == 2 and "robot.package_paths" in res.output and "arm_meshes" in res.output, res.output
    task["robot"]["package_paths"] = ["pkgs"]
    res = _run(tmp_path, task, "check")
    assert res.exit_code == 0 and "j1: link1_0" in res.output, res.output


def test_a_package_whose_folder_is_named_otherwise_is_given_by_name(tmp_path):
    """rtb-data ships kuka_lbr_iiwa_support's meshes in a folder kuka_lbr_iiwa (no package.xml):
    package_paths as NAME -> folder reads package://NAME/ from that folder, for planning and
    for the page; a folder that does not exist is exit 2 naming robot.package_paths.NAME."""
    shipped = tmp_path / "data" / "renamed"
    shipped.mkdir(parents=True)
    (shipped / "link1.stl").write_text(_cube_stl(0.03))
    _write(tmp_path, arm_urdf(mesh="package://arm_meshes/link1.stl"))
    task = _task("arm4.urdf", frame="hand")
    task["environment"] = {"obstacles": [{"name": "ball", "shape": "sphere", "center": [0.8, 0.8, 0.2],
                                          "radius": 0.05}]}
    task["robot"]["package_paths"] = {"arm_meshes": "data/renamed"}
    res = _run(tmp_path, task, "check")
    assert res.exit_code == 0 and "j1: link1_0" in res.output, res.output
    task["robot"]["package_paths"] = {"arm_meshes": "data/missing"}
    res = _run(tmp_path, task, "check")
    assert res.exit_code == 2 and "robot.package_paths.arm_meshes" in res.output, res.output


def test_an_environment_needs_collision_geometry(tmp_path):
    text = arm_urdf().replace("<collision>", "<!--").replace("</collision>", "-->")
    _write(tmp_path, text)
    task = _task("arm4.urdf", frame="hand")
    task["environment"] = {"obstacles": [{"name": "ball", "shape": "sphere", "center": [0.8, 0.8, 0.2],
                                          "radius": 0.05}]}
    res = _run(tmp_path, task, "check")
    assert res.exit_code == 2 and "environment" in res.output and "no collision geometry" in res.output, res.output


MJCF = """<mujoco model="arm3">
  <compiler angle="radian"/>
  <worldbody>
    <body name="base"><geom type="cylinder" size="0.05 0.05" mass="1"/>
      <body name="link1" pos="0 0 0.1"><joint name="j1" type="hinge" axis="0 0 1" range="-2.9 2.9"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.3" size="0.04" mass="2"/>
        <body name="link2" pos="0 0 0.3"><joint name="j2" type="hinge" axis="0 1 0" range="-2 2"/>
          <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.035" mass="1.5"/>
          <body name="link3" pos="0.3 0 0"><joint name="j3" type="hinge" axis="0 1 0" range="-2.5 2.5"/>
            <geom type="capsule" fromto="0 0 0 0.25 0 0" size="0.03" mass="1"/>
            <site name="tcp" pos="0.25 0 0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>"""


def test_an_mjcf_robot_plans_exactly_within_its_limits_and_clear_of_an_obstacle(tmp_path):
    from planner.io.planfile import read_plan

    _write(tmp_path, MJCF, "arm3.xml")
    task = {"robot": {"model": "arm3.xml", "frame": "tcp"},
            "path": {"coordinates": ["x", "z"], "time": [0, 2], "samples": 40,
                     "line": {"start": [0.4, 0.3], "end": [0.45, 0.35]}},
            "initial": "optimal", "redundancy": {"tasks": [{"criterion": "gravity"}]},
            "timing": {"velocity_limit": [2, 2, 2], "acceleration_limit": [5, 5, 5]},
            "environment": {"margin": 0.01, "obstacles": [{"name": "ball", "shape": "sphere",
                                                           "center": [0.2, 0.0, 0.65], "radius": 0.05}]}}
    res = _run(tmp_path, task, "plan")
    assert res.exit_code == 0, res.output
    p = read_plan(tmp_path / "p.h5")
    assert p["path/task_error"].max() < 1e-9 and p["path/clearance"].min() >= 0.01 - 1e-9
    r = load_robot(str(tmp_path / "arm3.xml"), frame="tcp")
    assert r.file_format == "mjcf" and r.joint_names == ["j1", "j2", "j3"]
    for key in ("path/q", "trajectory/q"):
        assert r.bounds.contains(p[key]).all()


def _cube_stl(h: float) -> str:
    """An ASCII STL of a cube of half-width h."""
    v = np.array([[x, y, z] for x in (-h, h) for y in (-h, h) for z in (-h, h)])
    faces = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1), (2, 3, 7), (2, 7, 6), (0, 2, 6),
             (0, 6, 4), (1, 5, 7), (1, 7, 3)]
    out = ["solid cube"]
    for a, b, c in faces:
        n = np.cross(v[b] - v[a], v[c] - v[a])
        n = n / np.linalg.norm(n)
        out += [f"facet normal {n[0]} {n[1]} {n[2]}", "outer loop",
                *[f"vertex {p[0]} {p[1]} {p[2]}" for p in (v[a], v[b], v[c])], "endloop", "endfacet"]
    return "\n".join(out + ["endsolid cube"]) + "\n"


def test_the_page_loads_the_planned_robot_from_the_task_folder_and_refuses_a_changed_file(tmp_path):
    """A plan written to another folder: the page finds the robot file (and its tool) where the
    task found it; a robot file that changed since planning is refused."""
    path = _write(tmp_path, arm_urdf())
    task = _task("arm4.urdf", tool={"parent": "hand", "position": [0, 0, 0.1], "name": "tcp"})
    task["path"]["line"] = {"start": [0.35, -0.1, 0.65], "end": [0.35, 0.1, 0.6]}
    (tmp_path / "task.yaml").write_text(yaml.safe_dump(task))
    other = tmp_path / "elsewhere"
    other.mkdir()
    run = CliRunner()
    res = run.invoke(cli, ["plan", str(tmp_path / "task.yaml"), "-o", str(other / "p.h5")])
    assert res.exit_code == 0, res.output
    res = run.invoke(cli, ["view", str(other / "p.h5"), "-o", str(other / "p.html")])
    assert res.exit_code == 0, res.output
    path.write_text(path.read_text() + "<!-- edited -->\n")
    res = run.invoke(cli, ["view", str(other / "p.h5"), "-o", str(other / "q.html")])
    assert res.exit_code == 2 and "changed since" in res.output and not (other / "q.html").exists(), res.output


def test_the_page_embeds_no_file_that_is_not_mesh_data(tmp_path, caplog):
    """A crafted robot file whose visual mesh names /etc/passwd: the page leaves it out (the page
    embeds the files it draws, and pages are shared) and says so."""
    text = arm_urdf().replace('<link name="link2">', '<link name="link2"><visual><geometry>'
                                                     '<mesh filename="/etc/passwd"/></geometry></visual>')
    _write(tmp_path, text)
    res = _run(tmp_path, _task("arm4.urdf", frame="hand"), "plan")
    assert res.exit_code == 0, res.output
    with caplog.at_level(logging.WARNING):
        res = CliRunner().invoke(cli, ["view", str(tmp_path / "p.h5"), "-o", str(tmp_path / "p.html")])
    page = tmp_path / "p.html"
    if res.exit_code == 0:  # left out, with a warning
        assert "root:x:0:0" not in page.read_text() and "leaves out" in caplog.text
    else:  # or the geometry refused (Pinocchio's loader reads the visual meshes first)
        assert res.exit_code == 2 and "/etc/passwd" in res.output and not page.exists(), res.output
