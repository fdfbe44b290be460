"""Hostile and careless input (issue 17): every case ends with the expected exit code, a
message naming the field, no traceback, and nothing written or replaced.

Each case is a function of a temporary folder that returns the command's arguments; the
table says the exit code, a text the message must contain, and which files the run must
leave as they were. Files named `keep*` are snapshotted before the run and compared after.
"""

from __future__ import annotations

import copy
import os
import socket
import stat
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cli.main import cli
from tests.helpers import PATENT, ROOT

BASE = yaml.safe_load((PATENT / "case_3_3_inertia.yaml").read_text())
BASE["path"]["samples"] = 20
BASE.pop("output")
BASE["timing"] = {"method": "none"}


def task(**changes) -> dict:
    """BASE with dotted keys (a__b) replaced."""
    d = copy.deepcopy(BASE)
    for dotted, value in changes.items():
        *parents, last = dotted.split("__")
        node = d
        for k in parents:
            node = node.setdefault(k, {})
        node[last] = value
    return d


def write(folder: Path, data: dict | str | bytes, name: str = "task.yaml") -> Path:
    p = folder / name
    if isinstance(data, bytes):
        p.write_bytes(data)
    else:
        p.write_text(data if isinstance(data, str) else _text(data))
    return p


def invoke(*args) -> tuple[int, str]:
    res = CliRunner().invoke(cli, list(map(str, args)))
    out = res.output + (res.stderr if res.stderr_bytes is not None else "")
    assert "Traceback" not in out, out
    assert res.exit_code != 3, out
    return res.exit_code, out


BOMB = ('a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]\n'
        + "".join(f"{chr(98 + i)}: &{chr(98 + i)} [" + ",".join([f"*{chr(97 + i)}"] * 9) + "]\n" for i in range(9)))


def _text(d: dict) -> str:
    """YAML of d; the strings "NAN" and "INF" become YAML's .nan and .inf."""
    return yaml.safe_dump(d).replace("'NAN'", ".nan").replace("'INF'", ".inf")


GRAVITY = [{"criterion": "gravity"}]


@dataclass(frozen=True)
class Case:
    name: str
    args: Callable[[Path], list]
    code: int
    says: str  # the message names this (a field, mostly)


def _panda(**robot) -> dict:
    d = yaml.safe_load((PATENT.parent / "robots" / "panda_pose_line_gravity.yaml").read_text())
    d.pop("output", None)
    d["robot"].update(robot)
    return d


def _fifo(tmp: Path) -> Path:
    p = tmp / "keep_fifo.h5"
    os.mkfifo(p)
    return p


def _socket(tmp: Path) -> Path:
    p = tmp / "keep_sock.h5"
    s = socket.socket(socket.AF_UNIX)
    s.bind(str(p))
    return p


def _not_a_plan(tmp: Path) -> Path:
    p = tmp / "keep_notes.h5"
    p.write_text("my notes, not a plan")
    return p


def _task_as_h5(tmp: Path) -> list:
    t = write(tmp, task(), "keep_task.h5")
    return ["plan", t, "-o", t]


