"""Per-sample CasADi functions and NLP functions as compiled C, cached on disk.

CasADi evaluates SX functions in a virtual machine; the generated C code of the same
function runs faster, and per-sample evaluations are the cost of a plan.
`compiled(f)` generates the code, compiles it with the system's C compiler into
a shared library named after the hash of the serialised function (of what it is derived
from, for the large functions symbolic differentiation builds: `derived_key`), the
compiler, the flags and the CasADi version, and loads it with `casadi.external`; `compiled_nlpsol`
does the same for the functions an NLP solver calls. The library is kept under the
cache directory, so a problem structure (robot, criteria, task rows, form) is compiled
once per machine; plans of other paths with the same structure load it without
generating code again. `NumpyFunction` calls a function on numpy arrays through
CasADi's `Function.buffer()`, so the per-sample loops pay neither SWIG's nor the DM
conversions' overhead.

Configuration (environment):
- `REDPLAN_COMPILE`: `auto` (default: compile when a C compiler is found), `0` (never:
  every function runs in the virtual machine, with identical results), `1` (always;
  a failing compiler is an error then), `background` (what is not compiled yet runs in
  the virtual machine while compilers build it in detached processes, for the next
  process; the `redplan` command's default);
- `REDPLAN_CACHE`: cache directory (default `$XDG_CACHE_HOME/redplan` or `~/.cache/redplan`);
- `CC`: the compiler (default `cc`).
Compilation never changes a result: the generated code performs the same IEEE operations.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.util
import logging
import os
import shutil
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

import casadi as ca
import numpy as np

if TYPE_CHECKING:
    import subprocess

# subprocess, tempfile and shlex are imported where code is generated or compiled: loading a
# problem (`redplan check`) does neither
log = logging.getLogger(__name__)

T = TypeVar("T")

FLAGS = ("-O1", "-shared", "-fPIC")
# the optimiser's time grows faster than the code: sources above this many bytes (heavy
# criteria on 7-joint arms) are compiled without it (-O0: about a third of -O1's time, the
# code still several times faster than the virtual machine)
OPTIMISE_BYTES = 1_200_000
# generated sources above this size (heavy criteria on 7-joint arms reach megabytes) take
# the compiler minutes; they stay in the virtual machine
MAX_SOURCE_BYTES = 6_000_000
# part of every cache key: bump when the way code is generated here changes
CODE_VERSION = "2"


def _mode() -> str:
    """REDPLAN_COMPILE as "off", "on" or "auto"."""
    mode = os.environ.get("REDPLAN_COMPILE", _DEFAULT_MODE[0]).strip().lower()
    if mode == "background":
        return mode
    return "off" if mode in ("0", "off", "no", "false") else "on" if mode in ("1", "on", "yes", "true") else "auto"


_DEFAULT_MODE = ["auto"]  # REDPLAN_COMPILE when the environment does not set it


@contextlib.contextmanager
def compile_in_background(*, wait: bool = True, deferred: bool = False) -> Iterator[None]:
    """Within the block, REDPLAN_COMPILE defaults to `background` (worker processes forked
    inside inherit the default); at its end, with `wait`, every background compilation has
    reached the cache, else they go on in their own processes after this one ends.
    `deferred` (one process, one command): the libraries to build are only noted within the
    block, and at its end a detached child of this process generates their code and starts
    their compilers: the command's own work shares the cores with neither. Not for blocks
    whose work runs in worker processes (they never hand their notes over)."""
    previous, queue = _DEFAULT_MODE[0], _DEFERRED[0]
    _DEFAULT_MODE[0] = "background"
    if deferred:
        _DEFERRED[0] = []
    try:
        yield
    finally:
        _DEFAULT_MODE[0] = previous
        noted, _DEFERRED[0] = _DEFERRED[0], queue
        if deferred and noted:
            _build_detached(noted)
        if wait:
            wait_for_compilations()


# the libraries noted in a `compile_in_background(deferred=True)` block (None: outside one)
_DEFERRED: list[list[tuple[str, Callable[[], str], Path, str]] | None] = [None]
DEFERRED_MARKER = ".deferred-"  # in the cache's codegen folder while a detached child generates code
DEFERRED_TIMEOUT = 300  # s: a detached child still alive after this is ended by SIGALRM


def _build_detached(noted: list[tuple[str, Callable[[], str], Path, str]]) -> None:
    """Generate and compile `noted` in a forked grandchild that outlives this process (its own
    session, no terminal, standard streams on /dev/null); this process returns at once. Where
    fork is not available, here and now, in the background as before."""
    if not hasattr(os, "fork"):
        for name, source, lib, cc in noted:
            _generate_and_start(name, source, lib, cc)
        return
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    pid = os.fork()
    if pid:  # the child forks the builder and ends at once: reaped here, no zombie is left
        os.waitpid(pid, 0)
        return
    try:  # the builder, a grandchild: nothing of it reaches the command's output or its exit status
        os.setsid()
        if os.fork():
            os._exit(0)
        null = os.open(os.devnull, os.O_RDWR)
        for fd in (0, 1, 2):
            os.dup2(null, fd)
        logging.disable(logging.CRITICAL)
        import signal

        signal.alarm(DEFERRED_TIMEOUT)
        marker = noted[0][2].parent / f"{DEFERRED_MARKER}{os.getpid()}"
        marker.parent.mkdir(parents=True, exist_ok=True)
        marker.touch()
        try:
            for name, source, lib, cc in noted:
                with contextlib.suppress(Exception):
                    _generate_and_start(name, source, lib, cc)
        finally:
            marker.unlink(missing_ok=True)
    finally:
        os._exit(0)


def _generate_and_start(name: str, source: Callable[[], str], lib: Path, cc: str) -> None:
    """`source()` written out and its compiler started in a detached process (`_background`);
    a source above MAX_SOURCE_BYTES is remembered as too large instead."""
    if lib.exists():
        return
    src = _source_within_limit(name, source, lib)
    if src is not None:
        _background(name, src, lib, cc)


def compiler() -> str | None:
    """The C compiler to use, or None when compilation is off or no compiler exists."""
    if _mode() == "off":
        return None
    cc = shutil.which(os.environ.get("CC", "cc"))
    if cc is None and _mode() == "on":
        raise RuntimeError("REDPLAN_COMPILE=1 but no C compiler was found (set CC)")
    return cc


def cache_dir() -> Path:
    env = os.environ.get("REDPLAN_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "redplan"


def compiled(f: ca.Function, key: str | None = None) -> ca.Function:
    """`f` evaluated by compiled C code (same inputs, outputs and results), or `f` itself
    when compilation is off, no compiler exists, the code is too large or compiling fails.
    `key`: what determines `f` (`derived_key`), else its serialisation."""
    return try_compiled(f, key) or f


def try_compiled(f: ca.Function, key: str | None = None) -> ca.Function | None:
    """`f` as compiled C code, or None (the reason logged) when it is not compiled."""
    cc = compiler()
    if cc is None:
        return None
    return _or_none(f.name(), lambda: _load_or_build(f, cc, key))


def compiled_lazily(name: str, key: str, build: Callable[[], ca.Function]) -> ca.Function:
    """What `compiled(build(), key)` returns, without calling `build` when the library of `key`
    is in the cache: building a KKT system's derivatives symbolically costs more than loading
    its compiled code. `build()` must return a function called `name`."""
    cc = compiler()
    if cc is not None:
        lib, _ = _paths(name, key, cc)
        if lib.exists():
            return ca.external(name, str(lib))
    f = build()
    if f.name() != name:
        raise ValueError(f"compiled_lazily({name!r}): build() returned {f.name()!r}")
    return compiled(f, key)


def derived_key(recipe: str, bases: Sequence[ca.Function], modules: Sequence[str]) -> str:
    """The cache key of a function that the code of `modules` derives from `bases` by symbolic
    differentiation: the recipe (its name and parameters), the bases' serialisations and the
    modules' text. A KKT system's serialisation is ten to thirty times its criterion's and costs
    more than planning a small task; the key must name every module whose code shapes the
    derived function."""
    return "\n".join([f"derived:{recipe}", *(b.serialize() for b in bases), *(_module_digest(m) for m in modules)])


@functools.cache
def _module_digest(module: str) -> str:
    spec = importlib.util.find_spec(module)
    if spec is None or spec.origin is None:
        raise ValueError(f"no source for module {module}")
    return f"{module}:{hashlib.sha256(Path(spec.origin).read_bytes()).hexdigest()}"


def _or_none(what: str, build: Callable[[], T]) -> T | None:
    """build(), or None when compiling fails (logged; an error with REDPLAN_COMPILE=1)."""
    try:
        return build()
    except (OSError, RuntimeError) as exc:
        if _mode() == "on":
            raise
        log.warning("compiling %s failed (%s); using CasADi's virtual machine", what,
                    getattr(exc, "stderr", None) or exc)
        return None


def _load_or_build(f: ca.Function, cc: str, key: str | None = None) -> ca.Function | None:
    name = f.name()
    lib = _library(name, key or f.serialize(), lambda: _source(name, [f]), cc)
    return None if lib is None else ca.external(name, str(lib))


class NumpyFunction:
    """`f` called on numpy arrays: `F(*arrays)` returns its outputs as dense numpy arrays
    (new arrays each call).

    A call through CasADi's Python interface converts every argument and result between
    numpy and DM, which costs more than evaluating a small compiled function; CasADi's
    `Function.buffer()` evaluates into preallocated memory instead. The buffers here are
    per thread. Arguments are dense: vectors, or matrices given column by column."""

    def __init__(self, f: ca.Function) -> None:
        self.f = f
        self._nnz_in = [f.nnz_in(i) for i in range(f.n_in())]
        self._out = []  # (shape, flat C-order indices of the nonzeros, or None when dense)
        for i in range(f.n_out()):
            sp = f.sparsity_out(i)
            rows, cols = sp.get_triplet()
            self._out.append((sp.shape, None if sp.is_dense() else np.ravel_multi_index((rows, cols), sp.shape)))
        self._tls = threading.local()

    def _buffers(self) -> tuple:
        b = getattr(self._tls, "b", None)
        if b is None:
            buf, trigger = self.f.buffer()
            ins = [np.zeros(k) for k in self._nnz_in]
            outs = [np.zeros(self.f.nnz_out(i)) for i in range(self.f.n_out())]
            for i, a in enumerate(ins):
                buf.set_arg(i, memoryview(a))  # type: ignore[call-arg, arg-type]  # CasADi's stub
            for i, o in enumerate(outs):
                buf.set_res(i, memoryview(o))  # type: ignore[call-arg, arg-type]
            b = self._tls.b = (buf, trigger, ins, outs)  # the buffer does not own the arrays
        return b

    def __call__(self, *args) -> list[np.ndarray]:
        buf, trigger, ins, outs = self._buffers()
        for a, x in zip(ins, args, strict=True):
            a[:] = np.ravel(x, order="F")
        trigger()
        if buf.ret():
            raise RuntimeError(f"{self.f.name()}: evaluation failed")
        out = []
        for (shape, ix), o in zip(self._out, outs, strict=True):
            if ix is None:
                out.append(o.reshape(shape, order="F").copy())
            else:
                d = np.zeros(shape)
                d.flat[ix] = o
                out.append(d)
        return out


def numpy_function(f: ca.Function, key: str | None = None) -> NumpyFunction:
    """`compiled(f, key)` as a `NumpyFunction`."""
    return NumpyFunction(compiled(f, key))


def _source(name: str, functions: list[ca.Function]) -> str:
    """The C code of `functions` in one source."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        for f in functions:
            cg.add(f)
        cg.generate(tmp + os.sep)
        return Path(tmp, f"{name}.c").read_text()


