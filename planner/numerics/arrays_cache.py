"""Fitted arrays cached on disk beside the compiled functions (`codegen.cache_dir()`/arrays, or
`REDPLAN_ARRAY_CACHE`).

A fitted geometry (a mesh's sphere cover) costs a good part of a short command and depends
only on its input data and the code that fits it. `cached_arrays(kind, key, fit)` returns the
arrays `fit()` returns, read back from a file named by the SHA-256 of `key` (the input bytes
and the fitting module's source) where an earlier process wrote them. A file that cannot be
read as the same named float arrays of finite numbers is ignored and written again; writes go
to a temporary file renamed into place, so a reader never sees half a file.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import os
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from planner.numerics.codegen import cache_dir

log = logging.getLogger(__name__)

MAX_CACHED_BYTES = 16 * 2**20  # an entry larger than this is not read (nor written)


def cached_arrays(kind: str, key: Sequence[bytes], fit: Callable[[], dict[str, np.ndarray]],
                  valid: Callable[[dict[str, np.ndarray]], bool] | None = None) -> dict[str, np.ndarray]:
    """`fit()`'s named arrays, from the disk cache where `key` was fitted before and the entry
    passes `valid` (else fitted and written again)."""
    digest = hashlib.sha256(b"\0".join(key)).hexdigest()
    path = array_cache_dir() / kind / f"{digest}.npz"
    found = _read(path)
    if found is not None and (valid is None or valid(found)):
        return found
    arrays = fit()
    _write(path, arrays)
    return arrays


def array_cache_dir() -> Path:
    env = os.environ.get("REDPLAN_ARRAY_CACHE")
    return Path(env) if env else cache_dir() / "arrays"


def _read(path: Path) -> dict[str, np.ndarray] | None:
    try:
        if not path.is_file() or path.is_symlink() or path.stat().st_size > MAX_CACHED_BYTES:
            return None
        with np.load(path, allow_pickle=False) as z:
            out = {k: np.array(z[k]) for k in z.files}
    except (OSError, ValueError, EOFError, KeyError):
        return None
    if not out or not all(a.dtype.kind in "if" and np.isfinite(a).all() for a in out.values()):
        return None
    return out


def _write(path: Path, arrays: dict[str, np.ndarray]) -> None:
    if sum(a.nbytes for a in arrays.values()) > MAX_CACHED_BYTES:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".", suffix=".npz", dir=path.parent)
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **arrays)  # type: ignore[arg-type]
        os.replace(tmp, path)
    except OSError as exc:  # a read-only or full cache: fitted again next time
        log.debug("array cache %s not written: %s", path, exc)
        with contextlib.suppress(OSError, UnboundLocalError):
            os.unlink(tmp)


def source_of(module_file: str) -> bytes:
    """The source bytes of a module (its fitting code is part of every key)."""
    return Path(module_file).read_bytes()
