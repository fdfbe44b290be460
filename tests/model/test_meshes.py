"""Obstacle mesh files: anything that is not a mesh of a known format, or a mesh that cannot
stand for an obstacle, is exit 2 naming environment.obstacles[i].file (they ended in internal
errors); a mesh too fine to check quickly stands as its convex hull."""

from __future__ import annotations

import logging
import re

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from cli.main import cli
from planner.model.meshes import MAX_MESH_BYTES, MAX_TRIANGLES, load_mesh
from tests.model.test_robot_files import _cube_stl


def _binary_stl(tris: np.ndarray) -> bytes:
    """A binary STL of triangles (T x 3 x 3)."""
    rec = np.zeros(len(tris), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["v"] = tris
    return b"\0" * 80 + np.uint32(len(tris)).tobytes() + rec.tobytes()


CUBE_OBJ = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"


def _cases(tmp_path):
    (tmp_path / "empty.stl").write_bytes(b"")
    (tmp_path / "text.stl").write_text("hello, not a mesh\n")
    (tmp_path / "noext").write_text(_cube_stl(0.1))
    (tmp_path / "passwd.obj").write_text("root:x:0:0:root:/root:/bin/bash\ndaemon:x:1:1::/usr/sbin:/bin/sh\n")
    (tmp_path / "nan.stl").write_text(_cube_stl(0.1).replace("vertex 0.1 0.1 0.1", "vertex nan 0.1 0.1", 1))
    (tmp_path / "nofaces.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    (tmp_path / "point.obj").write_text("v 0 0 0\nv 0 0 0\nv 0 0 0\nf 1 2 3\n")
    with (tmp_path / "huge.stl").open("wb") as f:  # sparse: no disk used
        f.truncate(MAX_MESH_BYTES + 1)
    return {"missing": ("nothere.stl", "does not exist"), "empty": ("empty.stl", "is empty"),
            "text": ("text.stl", "is not STL data"), "extension-less": ("noext", "expected one of"),
            "/etc/passwd": ("/etc/passwd", "expected one of"), "passwd as obj": ("passwd.obj", "is not OBJ data"),
            "nan vertex": ("nan.stl", "non-finite"), "no faces": ("nofaces.obj", "no triangles|cannot be read"),
            "degenerate": ("point.obj", "degenerate|cannot be read"), "too large": ("huge.stl", "more than")}


CASE_NAMES = ["missing", "empty", "text", "extension-less", "/etc/passwd", "passwd as obj", "nan vertex", "no faces",
              "degenerate", "too large"]


@pytest.mark.parametrize("case", CASE_NAMES)
def test_a_bad_mesh_file_is_exit_2_naming_the_key(tmp_path, case):
    file, words = _cases(tmp_path)[case]
    task = {"robot": {"model": "planar3r", "joint_coordinates": "absolute"},
            "path": {"coordinates": ["x", "y"], "time": [0, 1], "samples": 20,
                     "line": {"start": [1.5, 0.5], "end": [1.6, 0.4]}},
            "initial": "optimal", "redundancy": {"tasks": [{"criterion": "gravity"}]},
            "environment": {"obstacles": [{"name": "part", "shape": "mesh", "file": file, "position": [2, 2, 0]}]}}
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(task))
    res = CliRunner().invoke(cli, ["check", str(tmp_path / "t.yaml")])
    assert res.exit_code == 2, (case, res.output)
    assert "environment.obstacles[0].file" in res.output and re.search(words, res.output), (case, res.output)
    assert "root:x" not in res.output


def test_a_valid_mesh_loads(tmp_path):
    (tmp_path / "cube.obj").write_text(CUBE_OBJ)
    assert load_mesh(tmp_path / "cube.obj", "f").num_tris == 4


def test_a_mesh_finer_than_the_cap_stands_as_its_convex_hull(tmp_path, caplog):
    rng = np.random.default_rng(0)
    centres = rng.uniform(-0.2, 0.2, size=(MAX_TRIANGLES + 10, 3))
    tris = centres[:, None, :] + rng.normal(scale=0.002, size=(len(centres), 3, 3))
    (tmp_path / "fine.stl").write_bytes(_binary_stl(tris.astype(np.float32)))
    with caplog.at_level(logging.WARNING):
        mesh = load_mesh(tmp_path / "fine.stl", "f")
    assert mesh.num_tris < 5000 and "convex hull" in caplog.text
    V = np.asarray(mesh.vertices())
    assert np.abs(V).max() <= np.abs(tris).max() + 1e-6
