"""Damped Newton: it gives up where it crawls towards a residual minimum that is not a root,
and takes the least-norm step where the Jacobian is singular."""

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


def test_damped_newton_on_a_manifold_of_roots_moves_along_its_normal_only():
    """A direction the residual does not depend on (a criterion flat along a wrist joint): the
    Jacobian is singular, the roots form a manifold, and Newton takes the least-norm step onto
    it, leaving the undetermined coordinate where it was. F = [x + 2y - 1, 2 (x + 2y - 1), 0]
    does not depend on z; its Jacobian has rank 1, and the root reached is the orthogonal
    projection of the start onto the plane x + 2y = 1 (it was a failure before)."""
    def fun(w):
        r = w[0] + 2 * w[1] - 1.0
        return np.array([r, 2.0 * r, 0.0]), np.array([[1.0, 2.0, 0.0], [2.0, 4.0, 0.0], [0.0, 0.0, 0.0]])

    w0 = np.array([0.2, 0.9, 0.7])
    w, ok = damped_newton(fun, w0)
    r0 = w0[0] + 2 * w0[1] - 1.0
    assert ok
    np.testing.assert_allclose(w, w0 - r0 / 5 * np.array([1.0, 2.0, 0.0]), atol=1e-14)


def test_damped_newton_gives_up_where_the_residual_is_not_finite():
    def fun(w):
        return np.array([np.nan]), np.array([[np.nan]])

    assert not damped_newton(fun, np.array([1.0]))[1]