CASES = [
    # files that must never be replaced
    Case("-o a character device", lambda t: ["plan", write(t, task()), "-o", "/dev/null"], 2, "system path"),
    Case("-o a FIFO", lambda t: ["plan", write(t, task()), "-o", _fifo(t)], 2, "not a regular file"),
    Case("-o a socket", lambda t: ["plan", write(t, task()), "-o", _socket(t)], 2, "not a regular file"),
    Case("-o the task file (yaml)", lambda t: ["plan", write(t, task(), "keep.yaml"), "-o", t / "keep.yaml"], 2,
         "--output"),
    Case("-o the task file (h5)", _task_as_h5, 2, "task file itself"),
    Case("-o a file that is not a plan", lambda t: ["plan", write(t, task()), "-o", _not_a_plan(t)], 2,
         "not a redplan plan"),
    Case("output: outside, not .h5", lambda t: ["check", write(t, task(output="../../../../tmp/x.txt"))], 2,
         "output"),
    Case("output: an existing non-plan", lambda t: ["plan", write(t, task(output=str(_not_a_plan(t))))], 2,
         "not a redplan plan"),
    Case("--plot with a text suffix", lambda t: ["plan", write(t, task()), "-o", t / "p.h5", "--plot",
                                                 t / "fig.txt"], 2, "--plot"),
    Case("-o under /proc", lambda t: ["plan", write(t, task()), "-o", "/proc/self/x.h5"], 2, "system path"),
    Case("-o under /sys", lambda t: ["plan", write(t, task()), "-o", "/sys/x.h5"], 2, "system path"),
    # resource bombs
    Case("alias bomb", lambda t: ["check", write(t, BOMB)], 2, "expands to more than"),
    Case("samples 1e8", lambda t: ["check", write(t, task(path__samples=100_000_000))], 2, "path.samples"),
    Case("samples 1e9", lambda t: ["check", write(t, task(path__samples=1_000_000_000))], 2, "path.samples"),
    Case("samples 30 digits", lambda t: ["check", write(t, _text(task()).replace("samples: 20",
                                                                                 "samples: " + "9" * 30))],
         2, "path.samples"),
    Case("--samples 20 digits", lambda t: ["plan", write(t, task()), "--samples", "9" * 20], 2, "--samples"),
    Case("timing.dt 1e-7 (path)", lambda t: ["plan", write(t, task(timing={"method": "path", "dt": 1e-7})), "-o",
                                             t / "p.h5"], 2, "timing.dt"),
    Case("timing.dt 1e-7 (toppra)", lambda t: ["plan", write(t, task(timing={
        "method": "toppra", "dt": 1e-7, "velocity_limit": [2, 2, 2], "acceleration_limit": [10, 10, 10]})), "-o",
        t / "p.h5"], 2, "timing.dt"),
    Case("timing.gridpoints 1e7", lambda t: ["check", write(t, task(timing={"gridpoints": 10_000_000}))], 2,
         "timing.gridpoints"),
    Case("planar5000r", lambda t: ["check", write(t, task(robot__model="planar5000r"))], 2, "robot.model"),
    Case("a 300,000-element list", lambda t: ["check", write(t, _text(task()) + "description: [" + ",".join(
        ["0"] * 300_000) + "]\n")], 2, "description"),
    Case("nested 1000 deep", lambda t: ["check", write(t, _text(task()) + "description: " + "[" * 1000 + "]" * 1000
                                                       + "\n")], 2, "nest"),
    Case("nested 60 deep", lambda t: ["check", write(t, _text(task()) + "description: " + "[" * 60 + "]" * 60
                                                     + "\n")], 2, "description"),
    Case("1000 summed terms", lambda t: ["check", write(t, task(path__expression={
        "x": "1.5" + "+0*t" * 1000, "y": "(sqrt(3)/2)*cos(0.5*t)"}))], 0, "ok"),
    Case("400-digit literal", lambda t: ["check", write(t, task(path__expression={"x": "9" * 400, "y": "0"}))], 2,
         "path.expression.x"),
    # values that must be rejected
    Case("duplicate samples", lambda t: ["check", write(t, _text(task()).replace("samples: 20",
                                                                                 "samples: 20\n  samples: 30"))], 2,
         "path.samples"),
    Case("duplicate robot", lambda t: ["check", write(t, _text(task()) + "robot: {model: planar4r}\n")], 2, "robot"),
    Case("samples: true", lambda t: ["check", write(t, task(path__samples=True))], 2, "path.samples"),
    Case("nan initial angle", lambda t: ["check", write(t, task(initial={"angles": [60, -60, "NAN"]}))], 2,
         "initial.angles[2]"),
    Case("inf link length", lambda t: ["check", write(t, task(robot__links={"lengths": [1, 1, "INF"]}))], 2,
         "robot.links.lengths[2]"),
    Case("nan link mass", lambda t: ["check", write(t, task(robot__links={"masses": [1, "NAN", 1]}))], 2,
         "robot.links.masses[1]"),
    Case("nan weight", lambda t: ["check", write(t, task(redundancy={"tasks": [{"criterion": "gravity",
                                                                               "weight": "NAN"}]}))],
         2, "redundancy.tasks[0].weight"),
    Case("inf smoothness", lambda t: ["check", write(t, task(redundancy={"smoothness": "INF", "tasks": GRAVITY}))],
         2, "redundancy.smoothness"),
    Case("nan dt", lambda t: ["check", write(t, task(timing={"dt": "NAN"}))], 2, "timing.dt"),
    Case("inf payload", lambda t: ["check", write(t, task(timing={"payload": "INF"}))], 2, "timing.payload"),
    Case("inf time", lambda t: ["check", write(t, task(path__time=[0, "INF"]))], 2, "path.time"),
    Case("weights: heavy", lambda t: ["check", write(t, task(redundancy={"tasks": [{"criterion": "gravity",
                                                                                   "weights": "heavy"}]}))], 2,
         "redundancy.tasks[0].weights"),
    Case("lock outside its limits", lambda t: ["check", write(t, _panda(lock={"panda_joint7": 400}))], 2,
         "robot.lock.panda_joint7"),
    Case("nan lock", lambda t: ["check", write(t, _panda(lock={"panda_joint7": "NAN"}))], 2,
         "robot.lock.panda_joint7"),
    Case("negative link length", lambda t: ["check", write(t, task(robot__links={"lengths": [1, -1, 1]}))], 2,
         "robot.links.lengths"),
    Case("NUL in the name", lambda t: ["check", write(t, task(name="a\0b"))], 2, "name"),
    Case("not UTF-8", lambda t: ["check", write(t, b"name: caf\xe9\n" + _text(task()).encode())], 2, "UTF-8"),
    Case("a FIFO as the task", lambda t: ["check", _fifo(t)], 2, "not a regular file"),
    Case("--scheduler not a url", lambda t: ["batch", write(t, task()), "-o", t / "b", "--scheduler", "not a url"],
         2, "--scheduler"),
    Case("a number as an expression", lambda t: ["check", write(t, task(path__expression={
        "x": 1.5, "y": "(sqrt(3)/2)*cos(0.5*t)"}))], 0, "ok"),
    Case("an impossible max_step", lambda t: ["plan", write(t, task(redundancy={
        "max_step": 1e-9, "tasks": [{"criterion": "gravity"}]})), "-o", t / "p.h5"], 1, "redundancy.max_step"),
    # plan files read back
    Case("inspect: missing datasets", lambda t: ["inspect", _plan_like(t, drop="path/q")], 2, "path/q"),
    Case("inspect: format_version 99", lambda t: ["inspect", _plan_like(t, version=99)], 2, "format_version"),
    Case("inspect: a huge sparse dataset", lambda t: ["inspect", _plan_like(t, huge=True)], 2, "GiB"),
    Case("inspect: a corrupted chunk", lambda t: ["inspect", _plan_like(t, corrupt=True)], 2, "cannot be read"),
    Case("plot: missing datasets", lambda t: ["plot", _plan_like(t, drop="trajectory/q"), "-o", t / "f.png"], 2,
         "trajectory/q"),
    Case("inspect: a YAML file", lambda t: ["inspect", write(t, task())], 2, "PLAN"),
]


