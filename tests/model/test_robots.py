"""Robot loading: names, frames, locks, limits, continuous joints, URDF paths."""

from __future__ import annotations

from importlib import metadata

import numpy as np
import pytest

from planner.errors import InputError, MissingExtraError, UnknownNameError
from planner.model.sources import ERD_ROBOTS, erd_root, load_robot, planar_arm


def test_planar3r_matches_the_patent(planar3r):
    assert planar3r.n == 3 and planar3r.joint_names == ["q1", "q2", "q3"]
    assert planar3r.frame == "tip" and planar3r.planar_chain
    np.testing.assert_allclose(planar3r.model.gravity.linear, [0, -9.81, 0])
    np.testing.assert_allclose(planar3r.viscous_friction, [30, 30, 30])
    assert sum(i.mass for i in planar3r.model.inertias) == pytest.approx(30.0)
    tip = planar3r.frame_placement(np.zeros(3)).translation
    np.testing.assert_allclose(tip, [3, 0, 0], atol=1e-15)


def test_planar_family():
    arm = planar_arm(4, lengths=[1, 0.5, 0.5, 0.25], masses=[4, 2, 2, 1])
    assert arm.n == 4 and arm.joint_names[-1] == "q4"
    assert load_robot("planar5r").n == 5
    with pytest.raises(InputError, match="lengths"):
        planar_arm(3, lengths=[1, 1])


@pytest.mark.parametrize("name", sorted(ERD_ROBOTS))
def test_example_robot_data_robots_load(name):
    r = load_robot(name)
    assert r.n >= 2 and r.frame in r.frame_names and r.sha256


def test_panda_fingers_locked_and_limits(panda):
    assert panda.n == 7 and "panda_finger_joint1" not in panda.joint_names
    assert panda.effort_limit[0] == pytest.approx(87.0)
    assert panda.velocity_limit[4] == pytest.approx(2.61, abs=0.01)
    assert panda.upper[3] < 0  # joint 4 range of the URDF


def test_continuous_joints_are_plain_angles():
    kinova = load_robot("kinova")
    cont = [j for j in kinova.joints if j.kind == "continuous"]
    assert cont and np.all(np.isinf(kinova.lower[[j.idx_v for j in cont]]))
    pq = kinova.pin_q(np.full(kinova.n, 0.5))
    j = cont[0]
    assert pq[j.idx_q] == pytest.approx(np.cos(0.5)) and pq[j.idx_q + 1] == pytest.approx(np.sin(0.5))


def test_unknown_names_list_alternatives(panda):
    with pytest.raises(UnknownNameError, match="panda") as e:
        load_robot("pandaa")
    assert "panda" in e.value.valid
    with pytest.raises(UnknownNameError, match="panda_hand_tcp"):
        panda.with_frame("panda_hand_tc")
    with pytest.raises(UnknownNameError, match="panda_joint1"):
        panda.joint_index("joint1")


def test_limit_override_must_stay_inside(panda):
    narrowed = panda.with_limits({"panda_joint1": [-1.0, 1.0]})
    assert narrowed.upper[0] == 1.0
    with pytest.raises(InputError, match="outside"):
        panda.with_limits({"panda_joint1": [-4.0, 1.0]})


def test_urdf_path_and_lock(tmp_path):
    path = erd_root() / ERD_ROBOTS["panda"][0]
    r = load_robot(str(path), lock={"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0},
                   frame="panda_link8")
    assert r.n == 7 and r.frame == "panda_link8"
    with pytest.raises(InputError, match="does not exist"):
        load_robot(str(tmp_path / "nope.urdf"))


def test_absolute_needs_planar_chain(panda):
    with pytest.raises(InputError, match="planar"):
        panda.with_coordinates("absolute")


def test_missing_extra_says_how_to_install(monkeypatch):
    def missing(name):
        raise metadata.PackageNotFoundError(name)

    monkeypatch.setattr(metadata, "distribution", missing)  # erd_root imports it on first use
    with pytest.raises(MissingExtraError, match=r"redplan\[robots\]"):
        load_robot("panda")


def test_task_file_locks_use_its_angle_unit():
    from planner.task.problem import build_problem
    from planner.task.schema import parse_task

    d = {
        "robot": {"model": "panda", "lock": {"panda_joint7": 45.0, "panda_finger_joint1": 0.02}},
        "path": {"coordinates": ["x", "y", "z"], "point": [0.4, 0.0, 0.5]},
        "initial": "optimal", "redundancy": {"tasks": [{"criterion": "gravity"}]}, "timing": {"method": "none"},
    }
    r = build_problem(parse_task(d)).robot
    assert r.n == 6 and "panda_joint7" not in r.joint_names
    assert r.locked["panda_joint7"] == pytest.approx(np.radians(45.0))
    assert r.locked["panda_finger_joint1"] == pytest.approx(0.02)  # prismatic: metres
    assert r.locked["panda_finger_joint2"] == 0.0  # default lock kept
