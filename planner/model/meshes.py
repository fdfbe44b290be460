"""Mesh files of obstacles, validated before and after loading.

A mesh file is read only when it is a regular file of a known format (STL, OBJ, DAE, PLY,
by suffix, its content matching it), at most `MAX_MESH_BYTES`; the loaded mesh must have
triangles, finite vertices and some area. A mesh of more than `MAX_TRIANGLES` triangles is
replaced by its convex hull (it contains the mesh: clearances to it are conservative), and a
warning says so. Every failure is an InputError naming the obstacle's `file` key.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from planner import tolerances
from planner.errors import InputError, shown

log = logging.getLogger(__name__)

MAX_MESH_BYTES = 64 * 2**20  # a mesh file larger than this is refused before loading
MAX_TRIANGLES = 200_000  # a mesh with more is replaced by its convex hull
FORMATS = {".stl": "STL", ".obj": "OBJ", ".dae": "COLLADA", ".ply": "PLY"}


def load_mesh(path: Path, field: str) -> Any:
    """The coal mesh of the file at `path` (a BVH model, or the convex hull of a large one)."""
    import coal

    check_mesh_file(path, field)
    try:
        mesh = coal.MeshLoader().load(str(path))
    except (RuntimeError, ValueError, IndexError) as exc:
        raise InputError(f"mesh file {shown(str(path))} cannot be read: {shown(str(exc))}", field=field) from None
    V = np.asarray(mesh.vertices(), dtype=float).reshape(-1, 3)
    if mesh.num_tris == 0 or len(V) < 3:
        raise InputError(f"mesh file {shown(str(path))} has no triangles", field=field)
    if not np.isfinite(V).all():
        raise InputError(f"mesh file {shown(str(path))} has non-finite vertices", field=field)
    if np.ptp(V, axis=0).max() <= tolerances.MESH_EXTENT:
        raise InputError(f"mesh file {shown(str(path))} is degenerate (all its vertices coincide)", field=field)
    if mesh.num_tris > MAX_TRIANGLES:
        log.warning("mesh file %s has %d triangles, more than %d: its convex hull stands for it (clearances to "
                    "it are conservative)", path, mesh.num_tris, MAX_TRIANGLES)
        return _hull(V, path, field)
    return mesh


def check_mesh_file(path: Path, field: str) -> None:
    """InputError (`field`) unless `path` is a regular file of mesh data of a known format."""
    if not path.is_file():
        raise InputError(f"mesh file {shown(str(path))} does not exist (or is not a regular file)", field=field)
    kind = FORMATS.get(path.suffix.lower())
    if kind is None:
        raise InputError(f"mesh file {shown(str(path))}: expected one of {', '.join(sorted(FORMATS))}",
                         field=field)
    size = path.stat().st_size
    if size == 0:
        raise InputError(f"mesh file {shown(str(path))} is empty", field=field)
    if size > MAX_MESH_BYTES:
        raise InputError(f"mesh file {shown(str(path))} has {size / 2**20:.0f} MB, more than "
                         f"{MAX_MESH_BYTES // 2**20} MB: simplify it", field=field)
    with path.open("rb") as f:
        head = f.read(512)
    if not _looks_like(kind, head, size):
        raise InputError(f"mesh file {shown(str(path))} is not {kind} data", field=field)


def _looks_like(kind: str, head: bytes, size: int) -> bool:
    """Whether the file's first bytes fit its format."""
    text = head.lstrip().lower()
    if kind == "STL":
        if text.startswith(b"solid"):
            return True
        count = int.from_bytes(head[80:84], "little") if len(head) >= 84 else -1
        return count >= 0 and size == 84 + 50 * count
    if kind == "OBJ":
        lines = [ln.split(maxsplit=1)[0] for ln in text.splitlines() if ln.strip()]
        return bool(lines) and all(ln[:1] == b"#" or ln in OBJ_KEYWORDS for ln in lines[:-1])
    if kind == "COLLADA":
        return text.startswith(b"<?xml") or text.startswith(b"<collada")
    return text.startswith(b"ply")


OBJ_KEYWORDS = {b"v", b"vt", b"vn", b"vp", b"f", b"g", b"o", b"s", b"l", b"p", b"usemtl", b"mtllib"}


def _hull(V: np.ndarray, path: Path, field: str) -> Any:
    import coal
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(V)
    except QhullError as exc:
        raise InputError(f"mesh file {shown(str(path))}: no convex hull ({exc})", field=field) from None
    pts = V[hull.vertices]
    index = {int(v): i for i, v in enumerate(hull.vertices)}
    tris = np.array([[index[int(v)] for v in s] for s in hull.simplices])
    mesh = coal.BVHModelOBBRSS()
    mesh.beginModel(len(tris), len(pts))
    mesh.addVertices(pts)
    mesh.addTriangles(tris)
    mesh.endModel()
    return mesh
