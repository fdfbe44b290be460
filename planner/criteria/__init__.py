"""Criteria catalogue and the registry used by task files."""

from __future__ import annotations

from typing import Any

from planner.criteria.base import BoundCriterion, Context, Criterion, Param, Sense
from planner.criteria.catalogue import CATALOGUE
from planner.errors import UnknownNameError

__all__ = ["CATALOGUE", "BoundCriterion", "Context", "Criterion", "Param", "Sense", "make_criterion"]


def make_criterion(name: str, params: dict[str, Any] | None = None, *, field: str = "criterion") -> Criterion:
    """Instantiate catalogue criterion `name` with `params` (SI units)."""
    if name not in CATALOGUE:
        raise UnknownNameError("criterion", name, list(CATALOGUE), field=field)
    return CATALOGUE[name](**dict(params or {}))
