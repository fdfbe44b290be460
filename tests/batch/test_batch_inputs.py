"""Batch inputs: --workers bounded, a misspelt criterion in --criteria-file refused, the same task
given twice planned once; an export slot holding a user's CSV is not replaced."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from cli.main import cli
from planner.batch.run import expand_tasks
from tests.helpers import PATENT


def test_negative_workers_and_a_misspelt_criterion_are_exit_2(tmp_path):
    task = str(PATENT / "case_3_3_inertia.yaml")
    res = CliRunner().invoke(cli, ["batch", task, "-o", str(tmp_path / "b"), "--workers", "-1"])
    assert res.exit_code == 2 and "--workers" in res.output, res.output
    crit = tmp_path / "c.yaml"
    crit.write_text("gravty: {weights: [0, 0, 1]}\n")
    res = CliRunner().invoke(cli, ["batch", task, "-o", str(tmp_path / "b"), "--criteria-file", str(crit)])
    assert res.exit_code == 2 and "--criteria-file" in res.output and "gravity" in res.output, res.output


def test_the_same_task_by_two_paths_is_one_job(tmp_path):
    f = PATENT / "case_3_3_inertia.yaml"
    other = PATENT.parent / "patent" / ".." / "patent" / f.name
    assert expand_tasks([f, other, PATENT]).count(f) == 1
    assert len(expand_tasks([f, other])) == 1


@pytest.mark.parametrize("text, replaced", [
    ("t,q.q1,q.q2,q.q3,qd.q1,qd.q2,qd.q3,qdd.q1,qdd.q2,qdd.q3,tau.q1,tau.q2,tau.q3\n" + ",".join(["0.0"] * 13) + "\n",
     True),
    ("t,q.left,my notes\n1,2,3\n", False),
    ("t,q.q1,q.q2,q.q3,qd.q1,qd.q2,qd.q3,qdd.q1,qdd.q2,qdd.q3,tau.q1,tau.q2,tau.q3\nsome,words\n", False),
])
def test_an_export_replaces_only_an_earlier_export(tmp_path, text, replaced):
    plan = tmp_path / "p.h5"
    res = CliRunner().invoke(cli, ["plan", str(PATENT / "case_3_3_inertia.yaml"), "-o", str(plan)])
    assert res.exit_code == 0, res.output
    out = tmp_path / "out.csv"
    out.write_text(text)
    res = CliRunner().invoke(cli, ["export", str(plan), "-o", str(out)])
    assert (res.exit_code == 0) == replaced, res.output
    assert (out.read_text() == text) != replaced


def test_workers_are_bounded_by_the_jobs_and_the_cores(tmp_path, monkeypatch):
    import os

    import planner.batch.run as run

    seen = []
    monkeypatch.setattr(run, "_execute", lambda todo, workers, scheduler, progress: seen.append(workers) or [])
    run.run_batch([PATENT / "case_3_3_inertia.yaml"], ["gravity"], tmp_path / "b", workers=1000)
    assert seen == [min(2, os.cpu_count() or 1)]  # two jobs: as written and under gravity


def _junk_server():
    """A local port that answers every connection with bytes that are not Dask's protocol."""
    import socket
    import threading

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    srv.settimeout(30)

    def serve():
        for _ in range(8):
            try:
                conn, _ = srv.accept()
            except OSError:
                return
            with conn:
                conn.sendall(b"\xff" * 64 + b"HTTP/1.1 200 OK\r\n\r\nnot dask")

    threading.Thread(target=serve, daemon=True).start()
    return srv


@pytest.mark.parametrize("address", ["inproc://x:1", "tcp://127.0.0.1:1", "junk"])
def test_a_scheduler_address_that_is_not_one_is_exit_2_at_once(tmp_path, address):
    import time

    if address == "junk":
        srv = _junk_server()
        address = f"tcp://127.0.0.1:{srv.getsockname()[1]}"
    t0 = time.perf_counter()
    res = CliRunner().invoke(cli, ["batch", str(PATENT / "case_3_3_inertia.yaml"), "-o", str(tmp_path / "b"),
                                   "--scheduler", address])
    assert res.exit_code == 2 and "--scheduler" in res.output, res.output
    assert time.perf_counter() - t0 < 60


@pytest.mark.parametrize("kind", ["link", "fifo", "user's file"])
def test_a_batch_folder_summary_slot_that_is_not_the_batchs_own_is_refused(tmp_path, kind):
    import os

    out = tmp_path / "b"
    out.mkdir()
    outside = tmp_path / "outside.md"
    outside.write_text("mine")
    slot = out / ("timings.csv" if kind == "fifo" else "summary.md")
    if kind == "link":
        slot.symlink_to(outside)
    elif kind == "fifo":
        os.mkfifo(slot)
    else:
        slot.write_text("my summary")
    res = CliRunner().invoke(cli, ["batch", str(PATENT / "case_3_3_inertia.yaml"), "-o", str(out)])
    assert res.exit_code == 2 and "--output" in res.output, res.output
    assert outside.read_text() == "mine" and (kind == "fifo" or slot.read_text() in ("mine", "my summary"))
