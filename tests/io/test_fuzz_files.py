"""Fuzzed plan and mesh files: hypothesis edits a real plan (byte flips anywhere, truncations,
attributes and datasets replaced by values of the wrong kind, datasets removed) and writes
damaged mesh files. No command ends in an internal error, and an export that succeeds equals
the original's export byte for byte."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cli.main import cli
from tests.helpers import PATENT

EXAMPLES = os.environ.get("REDPLAN_FUZZ_EXAMPLES")  # a longer, random run: REDPLAN_FUZZ_EXAMPLES=1500
FUZZ = settings(max_examples=int(EXAMPLES or 60), deadline=None, derandomize=EXAMPLES is None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def _invoke(*args) -> tuple[int, str]:
    res = CliRunner().invoke(cli, list(map(str, args)))
    out = res.output + (res.stderr if res.stderr_bytes is not None else "")
    assert "Traceback" not in out and res.exit_code != 3, out
    return res.exit_code, out


@pytest.fixture(scope="module")
def original(tmp_path_factory) -> tuple[Path, bytes, bytes]:
    """A plan of case 3.2 (60 samples), its bytes and its CSV export."""
    folder = tmp_path_factory.mktemp("fuzz")
    task = folder / "task.yaml"
    task.write_text((PATENT / "case_3_2_gravity.yaml").read_text().replace("samples: 200", "samples: 60")
                    .replace("output: ../../results/patent/case_3_2_gravity.h5", ""))
    plan = folder / "p.h5"
    assert _invoke("plan", task, "-o", plan)[0] == 0
    assert _invoke("export", plan, "-o", folder / "p.csv")[0] == 0
    return plan, plan.read_bytes(), (folder / "p.csv").read_bytes()


GARBAGE = st.one_of(st.booleans(), st.integers(-2**63, 2**63 - 1), st.floats(allow_nan=True),
                    st.text(max_size=20), st.just(np.zeros((0,))), st.just(np.array([[np.inf]])),
                    st.just(np.arange(7.0)), st.just(np.array(["x", "y"], dtype=h5py.string_dtype())))
ATTRIBUTES = ["format", "format_version", "created", "name", "robot", "frame", "joint_names", "joint_coordinates",
              "task", "task_dir", "status", "redplan_version"]


@st.composite
def plan_edits(draw, size: int):
    kind = draw(st.sampled_from(["flip", "flip", "truncate", "attribute", "dataset", "remove"]))
    if kind == "flip":
        return kind, [(draw(st.integers(0, size - 1)), draw(st.integers(1, 255)))
                      for _ in range(draw(st.integers(1, 4)))]
    if kind == "truncate":
        return kind, draw(st.integers(0, size - 1))
    if kind == "attribute":
        return kind, (draw(st.sampled_from(ATTRIBUTES)), draw(GARBAGE))
    return kind, draw(st.sampled_from(["trajectory/t", "trajectory/q", "trajectory/qd", "trajectory/tau",
                                       "path/q", "path/t", "path/s", "notes", "trajectory/velocity_limit"]))


def _damage(path: Path, raw: bytes, edit) -> None:
    kind, what = edit
    if kind == "flip":
        data = bytearray(raw)
        for offset, mask in what:
            data[offset] ^= mask
        path.write_bytes(bytes(data))
        return
    if kind == "truncate":
        path.write_bytes(raw[:what])
        return
    path.write_bytes(raw)
    with h5py.File(path, "r+") as f:
        if kind == "attribute":
            f.attrs[what[0]] = what[1]
        elif what in f:
            shape = f[what].shape
            del f[what]
            if kind == "dataset":
                f.create_dataset(what, data=np.full(shape[:1] + (3,) * (len(shape) > 1), np.nan))


@given(data=st.data())
@FUZZ
def test_a_damaged_plan_is_exit_2_or_exports_what_the_original_does(original, tmp_path, data):
    plan, raw, csv = original
    edit = data.draw(plan_edits(len(raw)))
    damaged, out = tmp_path / "d.h5", tmp_path / "d.csv"
    out.unlink(missing_ok=True)
    _damage(damaged, raw, edit)
    code, _ = _invoke("inspect", damaged)
    assert code in (0, 2)
    code, text = _invoke("export", damaged, "-o", out)
    assert code in (0, 2), text
    if code == 0:
        assert out.read_bytes() == csv, f"{edit}: exported different numbers without an error"
    else:
        assert not out.exists()


CUBE = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"


@st.composite
def mesh_files(draw):
    suffix = draw(st.sampled_from([".obj", ".stl", ".dae", ".ply", ""]))
    base = draw(st.sampled_from([CUBE, b"solid x\nendsolid x\n", b"<?xml version='1.0'?><COLLADA/>", b"ply\n",
                                 b"\0" * 80 + (1).to_bytes(4, "little") + b"\0" * 50]))
    data = bytearray(base)
    for _ in range(draw(st.integers(0, 6))):
        if data and draw(st.booleans()):
            data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
        else:
            data[draw(st.integers(0, len(data))):0] = draw(st.binary(max_size=12))
    return suffix, bytes(data[: draw(st.integers(0, len(data)))] if draw(st.booleans()) else data)


@given(mesh=mesh_files())
@FUZZ
def test_a_damaged_mesh_file_plans_or_is_exit_2_naming_it(tmp_path, mesh):
    suffix, data = mesh
    (tmp_path / f"m{suffix}").write_bytes(data)
    task = {"robot": {"model": "planar3r", "joint_coordinates": "absolute"},
            "path": {"coordinates": ["x", "y"], "time": [0, 1], "samples": 10,
                     "line": {"start": [1.5, 0.5], "end": [1.6, 0.4]}},
            "initial": "optimal", "redundancy": {"tasks": [{"criterion": "gravity"}]}, "timing": {"method": "none"},
            "environment": {"obstacles": [{"name": "part", "shape": "mesh", "file": f"m{suffix}",
                                           "position": [2, 2, 0]}]}}
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(task))
    code, text = _invoke("check", tmp_path / "t.yaml")
    assert code in (0, 2)
    if code == 2:
        assert "environment.obstacles[0].file" in text, text


def test_the_fuzzer_sees_the_plan_it_damages(original, tmp_path):
    """The flip strategy reaches the datasets: a flip inside /trajectory/q is caught."""
    plan, raw, _ = original
    with h5py.File(plan, "r") as f:
        info = f["trajectory/q"].id.get_chunk_info(0)
    damaged = tmp_path / "d.h5"
    _damage(damaged, raw, ("flip", [(info.byte_offset + 3, 0x40)]))
    assert _invoke("export", damaged, "-o", tmp_path / "d.csv")[0] == 2
    shutil.copy(plan, tmp_path / "same.h5")
    assert _invoke("export", tmp_path / "same.h5", "-o", tmp_path / "same.csv")[0] == 0