def _plan_like(tmp: Path, *, drop: str | None = None, version: int = 1, huge: bool = False,
               corrupt: bool = False) -> Path:
    """A file that claims to be a plan: the contract's attributes and datasets, with one defect."""
    from planner.io.planfile import REQUIRED_ATTRS, REQUIRED_DATASETS

    p = tmp / "keep_plan.h5"
    with h5py.File(p, "w") as f:
        f.attrs["format"] = "redplan-plan"
        for a in REQUIRED_ATTRS:
            f.attrs[a] = "x"
        f.attrs["format_version"] = version
        f.attrs["joint_names"] = np.array(["q1", "q2", "q3"], dtype=object)
        for d in REQUIRED_DATASETS:
            if d != drop:
                f.create_dataset(d, data=np.zeros((4, 3)) if d.endswith("/q") else np.zeros(4))
        if huge:
            f.create_dataset("path/huge", shape=(10**10,), dtype="f8", chunks=(1024,))
        if corrupt:
            f.create_dataset("path/packed", data=np.arange(100_000.0), chunks=(10_000,), compression="gzip")
    if corrupt:
        with h5py.File(p, "r") as f:
            offset = f["path/packed"].id.get_chunk_info(0).byte_offset
        with p.open("r+b") as fh:
            fh.seek(offset + 10)
            fh.write(b"\xff" * 64)
    return p


