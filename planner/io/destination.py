"""Where redplan may write, and how: the file-safety rules of every output.

Rules (README, "Exit codes and file safety"):

- A destination that exists must be a regular file: a folder, a device, a FIFO
  or a socket is never replaced; nor is anything under /proc, /sys or /dev.
- A plan destination ends in `.h5` or `.hdf5`; if a file is there it must be a
  redplan plan, unless the caller passes `force` (a task file's `output:` may
  be someone else's choice, so it gets no such power).
- A protected file (the task file being planned) is never a destination.
- A figure destination has a suffix matplotlib writes.
- Writes go to a hidden temporary file in the destination folder, named with
  the writer's process id, renamed over the destination only when complete;
  temporaries left by a process that no longer runs (SIGKILL) are removed by
  the next write to the same destination. The final file follows the umask.
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Literal

import h5py

from planner.errors import OutputError, shown
from planner.io.planfile import FORMAT

Kind = Literal["plan", "figure", "file"]

PLAN_SUFFIXES = (".h5", ".hdf5")
# what matplotlib's Agg, PDF, PS, SVG and PGF backends write
FIGURE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".webp", ".pdf", ".svg", ".svgz", ".eps", ".ps",
                   ".pgf", ".raw", ".rgba")
NAME_MAX = 255  # bytes of a file name where the file system does not say
TEMPORARY_EXTRA = 32  # bytes the hidden temporary adds to a name (.NAME.PID.XXXXXXXX.tmp)
SYSTEM_ROOTS = (Path("/proc"), Path("/sys"), Path("/dev"))


def _under_system_root(path: Path) -> bool:
    resolved = path.resolve()
    return any(resolved == root or root in resolved.parents for root in SYSTEM_ROOTS)


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def _check_name(path: Path, name: str, field: str) -> None:
    """The name fits the file system (with the hidden temporary's prefix and suffix), and the
    path can be looked at (exit 2, not an OSError later)."""
    limit = NAME_MAX
    with contextlib.suppress(OSError, ValueError):
        limit = os.pathconf(path.parent if path.parent.exists() else ".", "PC_NAME_MAX")
    if len(os.fsencode(path.name)) + TEMPORARY_EXTRA > limit:
        raise OutputError(f"{name}: the file name is longer than this file system allows ({limit} bytes, less "
                          f"{TEMPORARY_EXTRA} for the temporary written first)", field=field)
    try:
        path.exists()
    except OSError as exc:
        raise OutputError(f"cannot use {name}: {exc.strerror or exc}", field=field) from None


def check_destination(path: str | Path, *, kind: Kind, protect: Iterable[Path] = (), force: bool = False,
                      field: str = "output") -> Path:
    """Fail (`OutputError`, exit 2) before any work when `path` may not be written; create
    missing folders. Returns the path."""
    path = Path(path)
    name = shown(str(path))
    _check_name(path, name, field)
    if path.is_dir():
        raise OutputError(f"{name} is a folder; give a file name such as plan.h5", field=field)
    if _under_system_root(path):
        raise OutputError(f"{name} is a system path (/proc, /sys, /dev); redplan does not write there", field=field)
    if path.exists() or path.is_symlink():
        try:
            mode = path.stat().st_mode
        except OSError as exc:  # a dangling link or no permission
            raise OutputError(f"cannot use {name}: {exc.strerror}", field=field) from None
        if not stat.S_ISREG(mode):
            raise OutputError(f"{name} exists and is not a regular file (a device, FIFO or socket); "
                              "redplan replaces only its own files", field=field)
        for p in protect:
            if _same_file(path, Path(p)):
                raise OutputError(f"{name} is the task file itself; choose another output", field=field)
        if kind == "plan" and not force and not is_plan_file(path):
            raise OutputError(f"{name} exists and is not a redplan plan; it is not replaced "
                              "(delete it, choose another name, or pass --force)", field=field)
    if kind == "plan" and path.suffix.lower() not in PLAN_SUFFIXES:
        raise OutputError(f"a plan file must end in {' or '.join(PLAN_SUFFIXES)}, got {name}", field=field)
    if kind == "figure" and path.suffix.lower() not in FIGURE_SUFFIXES:
        raise OutputError(f"a figure must end in one of {', '.join(FIGURE_SUFFIXES)}, got {name}", field=field)
    folder = path.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create output folder {shown(str(folder))}: {exc.strerror}", field=field) from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"output folder {shown(str(folder))} is not writable", field=field)
    return path


def is_plan_file(path: Path) -> bool:
    """A complete HDF5 file whose root says it is a redplan plan."""
    try:
        with h5py.File(path, "r") as f:
            return f.attrs.get("format") in (FORMAT, FORMAT.encode())
    except (OSError, ValueError):
        return False


def _temp_prefix(path: Path) -> str:
    return f".{path.name}."


def remove_stale_temporaries(path: Path) -> list[Path]:
    """Delete temporaries of `path` whose writing process no longer runs."""
    removed: list[Path] = []
    prefix = _temp_prefix(path)
    try:
        names = os.listdir(path.parent)
    except OSError:
        return removed
    for entry in names:
        if not (entry.startswith(prefix) and entry.endswith(".tmp")):
            continue
        pid_text = entry[len(prefix):].split(".", 1)[0]
        if not pid_text.isdigit() or process_alive(int(pid_text)):
            continue
        with contextlib.suppress(OSError):
            (path.parent / entry).unlink()
            removed.append(path.parent / entry)
    return removed


def process_alive(pid: int) -> bool:
    """Whether process `pid` runs (this one does)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def temporary_for(path: Path) -> Path:
    """A new, empty hidden temporary file next to `path`, named with this process id."""
    remove_stale_temporaries(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f"{_temp_prefix(path)}{os.getpid()}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise OutputError(f"cannot write to {shown(str(path.parent))}: {exc.strerror}", field="output") from None
    os.close(fd)
    return Path(tmp)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def written(path: Path, field: str = "output") -> Iterator[Path]:
    """A hidden temporary for `path` to write into; renamed over `path` when the block ends
    normally. On any exception the temporary is removed and `path` is left as it was; an
    `OSError` of writing (a full disk, a file size limit, a vanished folder) becomes an
    `OutputError` naming `field`."""
    tmp = temporary_for(path)
    try:
        yield tmp
        commit(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"cannot write {shown(str(path))}: {exc.strerror or exc}", field=field) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def replace_text(path: Path, text: str, field: str = "--output") -> None:
    """`path` replaced by a file of `text` (`written`: a link or special file put at `path`
    meanwhile is replaced, not written through)."""
    with written(path, field) as tmp:
        tmp.write_text(text)


def commit(tmp: Path, path: Path) -> Path:
    """Give `tmp` the permissions of a new file under the umask and rename it to `path`."""
    os.chmod(tmp, 0o666 & ~_umask())
    os.replace(tmp, path)
    return path
