"""The HDF5 plan file's format (a contract) and its reader.

`read_plan` reads only complete, current plans and fails with a `PlanFileError`
(exit 2) on anything else: not HDF5, another format, a newer format version,
missing contract datasets or attributes, unreadable (corrupted) data, or a
dataset too large to be a plan.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import logging
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from planner.errors import PlanFileError, shown

log = logging.getLogger(__name__)

FORMAT = "redplan-plan"
FORMAT_VERSION = 1
DATE_SLACK = _dt.timedelta(days=1)  # clocks of the machine that planned and this one may differ
MAX_DATASET_BYTES = 512 * 2**20  # a 100,000-sample plan of a 64-joint arm is far below
REQUIRED_ATTRS = ("format_version", "redplan_version", "created", "robot", "frame", "joint_names",
                  "joint_coordinates", "status")
REQUIRED_DATASETS = ("path/s", "path/t", "path/q", "path/theta", "path/y_desired", "path/y", "path/task_error",
                     "path/phi", "path/sample_class", "trajectory/t", "trajectory/q", "trajectory/qd",
                     "trajectory/qdd", "trajectory/tau", "solver/fallback_samples")


def redplan_version() -> str:
    try:
        return metadata.version("redplan")
    except metadata.PackageNotFoundError:
        return "0+unknown"


@dataclass
class PlanFile:
    """A plan read back from HDF5: root attributes and every dataset as arrays."""

    path: Path
    attrs: dict[str, Any]
    data: dict[str, np.ndarray] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)
    dataset_attrs: dict[str, dict[str, Any]] = field(default_factory=dict)
    group_attrs: dict[str, dict[str, Any]] = field(default_factory=dict)
    unchecked: list[str] = field(default_factory=list)  # numeric datasets written without a checksum

    def __getitem__(self, key: str) -> np.ndarray:
        return self.data[key.strip("/")]

    @property
    def notes(self) -> list[dict[str, Any]]:
        """The plan's notes as records (kind, samples, data, text); a plan written before `/notes`
        existed gives its messages as notes of kind "message"."""
        if "notes" not in self.data:
            return [{"kind": "message", "samples": [], "data": {}, "text": m}
                    for m in self.attrs.get("messages", []) if m]
        return [_note(self.path, i, raw) for i, raw in enumerate(self.data["notes"].tolist())]

    @property
    def criteria(self) -> dict[str, np.ndarray]:
        return {k.split("/")[-1]: v for k, v in self.data.items() if k.startswith("path/criteria/")}


NOTE_KEYS = {"kind": str, "samples": list, "data": dict, "text": str}


def _note(path: Path, i: int, raw: Any) -> dict[str, Any]:
    """Note i of /notes, checked to be a record of the expected keys and types."""
    try:
        rec = json.loads(raw)
    except (TypeError, ValueError):
        rec = None
    if not isinstance(rec, dict) or any(not isinstance(rec.get(k), t) for k, t in NOTE_KEYS.items()) or not all(
            isinstance(k, int) and not isinstance(k, bool) for k in rec["samples"]):
        raise PlanFileError(f"{shown(str(path))}: dataset notes, entry {i}, is not a note (a JSON object with "
                            "kind, samples, data and text)", field="PLAN")
    return rec


DIGEST_ATTR = "content_sha256"  # root attribute: `content_digest` of the plan as written


def content_digest(f: h5py.File) -> str:
    """SHA-256 of what HDF5's Fletcher-32 does not cover: every attribute (of the root, the groups
    and the datasets; `DIGEST_ATTR` aside) and every dataset that is not numeric (text: notes,
    labels), in a canonical order."""
    h = hashlib.sha256()

    def add(key: str, obj: Any) -> None:
        for name in sorted(obj.attrs):
            if not (key == "" and name == DIGEST_ATTR):
                h.update(repr((key, name, _canonical(obj.attrs[name]))).encode())
        if isinstance(obj, h5py.Dataset) and obj.dtype.kind not in "biuf":
            h.update(repr((key, _canonical(obj[()]))).encode())

    add("", f)
    f.visititems(add)
    return h.hexdigest()


def _canonical(v: Any) -> Any:
    v = _plain(v)
    if isinstance(v, np.ndarray):
        return [_canonical(x) for x in v.tolist()] if v.dtype == object else v.tolist()
    return v.decode(errors="replace") if isinstance(v, bytes) else v


def _plain(v: Any) -> Any:
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.ndarray) and v.dtype == object:
        return [x.decode() if isinstance(x, bytes) else x for x in v.tolist()]
    if isinstance(v, np.generic):
        return v.item()
    return v


def read_plan(path: str | Path) -> PlanFile:
    """The plan at `path`, every dataset in memory; `PlanFileError` unless it is a complete plan."""
    path = Path(path)
    name = shown(str(path))
    if not path.is_file():
        raise PlanFileError(f"plan file {name} does not exist (or is not a regular file)", field="PLAN")
    try:
        with h5py.File(path, "r") as f:
            out = _read(f, path, name)
            digest = content_digest(f)
    except (OSError, ValueError, KeyError, TypeError, RuntimeError, IndexError) as exc:
        # h5py reports a corrupted chunk, header or B-tree, or a truncated file, as one of these
        raise PlanFileError(f"{name} cannot be read as a redplan plan: {shown(str(exc))}", field="PLAN") from None
    missing = [d for d in REQUIRED_DATASETS if d not in out.data]
    if missing:
        raise PlanFileError(f"{name} is incomplete: datasets {', '.join(missing)} are missing", field="PLAN")
    _check_structure(out, name)
    written = out.attrs.get(DIGEST_ATTR)
    if written is None:
        out.unchecked.append(DIGEST_ATTR)
    elif written != digest:
        raise PlanFileError(f"{name}: its attributes or text datasets differ from what was written (the file was "
                            f"damaged or edited; {DIGEST_ATTR} does not match)", field="PLAN")
    if out.unchecked:
        log.warning("%s was written without checksums (an older redplan): its numbers cannot be verified", name)
    return out


def _check_structure(p: PlanFile, name: str) -> None:
    """The plan's shapes, types, finite numbers and increasing times, checked before any command
    uses them: a plan damaged or crafted otherwise is a PlanFileError naming the dataset."""

    def bad(what: str) -> PlanFileError:
        return PlanFileError(f"{name}: {what}", field="PLAN")

    a = p.attrs
    if not isinstance(a["joint_names"], list) or not a["joint_names"] or \
            not all(isinstance(j, str) for j in a["joint_names"]):
        raise bad("root attribute joint_names is not a list of joint names")
    if isinstance(a["format_version"], bool):
        raise bad("root attribute format_version is not a version number")
    try:
        created = _dt.datetime.fromisoformat(str(a["created"]))
    except ValueError:
        raise bad(f"root attribute created is not a date ({shown(a['created'])})") from None
    if created.replace(tzinfo=created.tzinfo or _dt.timezone.utc) > _dt.datetime.now(_dt.timezone.utc) + DATE_SLACK:
        raise bad(f"root attribute created lies in the future ({shown(a['created'])})")
    N, K, n = len(p.data["path/t"]), len(p.data["trajectory/t"]), len(a["joint_names"])
    shapes = {"path/s": (N,), "path/t": (N,), "path/q": (N, n), "path/theta": (N, n), "path/task_error": (N,),
              "trajectory/t": (K,)}
    shapes.update({f"trajectory/{k}": (K, n) for k in ("q", "qd", "qdd", "tau")} if K else {})
    shapes.update({k: (K,) for k in ("trajectory/tcp_speed",) if k in p.data})
    shapes.update({k: (K, n) for k in ("trajectory/jerk",) if k in p.data})
    for key, shape in shapes.items():
        arr = p.data[key]
        if arr.shape != shape or arr.dtype.kind not in "iuf":
            raise bad(f"dataset {key} is {arr.dtype} {arr.shape}, expected numbers of shape {shape}")
        if not np.isfinite(arr).all():
            raise bad(f"dataset {key} holds non-finite numbers")
    for key in ("path/t", "trajectory/t"):
        if len(p.data[key]) > 1 and not (np.diff(p.data[key]) > 0).all():
            raise bad(f"dataset {key}: time does not increase")
    if any(k.startswith("program/") for k in p.data):
        _check_program(p, N, K, bad)


PROGRAM_COLUMNS = ("name", "kind", "segment", "path_first", "path_last", "trajectory_first", "trajectory_last")


def _check_program(p: PlanFile, N: int, K: int, bad: Any) -> None:
    """/program: one row per segment, its sample ranges within the plan's and in order."""
    missing = [c for c in PROGRAM_COLUMNS if f"program/{c}" not in p.data]
    if missing:
        raise bad(f"group program lacks {', '.join(missing)}")
    cols = {c: p.data[f"program/{c}"] for c in PROGRAM_COLUMNS}
    rows = len(cols["name"])
    if not rows or any(len(v) != rows or v.ndim != 1 for v in cols.values()):
        raise bad("group program's columns are not one row per segment")
    for c in PROGRAM_COLUMNS[2:]:
        if cols[c].dtype.kind not in "iu":
            raise bad(f"dataset program/{c} is not integers")
    for lo, hi, size in (("path_first", "path_last", N), ("trajectory_first", "trajectory_last", K)):
        a, b = cols[lo], cols[hi]
        used = a >= 0
        if np.any(a[used] > b[used]) or np.any(b[used] >= size) or np.any((a < 0) != (b < 0)) or np.any(a < -1):
            raise bad(f"datasets program/{lo}, program/{hi}: ranges outside the plan's {size} samples")
        if np.any(a[used][1:] < b[used][:-1]):  # in order, neighbours sharing at most their join's sample
            raise bad(f"dataset program/{lo}: the segments are not in order")


