"""The optimal start's search, reused: a task planned again (the same robot, criteria, limits,
environment and first path point, by the same redplan) starts from the search's answer of the
earlier run, kept on disk (`planner.numerics.arrays_cache`).

The key is the SHA-256 of everything the search reads: the planner's own sources, the task
file's keys but the path's sample count, the timing and the output, the robot file's and
every geometry's bytes, the first sample's parameters, the problem's coefficients and the
joint bounds. A reused answer is checked before it is used: every candidate within the joint
limits and on the path's first point (`tolerances.START_ON_PATH`), with a finite objective
equal to the one stored; anything else and the search runs again.
"""

from __future__ import annotations

import contextlib
import contextvars
import functools
import hashlib
import json
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from planner import tolerances
from planner.numerics.arrays_cache import cached_arrays
from planner.planning.planner import Planner
from planner.solve.initial import Candidate, Certificate, StartSearch

PACKAGE = Path(__file__).resolve().parents[1]


@functools.cache
def _sources() -> bytes:
    """The digest of every module of the planner package (any change of code is a new key)."""
    h = hashlib.sha256()
    for path in sorted(PACKAGE.rglob("*.py")):
        h.update(path.relative_to(PACKAGE).as_posix().encode())
        h.update(path.read_bytes())
    return h.digest()


def search_key(planner: Planner) -> list[bytes]:
    pr = planner.problem
    task = json.loads(pr.task.model_dump_json())
    task.pop("output", None)
    task.pop("timing", None)
    task.pop("name", None)
    task.get("path", {}).pop("samples", None)
    parts = [_sources(), json.dumps(task, sort_keys=True).encode(), str(pr.robot.sha256).encode(),
             np.asarray(pr.params[0], dtype=float).tobytes(), np.asarray(pr.coefficients, dtype=float).tobytes(),
             pr.robot.lower.tobytes(), pr.robot.upper.tobytes(), repr(sorted(pr.robot.locked.items())).encode(),
             repr((pr.options.starts, pr.options.start_search)).encode()]
    if pr.scene is not None:
        for obj in pr.scene.geom.geometryObjects:
            shape = obj.geometry
            parts.append(obj.name.encode() + obj.placement.homogeneous.tobytes())
            if hasattr(shape, "vertices"):
                parts.append(np.asarray(shape.vertices(), dtype=float).tobytes())
    return parts


def reused_search(planner: Planner, search: Callable[[], StartSearch]) -> tuple[StartSearch, bool]:
    """The start search's answer, from the disk cache where the same search ran before (and
    whether it was); the search itself otherwise."""
    ran: list[StartSearch] = []

    def fit() -> dict[str, np.ndarray]:
        ran.append(search())
        return _arrays(ran[0])

    def valid(arrays: dict[str, np.ndarray]) -> bool:
        found = _search(arrays)
        return found is not None and _still_valid(planner, found)

    arrays = cached_arrays("start_search", search_key(planner), fit, valid)
    if ran:
        return ran[0], False
    found = _search(arrays)
    assert found is not None  # `valid`
    return found, True


_HANDED: contextvars.ContextVar[dict[str, StartSearch] | None] = contextvars.ContextVar("handed", default=None)


@contextlib.contextmanager
def one_command() -> Iterator[None]:
    """Within: a start search's answer is handed on to a later plan of the same search (its key,
    `search_key`) in this context, as one command plans a task again with more samples (the
    same first sample: the same answer); `initial.reuse: false` searches once per command then.
    Outside, nothing is kept."""
    token = _HANDED.set({})
    try:
        yield
    finally:
        _HANDED.reset(token)


def handed_search(planner: Planner, search: Callable[[], StartSearch]) -> StartSearch:
    """The answer of the same search earlier in this `one_command` context, else `search()`."""
    kept = _HANDED.get()
    if kept is None:
        return search()
    key = hashlib.sha256(b"\0".join(search_key(planner))).hexdigest()
    if key not in kept:
        kept[key] = search()
    return kept[key]


def _arrays(s: StartSearch) -> dict[str, np.ndarray]:
    c = s.certificate
    return {"q": np.vstack([k.q for k in s.candidates]), "value": np.array([k.value for k in s.candidates]),
            "counts": np.array([s.starts, s.on_path, s.polished_by_ipopt], dtype=float),
            "certificate": np.array([] if c is None else [c.curves, float(c.closed), c.nodes, c.lowest,
                                                          float(c.improved)], dtype=float)}


def _search(a: dict[str, np.ndarray]) -> StartSearch | None:
    try:
        q, value, counts, cert = a["q"], a["value"], a["counts"], a["certificate"]
    except KeyError:
        return None
    if q.ndim != 2 or len(q) != len(value) or not len(q) or counts.shape != (3,) or cert.size not in (0, 5):
        return None
    certificate = None if not cert.size else Certificate(int(cert[0]), bool(cert[1]), int(cert[2]), float(cert[3]),
                                                         bool(cert[4]))
    return StartSearch(tuple(Candidate(q[i].copy(), float(value[i])) for i in range(len(q))), int(counts[0]),
                       int(counts[1]), int(counts[2]), certificate)


def _still_valid(planner: Planner, s: StartSearch) -> bool:
    pr = planner.problem
    Q = np.vstack([c.q for c in s.candidates])
    if Q.shape[1] != pr.robot.n or not pr.robot.bounds.contains(Q, tolerances.IN_LIMITS).all():
        return False
    e_pos, e_rot = pr.task_errors(Q, np.zeros(len(Q), dtype=int))
    if np.maximum(e_pos, e_rot).max() > tolerances.START_ON_PATH:
        return False
    p0 = pr.params[0]
    values = np.array([planner.solver.optimiser.objective(q, p0) for q in Q])
    stored = np.array([c.value for c in s.candidates])
    return bool(np.all(np.isfinite(values)) and np.allclose(values, stored, rtol=tolerances.SAME_OPTIMUM_RTOL,
                                                             atol=0.0))