def with_derivatives(f: ca.Function) -> ca.Function:
    """`f` as compiled C code that also holds its first and second directional derivatives
    (fwd1, adj1 and fwd1 of adj1, CasADi's names, which `casadi.external` looks up): an MX
    graph calling it — an NLP's constraints, their Jacobian, the Lagrangian Hessian, built
    with one derivative direction at a time (`max_num_dir` 1) — evaluates every call of `f`
    compiled, whatever the graph around it. `f` itself when it is not compiled."""
    cc = compiler()
    if cc is None:
        return f
    name = f.name()
    adj = f.reverse(1)
    parts = [f, f.forward(1), adj, adj.forward(1)]
    lib = _or_none(name, lambda: _library(f"{name}_d2", f.serialize(), lambda: _source(name, parts), cc))
    return f if lib is None else ca.external(name, str(lib))


NLPGraph = Callable[[Callable[[ca.Function], ca.Function]], dict]


def compiled_nlpsol(name: str, plugin: str, nlp: dict, opts: dict, *, pieces: NLPGraph | None = None) -> ca.Function:
    """`casadi.nlpsol(name, plugin, nlp, opts)` whose NLP functions (objective, constraints and
    their derivatives, the Lagrangian Hessian) are compiled C, cached like `compiled`; the
    solver itself is unchanged. Once compiled, the solver is made from the library alone:
    CasADi's symbolic derivatives of the NLP, which generating the code needs, are not built
    again. Where that code is too large, `pieces(wrap)` (the same NLP, an MX graph of per-sample
    functions, each passed through `wrap`) is built with `with_derivatives` pieces: the graph
    runs in the virtual machine, the per-sample work compiled, and the pieces' libraries serve
    every NLP size. Falls back to the virtual machine as `compiled` does."""
    cc = compiler()
    if cc is None:
        return ca.nlpsol(name, plugin, nlp, opts)
    empty = ca.SX if isinstance(nlp["x"], ca.SX) else ca.MX
    oracle = ca.Function("nlp", [nlp["x"], nlp.get("p", empty(0, 1))], [nlp["f"], nlp.get("g", empty(0, 1))],
                         ["x", "p"], ["f", "g"])
    solver = None

    def source() -> str:
        nonlocal solver
        solver = ca.nlpsol(name, plugin, nlp, opts)
        return _source(name, [solver.oracle(), *(solver.get_function(f) for f in solver.get_function())])

    key = "\n".join([oracle.serialize(), plugin, repr(sorted(opts.items()))])
    lib = _or_none(f"the NLP {name}", lambda: _library(f"nlp_{name}", key, source, cc))
    if lib is not None:
        return ca.nlpsol(name, plugin, str(lib), opts)
    if pieces is not None and _paths(f"nlp_{name}", key, cc)[1].exists():  # too large to compile whole
        compiled_pieces = []

        def wrap(f: ca.Function) -> ca.Function:
            g = with_derivatives(f)
            compiled_pieces.append(g is not f)
            return g

        graph = pieces(wrap)
        if all(compiled_pieces):  # not while they compile in the background
            piecewise = ca.Function("nlp", [graph["x"], graph["p"]], [graph["f"], graph["g"]], ["x", "p"],
                                    ["f", "g"], {"max_num_dir": 1})
            return ca.nlpsol(name, plugin, piecewise, opts)
    return solver if solver is not None else ca.nlpsol(name, plugin, nlp, opts)