def _snapshot(tmp: Path) -> dict[str, tuple[int, bytes | None]]:
    out = {}
    for p in tmp.rglob("keep*"):
        mode = p.lstat().st_mode
        out[p.name] = (stat.S_IFMT(mode), p.read_bytes() if stat.S_ISREG(mode) else None)
    return out


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_hostile_input(case: Case, tmp_path: Path):
    args = case.args(tmp_path)
    before = _snapshot(tmp_path)
    null = os.stat("/dev/null")
    h5_before = {p for p in tmp_path.rglob("*.h5") if not p.name.startswith("keep")}
    code, text = invoke(*args)
    assert code == case.code, text
    assert case.says in text, text
    assert _snapshot(tmp_path) == before  # nothing replaced
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode) and os.stat("/dev/null").st_rdev == null.st_rdev
    if code:
        h5_after = {p for p in tmp_path.rglob("*.h5") if not p.name.startswith("keep")}
        assert h5_after == h5_before  # nothing written
        assert not list(tmp_path.rglob("*.tmp"))
    assert len(text) < 5000


def test_5000_unary_minus_plan_or_name_the_field(tmp_path):
    """Valid, so it plans where Python's parser takes it (its depth limit follows the
    recursion limit); otherwise exit 2 naming the field, never a RecursionError."""
    x = "-" * 5000 + "1.5"
    code, text = invoke("check", write(tmp_path, task(path__expression={"x": x, "y": "(sqrt(3)/2)*cos(0.5*t)"})))
    assert (code, "ok") == (0, text[:2]) or (code == 2 and "path.expression.x" in text), text


def test_force_replaces_a_file_that_is_not_a_plan_but_never_the_task_file(tmp_path):
    t = write(tmp_path, task())
    notes = _not_a_plan(tmp_path)
    code, text = invoke("plan", t, "-o", notes, "--force")
    assert code == 0, text
    from planner.io.planfile import read_plan

    assert read_plan(notes).attrs["format"] == "redplan-plan"
    h5task = write(tmp_path, task(), "task.h5")
    code, text = invoke("plan", h5task, "-o", h5task, "--force")
    assert code == 2 and "task file itself" in text


def test_a_plan_follows_the_umask_and_replaces_an_earlier_plan(tmp_path):
    t = write(tmp_path, task())
    out = tmp_path / "p.h5"
    old = os.umask(0o027)
    try:
        assert invoke("plan", t, "-o", out)[0] == 0
        assert stat.S_IMODE(out.stat().st_mode) == 0o640
        assert invoke("plan", t, "-o", out)[0] == 0  # an earlier plan is replaced
    finally:
        os.umask(old)


def test_stale_temporaries_of_a_killed_writer_are_removed(tmp_path):
    """A SIGKILLed writer leaves `.p.h5.<pid>.<random>.tmp`; the next write of p.h5 removes it
    (and leaves a live process's temporary and other files alone)."""
    from planner.io.destination import remove_stale_temporaries

    dead = 2**22 + 12345  # above the kernel's pid_max default
    stale = tmp_path / f".p.h5.{dead}.abc.tmp"
    live = tmp_path / f".p.h5.{os.getpid()}.def.tmp"
    other = tmp_path / f".q.h5.{dead}.ghi.tmp"
    for p in (stale, live, other):
        p.write_text("")
    assert remove_stale_temporaries(tmp_path / "p.h5") == [stale]
    assert live.exists() and other.exists() and not stale.exists()
    t = write(tmp_path, task())
    stale.write_text("")
    assert invoke("plan", t, "-o", tmp_path / "p.h5")[0] == 0
    assert not stale.exists()


