"""TOPP-RA's modules, imported on first timing (without the modules it imports and redplan never
uses), and the two classes redplan gives it: the torque constraint with a friction bound and
the joint path as its geometric path."""

from __future__ import annotations

import functools
import importlib
import importlib.machinery
import sys
import types
from typing import Any

import numpy as np

from planner.numerics.spline import natural_cubic_spline
from planner.timing.dynamics import Dynamics


class _Deferred:
    """An attribute of a module not imported yet: the first call or attribute read imports it."""

    def __init__(self, module: str, name: str) -> None:
        self._module, self._name = module, name

    def _target(self) -> Any:
        if isinstance(sys.modules.get(self._module), _ModuleOnFirstUse):
            del sys.modules[self._module]  # used inside another thread's toppra import: the real one now
        return getattr(importlib.import_module(self._module), self._name)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self._target()(*args, **kwargs)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._target(), name)


class _ModuleOnFirstUse(types.ModuleType):
    """Stands in for a module while TOPP-RA is imported; its attributes are `_Deferred`."""

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        return _Deferred(self.__name__, name)


# What TOPP-RA imports at module level and redplan never uses: matplotlib for its plotting
# helpers, scipy's splines (redplan passes its own path, `planner.numerics.spline`) and
# scipy.sparse for a solver wrapper redplan does not choose. Importing them costs more than
# timing a plan of the patent's cases.
_DEFERRED_FOR_TOPPRA = ("matplotlib", "matplotlib.pyplot", "scipy.interpolate", "scipy.sparse")


@functools.cache
def _import_toppra() -> None:
    """toppra's modules, imported on first timing. While toppra is imported, the modules of
    `_DEFERRED_FOR_TOPPRA` not imported yet are stand-ins; they leave `sys.modules` as soon as
    toppra is in, so any later import of them is the real one, and toppra's own references
    import the real module on first use."""
    stand_ins = {name: _ModuleOnFirstUse(name) for name in _DEFERRED_FOR_TOPPRA if name not in sys.modules}
    for name, module in stand_ins.items():
        module.__spec__ = importlib.machinery.ModuleSpec(name, None)
        parent, _, child = name.rpartition(".")
        if parent in stand_ins:
            setattr(stand_ins[parent], child, module)
    sys.modules.update(stand_ins)
    try:
        for name in ("toppra", "toppra.algorithm", "toppra.constraint", "toppra.constraint.linear_constraint",
                     "toppra.interpolator"):
            importlib.import_module(name)
    finally:
        for name, module in stand_ins.items():
            if sys.modules.get(name) is module:
                del sys.modules[name]
    sys.modules["toppra"].setup_logging("WARNING")


def toppra_api() -> Any:
    """TOPP-RA, the torque constraint class and the spline path, built on first timing (toppra's
    modules are in `sys.modules` once `_import_toppra` has run: these imports find them there)."""
    _import_toppra()
    import toppra.algorithm as ta_algo
    import toppra.constraint as ta_con
    from toppra.constraint.linear_constraint import canlinear_colloc_to_interpolate
    from toppra.interpolator import AbstractGeometricPath

    class _TorqueConstraint(ta_con.SecondOrderConstraint):
        """Two-sided torque limits, tightened pointwise by a friction bound."""

        def __init__(self, dyn: Dynamics, limit: np.ndarray, friction_bound) -> None:
            n = len(limit)
            self.dyn = dyn
            self.limit = limit
            self.friction_bound = friction_bound  # s-grid -> (N, n) friction torque bound
            F = np.vstack([np.eye(n), -np.eye(n)])
            super().__init__(dyn.rnea, lambda _: F, lambda _: np.concatenate([limit, limit]), n,
                             discretization_scheme=ta_con.DiscretizationType.Interpolation)

        def compute_constraint_params(self, path, gridpoints):
            n = self.dof
            p, ps, pss = path(gridpoints), path(gridpoints, 1), path(gridpoints, 2)
            zero = np.zeros(n)
            c = self.dyn.rnea_rows(p, zero, zero)
            a = self.dyn.rnea_rows(p, zero, ps) - c
            b = self.dyn.rnea_rows(p, ps, pss) - c
            fb = self.friction_bound(gridpoints, ps)
            lim = self.limit[None, :] - fb
            F = np.repeat(np.vstack([np.eye(n), -np.eye(n)])[None], len(gridpoints), axis=0)
            g = np.hstack([lim, lim])
            return canlinear_colloc_to_interpolate(a, b, c, F, g, None, None, gridpoints)

    class _SplinePath(AbstractGeometricPath):
        """The joint path as TOPP-RA's geometric path: the natural cubic spline through the samples."""

        def __init__(self, s: np.ndarray, Q: np.ndarray) -> None:
            self.spline = natural_cubic_spline(s, Q)

        def __call__(self, path_positions, order: int = 0) -> np.ndarray:
            return self.spline(path_positions, order)

        @property
        def dof(self) -> int:
            return self.spline.y.shape[1]

        @property
        def path_interval(self) -> np.ndarray:
            return np.array([self.spline.x[0], self.spline.x[-1]])

        @property
        def waypoints(self) -> tuple[np.ndarray, np.ndarray]:
            return self.spline.x, self.spline.y

    return types.SimpleNamespace(algo=ta_algo, con=ta_con, TorqueConstraint=_TorqueConstraint,
                                 SplinePath=_SplinePath)