def _library(name: str, key: str, source: Callable[[], str], cc: str) -> Path | None:
    """The shared library compiled from `source()`, once per machine: it is cached under the hash
    of `key` (the serialised CasADi function, which determines the generated code), so a cache
    hit neither generates nor compiles code. None: the source is too large (remembered)."""
    lib, skip = _paths(name, key, cc)
    if lib.exists():
        return lib
    if skip.exists():
        return None
    noted = _DEFERRED[0]
    if noted is not None and _mode() == "background":  # generated and compiled after the command
        if all(entry[2] != lib for entry in noted):
            noted.append((name, source, lib, cc))
        return None
    src = _source_within_limit(name, source, lib)
    if src is None:
        return None
    if _mode() == "background":  # this process runs the virtual machine; the library is for the next
        _background(name, src, lib, cc)
        return None
    _compile(name, src, lib, cc)
    return lib


def _paths(name: str, key: str, cc: str) -> tuple[Path, Path]:
    """The library of `key` and the marker saying its source is too large for MAX_SOURCE_BYTES."""
    version = getattr(ca, "__version__", "?")
    digest = hashlib.sha256("\n".join([key, cc, *FLAGS, version, CODE_VERSION]).encode()).hexdigest()[:20]
    lib = cache_dir() / "codegen" / f"{name}_{digest}.so"
    return lib, _too_large_marker(lib)


