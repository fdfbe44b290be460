"""Command line (issue 6): every bad input gives exit 2 (or 1), names the field, no traceback."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml
from click.testing import CliRunner

from cli.main import cli
from tests.helpers import PATENT

BASE = yaml.safe_load((PATENT / "case_3_3_inertia.yaml").read_text())
BASE["path"]["samples"] = 30
BASE.pop("output")


def invoke(*args):
    res = CliRunner().invoke(cli, list(map(str, args)))
    out = res.output + (res.stderr if res.stderr_bytes is not None else "")
    assert "Traceback" not in out
    return res.exit_code, out


def write(tmp_path: Path, data, name="task.yaml") -> Path:
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return p


def variant(**changes):
    d = copy.deepcopy(BASE)
    for dotted, value in changes.items():
        keys = dotted.split("__")
        node = d
        for k in keys[:-1]:
            node = node[k]
        if value is DELETE:
            node.pop(keys[-1])
        else:
            node[keys[-1]] = value
    return d


DELETE = object()
GRAV = {"criterion": "gravity"}

BAD = [
    ("yaml", "robot: [planar3r\npath: {", 2, "line 2, column 5"),
    ("top-level key", variant(robt={"model": "planar3r"}), 2, "robot"),
    ("nested key", variant(path__sampels=10), 2, "samples"),
    ("unknown robot", variant(robot__model="pandaa"), 2, "panda"),
    ("unknown frame", variant(robot__frame="tipp"), 2, "tip"),
    ("unknown criterion", variant(redundancy__tasks=[{"criterion": "gravty"}]), 2, "gravity"),
    ("weights length", variant(redundancy__tasks=[{"criterion": "gravity", "weights": [1, 1]}]), 2,
     "redundancy.tasks[0].weights"),
    ("stiffness length", variant(redundancy__tasks=[{"criterion": "compliance", "stiffness": [1, 1]}]), 2,
     "stiffness"),
    ("negative stiffness", variant(redundancy__tasks=[{"criterion": "compliance", "stiffness": [1, -1, 1]}]), 2,
     "stiffness"),
    ("entry not a pair", variant(redundancy__tasks=[{"criterion": "compliance", "entry": 0.0}]), 2, "entry"),
    ("negative mass", variant(redundancy__tasks=[{"criterion": "payload_gravity", "mass": -2}]), 2, "mass"),
    ("too many hard rows", variant(redundancy__tasks=[{"criterion": "joint_inertia"},
                                                      {"criterion": "compliance", "entry": [1, 1]}]), 2,
     "redundancy"),
    ("not redundant", variant(path__coordinates=["x", "y", "phi"],
                              path__expression={"x": "1.5", "y": "0.8", "phi": "0"}), 2, "path.coordinates"),
    ("expression syntax", variant(path__expression={"x": "1.5 +", "y": "0"}), 2, "path.expression.x"),
    ("expression unknown name", variant(path__expression={"x": "1.5 + foo", "y": "0"}), 2, "foo"),
    ("expression attribute", variant(path__expression={"x": "t.__class__", "y": "0"}), 2, "path.expression.x"),
    ("expression import", variant(path__expression={"x": "__import__('os').getcwd()", "y": "0"}), 2,
     "path.expression.x"),
    ("expression nan", variant(path__expression={"x": "sqrt(t - 100)", "y": "0"}), 2, "not finite"),
    ("expression inf", variant(path__expression={"x": "1/t", "y": "0"}), 2, "not finite"),
    ("time reversed", variant(path__time=[5, 1]), 2, "path"),
    ("samples zero", variant(path__samples=0), 2, "path.samples"),
    ("initial outside limits", variant(robot__joint_limits={"q1": [0, 50]}), 2, "initial.angles"),
    ("initial not on path", variant(initial={"angles": [60, -120, 100]}), 2, "initial.angles"),
    ("angles length", variant(initial={"angles": [60, -120]}), 2, "initial.angles"),
]


@pytest.mark.parametrize("name,data,code,needle", BAD, ids=[b[0] for b in BAD])
def test_bad_input(tmp_path, name, data, code, needle):
    task = write(tmp_path, data)
    out = tmp_path / "out" / "plan.h5"
    for cmd in (["check", task], ["plan", task, "-o", out]):
        exit_code, text = invoke(*cmd)
        assert exit_code == code, text
        assert needle in text, text
        assert text.startswith("error:") or "error:" in text
    assert not out.exists()


def test_missing_task_file(tmp_path):
    code, text = invoke("plan", tmp_path / "nope.yaml")
    assert code == 2 and "does not exist" in text and "TASK" in text


def test_joint_limit_outside_urdf(tmp_path):
    d = {
        "robot": {"model": "panda", "joint_limits": {"panda_joint1": [-200, 10]}},
        "path": {"coordinates": ["x", "y", "z"], "point": [0.4, 0.0, 0.5]},
        "initial": "optimal", "redundancy": {"tasks": [GRAV]}, "timing": {"method": "none"},
    }
    code, text = invoke("check", write(tmp_path, d))
    assert code == 2 and "robot.joint_limits.panda_joint1" in text and "outside" in text


def test_unreachable_path_exit_1(tmp_path):
    d = variant(path__expression={"x": "1.5 + t", "y": "sqrt(3)/2*cos(0.5*t)"})
    out = tmp_path / "p.h5"
    code, text = invoke("plan", write(tmp_path, d), "-o", out)
    assert code == 1 and "sample" in text and "t =" in text
    assert not out.exists()


def test_unwritable_output_and_folder(tmp_path):
    task = write(tmp_path, BASE)
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    code, text = invoke("plan", task, "-o", blocker / "sub" / "p.h5")
    assert code == 2 and "output" in text
    folder = tmp_path / "adir"
    folder.mkdir()
    code, text = invoke("plan", task, "-o", folder)
    assert code == 2 and "is a folder" in text
    code, text = invoke("plan", task, "--samples", "0")
    assert code == 2 and "--samples" in text


def test_plan_inspect_plot_round(tmp_path):
    out = tmp_path / "new" / "dir" / "p.h5"
    code, text = invoke("plan", PATENT / "case_3_2_gravity.yaml", "-o", out, "--plot", tmp_path / "p.png",
                        "--samples", "80")
    assert code == 0, text
    assert "written" in text and "worst task error" in text and "peak torque ratio" in text
    assert out.exists() and (tmp_path / "p.png").exists()
    code, text = invoke("inspect", out)
    assert code == 0 and "planar3r" in text and "gravity" in text
    code, text = invoke("plot", out, "-o", tmp_path / "q.png")
    assert code == 0 and (tmp_path / "q.png").exists()
    code, text = invoke("inspect", tmp_path / "p.png")
    assert code == 2


def test_listing_commands():
    code, text = invoke("criteria")
    assert code == 0 and "compliance" in text and "stiffness" in text and "N m/rad" in text
    code, text = invoke("robots")
    assert code == 0 and "panda" in text and "planar3r" in text
    code, text = invoke("--help")
    assert code == 0 and "plan" in text


def test_the_console_script_ends_without_teardown_keeping_output_and_exit_codes(tmp_path):
    """`main` leaves by os._exit after flushing: what the command wrote is complete and the
    exit codes are click's and redplan's (0, 2 for bad input or usage)."""
    import subprocess
    import sys

    from planner.io.planfile import read_plan

    def run(*args):
        return subprocess.run([sys.executable, "-m", "cli.main", *map(str, args)], capture_output=True, text=True)

    task = write(tmp_path, BASE)
    ok = run("check", task)
    assert ok.returncode == 0 and ok.stdout.startswith("ok: ")
    planned = run("plan", task, "-o", tmp_path / "p.h5")
    assert planned.returncode == 0 and "written" in planned.stdout
    assert read_plan(tmp_path / "p.h5").attrs["status"] in ("optimal", "fallback")
    bad = run("check", tmp_path / "missing.yaml")
    assert bad.returncode == 2 and "does not exist" in bad.stderr and "Traceback" not in bad.stderr
    assert run("no-such-command").returncode == 2
    assert run("--help").returncode == 0
