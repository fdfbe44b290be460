"""A batch's output folder: one batch at a time writes into it (an advisory lock), and its
summaries are written only as regular files of the batch's own folder."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from pathlib import Path

from planner.errors import InputError, OutputError, shown

SUMMARY_FILES = ("summary.csv", "summary.md", "summary.png", "timings.csv")
BATCH_LOCK = ".redplan-batch.lock"  # also marks a folder as a batch's
LOCK_WAIT = 3.0  # s: how long a batch waits for its folder's lock


def check_batch_folder(out_dir: Path) -> None:
    """The batch's summaries are written only as regular files of its own folder: never through
    a link, over a FIFO or device, or over a file of that name in a folder no batch has written."""
    ours = (out_dir / BATCH_LOCK).is_file()
    for name in SUMMARY_FILES:
        p = out_dir / name
        if p.is_symlink():
            raise OutputError(f"{shown(str(p))} is a link; a batch writes its summaries only as its own files "
                              "(remove it or choose another folder)", field="--output")
        if p.exists() and (not p.is_file() or not ours):
            raise OutputError(f"{shown(str(p))} exists and is not an earlier batch's {name}; it is not replaced "
                              "(choose another folder)", field="--output")


@contextlib.contextmanager
def folder_lock(out_dir: Path) -> Iterator[None]:
    """One batch at a time writes into `out_dir` (an advisory lock on DIR/.redplan-batch.lock). A
    lock still held after `LOCK_WAIT` s is another batch's (the workers of a batch killed a
    moment ago hold it while they exit)."""
    import fcntl

    with (out_dir / BATCH_LOCK).open("a") as f:
        deadline = time.monotonic() + LOCK_WAIT
        while True:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise InputError(f"another redplan batch is writing into {shown(str(out_dir))}; wait for it "
                                     "or choose another folder", field="--output") from None
                time.sleep(0.1)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)