def _too_large_marker(lib: Path) -> Path:
    """The file saying the source of `lib` is above MAX_SOURCE_BYTES (it stays in the virtual machine)."""
    return lib.with_suffix(f".over{MAX_SOURCE_BYTES}")


def _source_within_limit(name: str, source: Callable[[], str], lib: Path) -> str | None:
    """`source()`, the cache folder of `lib` made; None where it is above MAX_SOURCE_BYTES (then
    remembered by `_too_large_marker`)."""
    src = source()
    lib.parent.mkdir(parents=True, exist_ok=True)
    if len(src) > MAX_SOURCE_BYTES:
        log.debug("%s: %d bytes of C, above %d; kept in the virtual machine", name, len(src), MAX_SOURCE_BYTES)
        _too_large_marker(lib).touch()
        return None
    return src


_PENDING: list[subprocess.Popen] = []


def _background(name: str, src: str, lib: Path, cc: str) -> None:
    """Compile in a detached process (the cores work in parallel): it outlives this one and
    moves the library into the cache when done, so no command waits for it at exit."""
    import shlex
    import subprocess
    import tempfile

    fd, tmp_src = tempfile.mkstemp(suffix=".c", dir=lib.parent)
    with os.fdopen(fd, "w") as fh:
        fh.write(src)
    tmp_lib = tmp_src[:-2] + ".so"
    q = shlex.quote
    script = (f"{q(cc)} {' '.join(_flags(src))} {q(tmp_src)} -o {q(tmp_lib)} -lm && mv -f {q(tmp_lib)} {q(str(lib))}; "
              f"rm -f {q(tmp_src)} {q(tmp_lib)}")
    log.debug("compiling %s in the background", name)
    _PENDING.append(subprocess.Popen(["sh", "-c", script], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL, start_new_session=True))


