"""Plan files read back are verified: every numeric dataset carries HDF5's Fletcher-32 checksum
(a flipped byte is exit 2, not a wrong number exported), and the plan's structure is checked
(shapes, types, finite numbers, increasing time) before any command uses it."""

from __future__ import annotations

import shutil

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from cli.main import cli
from tests.helpers import PATENT


@pytest.fixture(scope="module")
def plan_file(case_3_2_plan):
    return case_3_2_plan


def _copy(plan_file, tmp_path):
    p = tmp_path / "p.h5"
    shutil.copy(plan_file, p)
    return p


def test_every_numeric_dataset_has_a_checksum(plan_file):
    with h5py.File(plan_file, "r") as f:
        unchecked = []
        f.visititems(lambda k, o: unchecked.append(k) if isinstance(o, h5py.Dataset) and o.dtype.kind in "biuf"
                     and o.size and not o.fletcher32 else None)
    assert not unchecked


@pytest.mark.parametrize("dataset", ["trajectory/q", "path/q", "path/criteria/gravity"])
def test_a_flipped_byte_inside_a_dataset_is_exit_2(plan_file, tmp_path, dataset):
    p = _copy(plan_file, tmp_path)
    with h5py.File(p, "r") as f:
        info = f[dataset].id.get_chunk_info(0)
        offset, size = info.byte_offset, info.size
    raw = bytearray(p.read_bytes())
    raw[offset + size // 2] ^= 0x10
    p.write_bytes(bytes(raw))
    for args in (["inspect", str(p)], ["export", str(p), "-o", str(tmp_path / "out.csv")]):
        res = CliRunner().invoke(cli, args)
        assert res.exit_code == 2, (args, res.output)
        assert "Traceback" not in res.output
    assert not (tmp_path / "out.csv").exists()


@pytest.mark.parametrize("edit, words", [
    (lambda f: f["trajectory/t"].__setitem__(slice(5, 6), -1.0), "time does not increase"),
    (lambda f: f["trajectory/q"].__setitem__((3, 0), np.nan), "non-finite"),
    (lambda f: f.attrs.__setitem__("joint_names", 7), "joint_names"),
    (lambda f: f.attrs.__setitem__("format_version", True), "format_version"),
    (lambda f: f.attrs.__setitem__("created", "garbage"), "created"),
    (lambda f: f.attrs.__setitem__("created", "9999-01-01T00:00:00+00:00"), "future"),
], ids=["time backwards", "nan", "joint_names a number", "format_version a boolean", "created garbage",
        "created in 9999"])
def test_a_plan_edited_out_of_shape_is_exit_2_naming_what(plan_file, tmp_path, edit, words):
    p = _copy(plan_file, tmp_path)
    with h5py.File(p, "r+") as f:
        edit(f)
    res = CliRunner().invoke(cli, ["export", str(p), "-o", str(tmp_path / "out.csv")])
    assert res.exit_code == 2 and words in res.output, res.output
    assert not (tmp_path / "out.csv").exists()


def test_a_dataset_of_the_wrong_width_is_exit_2(plan_file, tmp_path):
    p = _copy(plan_file, tmp_path)
    with h5py.File(p, "r+") as f:
        tau = f["trajectory/tau"][()]
        del f["trajectory/tau"]
        f.create_dataset("trajectory/tau", data=tau[:, :2])
    res = CliRunner().invoke(cli, ["inspect", str(p)])
    assert res.exit_code == 2 and "trajectory/tau" in res.output, res.output


@pytest.mark.parametrize("command, suffix", [("export", ".csv"), ("export", ".json"), ("view", ".html"),
                                             ("plot", ".png")])
def test_a_file_name_too_long_for_the_file_system_is_exit_2(plan_file, tmp_path, command, suffix):
    out = tmp_path / ("a" * 300 + suffix)
    res = CliRunner().invoke(cli, [command, str(plan_file), "-o", str(out)])
    assert res.exit_code == 2 and "--output" in res.output and "longer than" in res.output, res.output


def test_a_plan_name_too_long_is_exit_2_before_planning(tmp_path):
    res = CliRunner().invoke(cli, ["plan", str(PATENT / "case_3_3_inertia.yaml"), "-o", str(tmp_path / ("a" * 300
                                                                                                        + ".h5"))])
    assert res.exit_code == 2 and "longer than" in res.output, res.output
