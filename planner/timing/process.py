"""Process timing on the time-optimal law: a target duration and the feed's report.

- `timing.duration` T: the verified time-optimal law (duration T*) slowed uniformly,
  s'(t) = s(t / k) with k = T / T* >= 1. The joint path is the same; qd scales by 1/k and qdd
  by 1/k^2, so every speed and acceleration limit still holds; a torque tau = c + (tau* - c),
  c the static (gravity) torque, becomes c + (tau* - c) / k^2 (plus friction V qd / k), between
  c and tau*, so it holds too (both are within the limits). The law is verified again. T < T*
  is exit 1 naming the limit the time-optimal law uses most.
- `timing.feed` v_f: the law is time-optimal under |v| <= v_f beside the other limits, so the
  tool moves at the feed wherever every limit allows it. Where it is slower by more than
  `tolerances.FEED_RTOL` the note names each stretch and the limit that binds there (the one
  used most on the stretch, the feed itself aside).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from planner import tolerances
from planner.diagnostics import Note, NoteKind
from planner.errors import TimingError
from planner.model.robots import Robot
from planner.task.timing_limits import TimingLimits
from planner.timing.dynamics import Dynamics
from planner.timing.jerk_law import jerk_limited
from planner.timing.sampled import sampled
from planner.timing.tcp import FrameMotion
from planner.timing.trajectory import TimedTrajectory

VERIFY_RTOL = tolerances.VERIFY_RTOL


def process_law(timed: TimedTrajectory, uses: dict[str, np.ndarray], law: Any, robot: Robot, dyn: Dynamics,
                motion: FrameMotion, limits: TimingLimits, dt: float, path: Any) -> TimedTrajectory:
    """The verified time-optimal `timed` (of TOPP-RA's `law` along `path`) at the target duration,
    or the jerk-limited law started from it, and the feed's note; unchanged where none is asked."""
    if limits.jerk is not None:
        if limits.duration is not None and limits.duration < timed.duration - tolerances.DURATION:
            raise TimingError(f"timing.duration {limits.duration:.6g} s is shorter than the time-optimal law's "
                              f"{timed.duration:.6g} s under the limits; raise it or the limits")
        optimal = timed.duration
        timed, uses = jerk_limited(path, robot, dyn, motion, limits, timed, dt)
        timed.notes.append(Note(NoteKind.JERK_LIMITED, f"jerk-limited time law: {timed.duration:.6g} s (the "
                                f"time-optimal law without a jerk limit: {optimal:.6g} s)",
                                data={"optimal": optimal, "duration": timed.duration,
                                      "intervals": len(timed.grid_s) - 1}))
    feed = dict(limits.frame).get("feed")
    if feed is not None:
        timed.notes.extend(feed_notes(timed, uses, feed))
    if limits.duration is None or limits.jerk is not None:
        return timed
    optimal, target = timed.duration, float(limits.duration)
    if target < optimal - tolerances.DURATION:
        kind = max(timed.usage, key=lambda k: timed.usage[k])
        raise TimingError(f"timing.duration {target:.6g} s is shorter than the time-optimal law's {optimal:.6g} s "
                          f"under the limits (the {kind} limit binds most); raise it or the limits")
    stretch = max(1.0, target / optimal)
    slow, _ = sampled(law, stretch, robot, dyn, motion, limits, dt)
    over = {k: v for k, v in slow.usage.items() if v > 1 + VERIFY_RTOL}
    if over:  # cannot happen (module docstring); said rather than written
        raise TimingError(f"the law slowed to {target:.6g} s breaks its limits: {over}")
    slow.grid_s, slow.grid_sd = timed.grid_s, timed.grid_sd / stretch
    slow.notes = [*timed.notes, Note(NoteKind.DURATION, f"the time-optimal law ({optimal:.6g} s) slowed to the "
                                     f"target duration {target:.6g} s (x {stretch:.4g})",
                                     data={"optimal": optimal, "duration": target, "stretch": stretch})]
    return slow


def feed_notes(timed: TimedTrajectory, uses: dict[str, np.ndarray], feed: float) -> list[Note]:
    """Where the tool moves slower than the feed by more than `FEED_RTOL`: stretches of time and
    the limit that binds on each."""
    speed = timed.tcp_speed if timed.tcp_speed is not None else np.zeros(len(timed.t))
    slow = speed < feed * (1 - tolerances.FEED_RTOL)
    if not slow.any():
        return []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], slow.astype(int), [0]])))
    stretches = []
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        others = {k: float(u[a:b].max()) for k, u in uses.items() if k != "feed"}
        stretches.append([[float(timed.t[a]), float(timed.t[b - 1])], max(others, key=lambda k: others[k])])
    held = 1.0 - float(np.sum(np.diff(timed.t)[slow[:-1]])) / max(timed.duration, tolerances.TINY)
    said = ", ".join(f"{s[0][0]:.3g}-{s[0][1]:.3g} s ({s[1]})" for s in stretches[:6])
    more = f" and {len(stretches) - 6} more" if len(stretches) > 6 else ""
    return [Note(NoteKind.FEED_SLOWED, f"the feed {feed:.4g} m/s is held over {100 * held:.1f} % of the "
                 f"trajectory; slower where a limit binds: {said}{more}",
                 data={"feed": feed, "held": held, "stretches": stretches})]