def wait_for_compilations() -> None:
    """Wait until every background compilation started here has reached the cache."""
    while _PENDING:
        _PENDING.pop().wait()


def _flags(src: str) -> tuple[str, ...]:
    return FLAGS if len(src) <= OPTIMISE_BYTES else ("-O0", *FLAGS[1:])


def _compile(name: str, src: str, lib: Path, cc: str) -> None:
    """Compile `src` into `lib`; a compiler's failure is a RuntimeError carrying its messages."""
    import subprocess
    import tempfile

    out_dir = lib.parent
    t0 = time.perf_counter()
    fd, tmp_src = tempfile.mkstemp(suffix=".c", dir=out_dir)
    with os.fdopen(fd, "w") as fh:
        fh.write(src)
    tmp_lib = tmp_src[:-2] + ".so"
    try:
        done = subprocess.run([cc, *_flags(src), tmp_src, "-o", tmp_lib, "-lm"], capture_output=True, text=True)
        if done.returncode:
            raise RuntimeError(f"{cc} exited with {done.returncode}: {done.stderr.strip()}")
        os.replace(tmp_lib, lib)  # atomic: parallel plans may compile the same function
    finally:
        for p in (tmp_src, tmp_lib):
            if os.path.exists(p):
                os.unlink(p)
    log.debug("compiled %s in %.2f s -> %s", name, time.perf_counter() - t0, lib)