def program_table(p: PlanFile) -> list[dict[str, Any]]:
    """A program's table (`/program`) as records; empty for a plan of one path."""
    if "program/name" not in p.data:
        return []
    cols = {c: p.data[f"program/{c}"].tolist() for c in PROGRAM_COLUMNS}
    return [{c: (str(cols[c][i]) if c in ("name", "kind") else int(cols[c][i])) for c in PROGRAM_COLUMNS}
            for i in range(len(cols["name"]))]


def segment_names(p: PlanFile) -> np.ndarray | None:
    """The segment name of every trajectory sample of a program's plan (None for one path)."""
    table = program_table(p)
    if not table:
        return None
    names = np.full(len(p.data["trajectory/t"]), "", dtype=object)
    for row in table:
        if row["trajectory_first"] >= 0:
            names[row["trajectory_first"]: row["trajectory_last"] + 1] = row["name"]
    return names


def _read(f: h5py.File, path: Path, name: str) -> PlanFile:
    attrs = {k: _plain(v) for k, v in f.attrs.items()}
    if attrs.get("format") != FORMAT:
        raise PlanFileError(f"{name} is not a redplan plan (format {shown(attrs.get('format'))})", field="PLAN")
    version = attrs.get("format_version")
    if not isinstance(version, int) or not 1 <= version <= FORMAT_VERSION:
        raise PlanFileError(f"{name} has format_version {shown(version)}; this redplan reads version "
                            f"{FORMAT_VERSION} (a newer redplan wrote it?)", field="PLAN")
    missing = [a for a in REQUIRED_ATTRS if a not in attrs]
    if missing:
        raise PlanFileError(f"{name} is incomplete: root attributes {', '.join(missing)} are missing", field="PLAN")
    out = PlanFile(path, attrs)

    def visit(key: str, obj: Any) -> None:
        if isinstance(obj, h5py.Dataset):
            nbytes = int(np.prod(obj.shape, dtype=np.float64)) * max(obj.dtype.itemsize, 1)
            if nbytes > MAX_DATASET_BYTES:
                raise PlanFileError(f"{name}: dataset {key} would take {nbytes / 2**30:.3g} GiB; a plan's datasets "
                                    f"are at most {MAX_DATASET_BYTES / 2**20:.0f} MiB", field="PLAN")
            arr = obj[()]
            if obj.dtype.kind in ("O", "S"):
                arr = np.array([x.decode() if isinstance(x, bytes) else x for x in np.atleast_1d(arr)])
            out.data[key] = arr
            if obj.dtype.kind in "biuf" and obj.size and not obj.fletcher32:
                out.unchecked.append(key)
            out.units[key] = _plain(obj.attrs.get("unit", ""))
            out.dataset_attrs[key] = {k: _plain(v) for k, v in obj.attrs.items()}
        elif isinstance(obj, h5py.Group):
            out.group_attrs[key] = {k: _plain(v) for k, v in obj.attrs.items()}

    f.visititems(visit)
    return out
