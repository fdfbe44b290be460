"""Batch (issue 7): local pool and a real Dask cluster agree; failures, reruns, the diagonal."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
from click.testing import CliRunner

from cli.main import cli
from planner.batch.run import run_batch
from tests.helpers import PATENT

CRITERIA = ["gravity", "compliance", "manipulability"]


@pytest.fixture(scope="module")
def tasks(tmp_path_factory) -> list[Path]:
    folder = tmp_path_factory.mktemp("tasks")
    out = []
    for name in ("case_3_2_gravity.yaml", "case_3_4_compliance.yaml"):
        text = (PATENT / name).read_text().replace("samples: 200", "samples: 60")
        p = folder / name
        p.write_text(text)
        out.append(p)
    return out


@pytest.fixture(scope="module")
def local(tasks, tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    return out, run_batch(tasks, CRITERIA, out, workers=2)


def _rows(path: Path) -> list[dict]:
    with path.open() as f:
        return list(csv.DictReader(f))


def test_local_and_dask_summaries_are_equal(local, tasks, tmp_path):
    distributed = pytest.importorskip("distributed")
    out_local, rep = local
    assert rep.planned == 8 and rep.failed == 0
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://")
        rep2 = run_batch(tasks, CRITERIA, tmp_path, scheduler=cluster.scheduler_address)
    assert rep2.planned == 8
    assert (tmp_path / "summary.csv").read_text() == (out_local / "summary.csv").read_text()
    assert (tmp_path / "summary.md").read_text() == (out_local / "summary.md").read_text()
    assert (tmp_path / "summary.png").stat().st_size > 10_000


def test_rerun_plans_nothing_and_keeps_summary(local, tasks):
    out, _ = local
    before = (out / "summary.csv").read_text()
    rep = run_batch(tasks, CRITERIA, out, workers=2)
    assert rep.planned == 0 and rep.skipped == 8
    assert (out / "summary.csv").read_text() == before


def test_a_plan_made_by_other_code_is_not_reused(local, tasks, monkeypatch):
    import planner.batch.run as batch_run

    out, _ = local
    assert all(batch_run.finished_row(j) is not None for j in batch_run.make_jobs(tasks, CRITERIA, out))
    monkeypatch.setattr(batch_run, "source_digest", lambda: "0" * 16)  # as if a module had changed
    assert all(batch_run.finished_row(j) is None for j in batch_run.make_jobs(tasks, CRITERIA, out))


def test_diagonal(local):
    out, _ = local
    rows = [r for r in _rows(out / "summary.csv") if r["status"] not in ("error", "n/a")]
    for task in {r["task"] for r in rows}:
        group = [r for r in rows if r["task"] == task]
        for c in CRITERIA:
            mine = float(next(r for r in group if r["criterion"] == c)[f"{c}_int"])
            others = [float(r[f"{c}_int"]) for r in group]
            best = max(others) if c == "manipulability" else min(others)
            assert abs(mine - best) <= 1e-6 * abs(best), (task, c, mine, best)


def test_failing_job_is_a_row_and_exit_1(tasks, tmp_path):
    bad = tmp_path / "unreachable.yaml"
    bad.write_text(tasks[1].read_text().replace('y: 0.5*(1 - cos(0.5*t))', 'y: 3*(1 - cos(0.5*t))'))
    res = CliRunner().invoke(cli, ["batch", str(tasks[1]), str(bad), "--criteria", "gravity", "-o",
                                   str(tmp_path / "out"), "--workers", "1"])
    assert res.exit_code == 1, res.output
    rows = _rows(tmp_path / "out" / "summary.csv")
    status = {r["job"]: r["status"] for r in rows}
    assert status["unreachable__gravity"] == "error" and status["unreachable__as_written"] == "error"
    assert status["case_3_4_compliance__gravity"] in ("optimal", "fallback")
    err = next(r["error"] for r in rows if r["job"] == "unreachable__gravity")
    assert "sample" in err
    assert "failed 2" in res.output


def test_criterion_that_cannot_apply_is_not_a_failure(tasks, tmp_path):
    rep = run_batch([tasks[1]], ["joint_limits"], tmp_path, workers=1)
    st = {r["criterion"]: r["status"] for r in rep.rows}
    assert st["joint_limits"] == "n/a" and rep.failed == 0
