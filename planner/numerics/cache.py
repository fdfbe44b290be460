"""The one in-memory cache type for built CasADi objects.

Building a CasADi map, solver or NLP costs far more than evaluating it, so each
object that builds them owns a `FunctionCache` and builds every one once. Keys
are values (NamedTuples of names, sizes and the CasADi functions themselves),
never `id()`: a key holds its function alive, so no key can be reused by another
object after garbage collection.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from typing import Any, NamedTuple, TypeVar

import casadi as ca

from planner.numerics.codegen import NumpyFunction

T = TypeVar("T")


class MapKey(NamedTuple):
    function: ca.Function
    N: int


class FunctionCache:
    """Built objects by key; `get` builds on the first request."""

    def __init__(self) -> None:
        self._items: dict[Hashable, Any] = {}

    def get(self, key: Hashable, build: Callable[[], T]) -> T:
        typed = (type(key), key)  # NamedTuples of two kinds with the same fields compare equal
        if typed not in self._items:
            self._items[typed] = build()
        return self._items[typed]

    def mapped(self, f: ca.Function, N: int) -> NumpyFunction:
        """`f.map(N)` called on numpy arrays (building a map costs more than evaluating it)."""
        return self.get(MapKey(f, N), lambda: NumpyFunction(f.map(N)))

    def __len__(self) -> int:
        return len(self._items)