def test_an_interrupt_during_the_write_keeps_the_earlier_plan(tmp_path, monkeypatch):
    t = write(tmp_path, task())
    out = tmp_path / "p.h5"
    assert invoke("plan", t, "-o", out)[0] == 0
    before = out.read_bytes()
    import planner.io.hdf5 as export

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(export, "link_points", interrupted)  # inside write_plan
    code, text = invoke("plan", t, "-o", out)
    assert code == 130 and "interrupted" in text
    assert out.read_bytes() == before and not list(tmp_path.glob(".*.tmp"))


def test_a_full_disk_is_exit_2_and_keeps_the_earlier_plan(tmp_path):
    """A file size limit (ulimit -f) stops the write: exit 2 with a message, the earlier plan
    intact, no temporary left."""
    import resource
    import subprocess
    import sys

    t = write(tmp_path, task())
    out = tmp_path / "p.h5"
    assert invoke("plan", t, "-o", out)[0] == 0
    before = out.read_bytes()

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, 20_000))

    proc = subprocess.run([sys.executable, "-m", "cli.main", "plan", str(t), "-o", str(out)], preexec_fn=limit,
                          capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert "cannot write" in proc.stderr and "Traceback" not in proc.stderr
    assert out.read_bytes() == before and not list(tmp_path.glob(".*.tmp"))


def test_control_characters_are_escaped_when_echoed(tmp_path):
    code, text = invoke("check", write(tmp_path, task(name="\x1b[31mred")))
    assert code == 2 and "\x1b" not in text and "\\x1b" in text
    code, text = invoke("check", write(tmp_path, task(name="abc\u202edef")))
    assert code == 0 and "\u202e" not in text and "\\u202e" in text


# ---- batches ------------------------------------------------------------------------

def test_batch_tasks_with_the_same_file_name_get_distinct_jobs_and_a_rerun_skips_them(tmp_path):
    from planner.batch.run import run_batch

    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    write(a, task(), "x.yaml")
    write(b, task(path__samples=12), "x.yaml")
    out = tmp_path / "out"
    rep = run_batch([a / "x.yaml", b / "x.yaml"], [], out, workers=1)
    assert rep.planned == 2 and sorted(p.name for p in out.glob("*.h5")) == ["a-x__as_written.h5",
                                                                             "b-x__as_written.h5"]
    again = run_batch([a / "x.yaml", b / "x.yaml"], [], out, workers=1)
    assert again.skipped == 2 and again.planned == 0


def test_a_task_that_is_not_utf8_fails_its_job_not_the_batch(tmp_path):
    folder = tmp_path / "tasks"
    folder.mkdir()
    write(folder, task(), "good.yaml")
    write(folder, b"name: caf\xe9\n", "bad.yaml")
    code, text = invoke("batch", folder, "-o", tmp_path / "out", "--workers", "1")
    assert code == 1 and "UTF-8" in text
    assert (tmp_path / "out" / "good__as_written.h5").is_file()


def test_two_batches_cannot_write_into_one_folder_at_once(tmp_path):
    from planner.batch.run import folder_lock, run_batch
    from planner.errors import InputError

    out = tmp_path / "out"
    out.mkdir()
    t = write(tmp_path, task())
    with folder_lock(out), pytest.raises(InputError, match="another redplan batch"):
        run_batch([t], [], out, workers=1)
    assert not list(out.glob("*.h5"))


def test_pool_workers_exit_when_the_batch_process_is_killed(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    folder = tmp_path / "tasks"
    folder.mkdir()
    for i in range(4):
        write(folder, task(path__samples=200), f"t{i}.yaml")
    proc = subprocess.Popen([sys.executable, "-m", "cli.main", "batch", str(folder), "-o", str(tmp_path / "out"),
                             "--workers", "2", "--criteria", "gravity,manipulability,joint_limits"],
                            cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)

    def children() -> list[int]:
        out = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout
        return [int(x) for x in out.split()]

    deadline = time.time() + 60
    while len(children()) < 2 and time.time() < deadline:
        time.sleep(0.2)
    workers = children()
    assert workers
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.time() + 10
    while time.time() < deadline and any(Path(f"/proc/{w}").exists() for w in workers):
        time.sleep(0.2)
    alive = [w for w in workers if Path(f"/proc/{w}").exists()
             and "Z" not in Path(f"/proc/{w}/stat").read_text().split()[2]]
    assert not alive


def test_a_batch_resumed_after_sigkill_writes_what_a_clean_run_writes(tmp_path):
    """SIGKILL of a batch (and its workers) after some jobs finished; the rerun plans the rest, and
    its summaries and plan rows equal a clean run's, byte for byte (timings.csv excepted)."""
    import signal
    import subprocess
    import sys
    import time

    folder = tmp_path / "tasks"
    folder.mkdir()
    for i in range(3):
        write(folder, task(path__samples=60 + 20 * i), f"t{i}.yaml")
    args = ["batch", str(folder), "--workers", "2", "--criteria", "gravity,manipulability,joint_limits"]
    clean, resumed = tmp_path / "clean", tmp_path / "resumed"
    assert invoke(*args, "-o", clean)[0] == 0
    proc = subprocess.Popen([sys.executable, "-m", "cli.entry", *args, "-o", str(resumed)], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and len(list(resumed.glob("**/*.h5"))) < 3:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the batch and its workers, mid-run
    proc.wait()
    assert 0 < len(list(resumed.glob("**/*.h5"))) < 12
    code, text = invoke(*args, "-o", resumed)
    assert code == 0, text
    for name in ("summary.csv", "summary.md"):
        assert (resumed / name).read_text() == (clean / name).read_text()
    assert sorted(p.name for p in resumed.glob("**/*.h5")) == sorted(p.name for p in clean.glob("**/*.h5"))


# ---- generated hostile YAML -----------------------------------------------------------

NUMERIC_FIELDS = [("path", "samples"), ("path", "time"), ("initial", "angles"), ("redundancy", "smoothness"),
                  ("redundancy", "max_step"), ("timing", "dt"), ("timing", "gridpoints"), ("initial", "starts")]


@st.composite
def hostile_yaml(draw) -> str:
    d = task()
    kind = draw(st.sampled_from(["alias", "duplicate", "deep", "number", "nonfinite", "text", "mixed"]))
    text = ""
    if kind in ("number", "nonfinite", "mixed"):
        section, key = draw(st.sampled_from(NUMERIC_FIELDS))
        value = draw(st.one_of(
            st.integers(min_value=-(10**40), max_value=10**40), st.floats(allow_nan=True, allow_infinity=True),
            st.booleans(), st.just("NAN"), st.just("INF"), st.lists(st.floats(), max_size=5),
            st.text(max_size=20)))
        d.setdefault(section, {})[key] = value
    if kind in ("text", "mixed"):
        d["name"] = draw(st.text(alphabet=st.characters(max_codepoint=0x2070), max_size=30))
        d["path"]["expression"] = {"x": draw(st.text(alphabet="t0123456789+-*/().e ", max_size=60)), "y": "0"}
    text = _text(d)
    if kind == "alias":
        fan, depth = draw(st.integers(2, 12)), draw(st.integers(1, 12))
        text += "description:\n  a0: &a0 [x]\n" + "".join(
            f"  a{i}: &a{i} [" + ",".join([f"*a{i - 1}"] * fan) + "]\n" for i in range(1, depth + 1))
    elif kind == "duplicate":
        line = draw(st.sampled_from([ln for ln in text.splitlines() if ":" in ln]))
        text = text.replace(line, line + "\n" + line, 1)
    elif kind == "deep":
        k = draw(st.integers(1, 1200))
        text += "description: " + draw(st.sampled_from(["[", "{a: "])) * k + "1" + draw(st.sampled_from(["]", "}"])) * k
    return text


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                   HealthCheck.too_slow])
@given(text=hostile_yaml())
def test_generated_hostile_yaml_never_ends_in_an_internal_error(text, tmp_path_factory):
    folder = tmp_path_factory.mktemp("h")
    code, out = invoke("check", write(folder, text))
    assert code in (0, 2), out
    assert len(out) < 5000
