"""Notes are data: every note the plans of the patent's cases carry is a record of a declared
kind with declared data, written to the plan file's /notes and read back by `redplan inspect`."""

from __future__ import annotations

import json

import h5py
import pytest
from click.testing import CliRunner

from cli.main import cli
from planner.diagnostics import NOTE_DATA, NoteKind
from planner.io.planfile import DIGEST_ATTR, content_digest


def test_every_note_kind_declares_its_data():
    assert set(NOTE_DATA) == set(NoteKind)


def test_the_notes_of_the_patent_plans_carry_only_declared_data(plans):
    seen = set()
    for r in plans.values():
        for note in r.notes:
            seen.add(note.kind)
            assert set(note.data) <= set(NOTE_DATA[note.kind]), (note.kind, note.data)
            rec = note.record()
            assert json.loads(json.dumps(rec, allow_nan=False)) == rec
            assert "{" not in note.text and "np." not in note.text, note.text  # a sentence, not a repr
    assert NoteKind.FALLBACK in seen


@pytest.fixture(scope="module")
def planned(case_3_2_plan):
    return case_3_2_plan


def test_the_plan_file_holds_every_note_as_a_json_record(planned):
    with h5py.File(planned, "r") as f:
        records = [json.loads(x) for x in f["notes"].asstr()[()]]
        messages = [m.decode() if isinstance(m, bytes) else m for m in f.attrs["messages"]]
    assert records and all(set(r) == {"kind", "samples", "data", "text"} for r in records)
    kinds = [r["kind"] for r in records]
    assert "fallback" in kinds and "timing_retry" in kinds  # the plan's notes, then the time law's
    assert [r["text"] for r in records][: len(messages)] == messages
    fallback = next(r for r in records if r["kind"] == "fallback")
    assert fallback["data"]["count"] == len(fallback["samples"]) > 0
    retry = next(r for r in records if r["kind"] == "timing_retry")
    assert all(v > 1 for v in retry["data"]["over"].values())


def test_inspect_json_is_the_whole_summary_with_the_notes(planned):
    res = CliRunner().invoke(cli, ["inspect", "--json", str(planned)])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.output)
    assert summary["samples"] == 200 and summary["status"] == "fallback"
    assert summary["solver"]["worst_task_error"] < 1e-9
    assert {"gravity", "manipulability"} <= set(summary["criteria"])
    with h5py.File(planned, "r") as f:
        assert summary["notes"] == [json.loads(x) for x in f["notes"].asstr()[()]]
    text = CliRunner().invoke(cli, ["inspect", str(planned)]).output
    assert "notes:" in text and "fallback: the top-priority kinematic function" in text


def test_a_note_that_is_not_a_record_is_a_bad_plan_file(planned, tmp_path):
    bad = tmp_path / "bad.h5"
    bad.write_bytes(planned.read_bytes())
    with h5py.File(bad, "r+") as f:
        del f["notes"]
        f.create_dataset("notes", data=["not json"], dtype=h5py.string_dtype())
    res = CliRunner().invoke(cli, ["inspect", str(bad)])
    assert res.exit_code == 2 and "content_sha256" in res.output, res.output  # edited since written
    with h5py.File(bad, "r+") as f:  # crafted: its digest made to match
        f.attrs[DIGEST_ATTR] = content_digest(f)
    res = CliRunner().invoke(cli, ["inspect", str(bad)])
    assert res.exit_code == 2 and "notes" in res.output, res.output
