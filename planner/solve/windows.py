"""Windows of samples around joint steps above max_step (fallback).

Where a criterion's stationary branch ends (a fold) or the joints would move
faster than `max_step` (a square-root singularity), the continuation jumps. The
samples around each jump are re-solved together, minimising the criterion under
the step bound (`WindowNLP`); a window that cannot spread its jump is tried again
over wider windows.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

MAX_WINDOW_WIDENING = 4  # a failed window NLP is solved again over windows 2 and 4 times as wide


def joint_steps(Q: np.ndarray) -> np.ndarray:
    """Largest joint step between each pair of neighbouring samples (N - 1)."""
    return np.abs(np.diff(Q, axis=0)).max(axis=1, initial=0.0)


def step_windows(Q: np.ndarray, max_step: float, widen: int = 1) -> list[int]:
    """Samples around every joint step above max_step, wide enough to spread the jump
    (`widen` times as many steps as the jump needs at max_step, and two more), each window
    then grown until its fixed ends are within reach of each other at max_step per step
    (the necessary condition for spreading its jump at all)."""
    steps = joint_steps(Q)
    out: set[int] = set()
    for k in np.flatnonzero(steps > max_step).tolist():
        w = int(np.ceil(widen * steps[k] / max_step)) + 2
        out.update(range(max(0, k - w), min(len(Q), k + w + 2)))
    return _within_reach(Q, sorted(out), max_step)


def _runs(windows: list[int]) -> list[np.ndarray]:
    return np.split(np.asarray(windows), np.flatnonzero(np.diff(windows) > 1) + 1) if windows else []


def _within_reach(Q: np.ndarray, windows: list[int], max_step: float) -> list[int]:
    """Every run [a, b] of free samples grown (alternately on both sides) until the held
    samples around it, a - 1 and b + 1, differ by at most (b - a + 2) max_step in every joint."""
    N = len(Q)
    out: set[int] = set()
    for run in _runs(windows):
        a, b = int(run[0]), int(run[-1])
        while (a > 0 or b < N - 1) and np.abs(Q[min(b + 1, N - 1)] - Q[max(a - 1, 0)]).max() > (b - a + 2) * max_step:
            a, b = max(a - 1, 0), min(b + 1, N - 1)
        out.update(range(a, b + 1))
    return sorted(out)


def wider_windows(Q: np.ndarray, max_step: float, windows: list[int]) -> Iterator[tuple[list[int], str]]:
    """Ever wider windows for a window NLP that cannot spread its jumps: room for 2 and 4
    times the steps each jump needs (`step_windows`), then every window itself grown to 2
    and 4 times its length (a fold approached along a square-root singularity needs room
    on both sides of the whole fast stretch, not only of its largest steps)."""
    last = windows
    for widen in (2, MAX_WINDOW_WIDENING):
        wider = step_windows(Q, max_step, widen)
        if len(wider) > len(last):
            yield wider, f"windows {widen} times as wide"
            last = wider
    for grow in (2, 4):
        wider = _grown(windows, grow, len(Q))
        if len(wider) > len(last):
            yield wider, f"windows grown to {grow} times their length"
            last = wider


def _grown(windows: list[int], factor: int, N: int) -> list[int]:
    """Every contiguous run of `windows` extended on both sides to `factor` times its length."""
    out: set[int] = set()
    for run in _runs(windows):
        pad = (factor - 1) * len(run) // 2 + 1
        out.update(range(max(0, int(run[0]) - pad), min(N, int(run[-1]) + pad + 1)))
    return sorted(out)
