"""Damped Newton gives up where it crawls towards a residual minimum that is not a root."""

from __future__ import annotations

import numpy as np

from planner.solve.kkt import damped_newton


def _counted(fun):
    calls = []

    def wrapped(w):
        calls.append(w.copy())
        return fun(w)

    return wrapped, calls


def test_damped_newton_stops_crawling_towards_a_minimum_that_is_no_root():
    """F = [sin x + 3/2, y^3 - x] has no root (|sin| <= 1): from (1, 1/2), Newton heads for the
    residual's minimum and then halves its steps again and again for tiny decreases. It gives
    up after MAX_SHORT consecutive short steps instead of crawling on."""
    def fun(w):
        return (np.array([np.sin(w[0]) + 1.5, w[1] ** 3 - w[0]]),
                np.array([[np.cos(w[0]), 0.0], [-1.0, 3 * w[1] ** 2]]))

    crawl, crawled = _counted(fun)
    _, ok = damped_newton(crawl, np.array([1.0, 0.5]), max_short=None)
    assert not ok
    stop, stopped = _counted(fun)
    _, ok = damped_newton(stop, np.array([1.0, 0.5]))
    assert not ok and len(stopped) < len(crawled) / 1.5
    np.testing.assert_array_equal(stopped, crawled[: len(stopped)])  # the same iterates until it gives up


def test_damped_newton_still_converges_where_it_takes_short_steps_now_and_then():
    """A root behind a region of short steps (atan's flat tails halve Newton's step until it
    comes close) is found as before."""
    def fun(w):
        return np.array([np.arctan(w[0] - 0.3)]), np.array([[1.0 / (1.0 + (w[0] - 0.3) ** 2)]])

    w, ok = damped_newton(fun, np.array([2.0]))
    assert ok and abs(w[0] - 0.3) < 1e-10
