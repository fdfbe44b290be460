"""Compiled per-sample functions give the virtual machine's results, and are cached."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from planner.numerics import codegen

pytestmark = pytest.mark.skipif(codegen.compiler() is None, reason="no C compiler")


def _fn(name: str = "probe") -> ca.Function:
    x = ca.SX.sym("x", 3)
    p = ca.SX.sym("p", 2)
    y = ca.vertcat(ca.sin(x[0]) * p[0] + x[1] ** 3, ca.exp(-x[2] * p[1]) / (1 + x[0] ** 2))
    return ca.Function(name, [x, p], [y, ca.jacobian(y, x)])


def test_compiled_equals_virtual_machine_and_is_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("REDPLAN_CACHE", str(tmp_path))
    f = _fn()
    g = codegen.compiled(f)
    assert g is not f and g.class_name() != f.class_name()
    rng = np.random.default_rng(0)
    X, P = rng.normal(size=(3, 50)), rng.normal(size=(2, 50))
    for a, b in zip(f.map(50)(X, P), g.map(50)(X, P), strict=True):
        np.testing.assert_array_equal(np.array(a), np.array(b))  # the same IEEE operations
    libs = list((tmp_path / "codegen").glob("probe_*.so"))
    assert len(libs) == 1
    mtime = libs[0].stat().st_mtime_ns

    def no_codegen(*_):
        raise AssertionError("a cache hit generated code")

    monkeypatch.setattr(codegen, "_source", no_codegen)
    codegen.compiled(_fn())  # same function: loaded, neither generated nor rebuilt
    assert libs[0].stat().st_mtime_ns == mtime


def test_a_derived_function_is_cached_under_what_it_is_derived_from(tmp_path, monkeypatch):
    monkeypatch.setenv("REDPLAN_CACHE", str(tmp_path))
    x = ca.SX.sym("x", 3)

    def derived(c: float) -> tuple[ca.Function, str]:
        base = ca.Function("base", [x], [ca.sin(x[0]) * x[1] ** 2 + c * x[2] ** 3])
        L = base(x)
        f = ca.Function("probe_hessian", [x], [ca.hessian(L, x)[0]])
        return f, codegen.derived_key("hessian", [base], [__name__])

    f, key = derived(1.0)
    g = codegen.compiled(f, key)
    X = np.random.default_rng(1).normal(size=(3, 20))
    np.testing.assert_array_equal(np.array(f.map(20)(X)), np.array(g.map(20)(X)))
    assert key == derived(1.0)[1] and key != derived(2.0)[1]  # the base decides
    assert key != codegen.derived_key("gradient", [derived(1.0)[0]], [__name__])  # and the recipe
    assert __name__.rsplit(".", 1)[-1] in key  # and this module's text
    monkeypatch.setattr(ca.Function, "serialize", lambda self, *a: pytest.fail("serialised the derived function"))
    monkeypatch.setattr(codegen, "_source", lambda *_: pytest.fail("a cache hit generated code"))
    assert codegen.compiled(f, "\n".join(key.split("\n"))).class_name() == "External"


def test_a_cached_library_is_loaded_without_building_its_function(tmp_path, monkeypatch):
    monkeypatch.setenv("REDPLAN_CACHE", str(tmp_path))
    x = ca.SX.sym("x", 2)
    built = []

    def build() -> ca.Function:
        built.append(1)
        return ca.Function("probe_lazy", [x], [ca.hessian(ca.sin(x[0]) * x[1] ** 3, x)[0]])

    f = codegen.compiled_lazily("probe_lazy", "key 1", build)
    g = codegen.compiled_lazily("probe_lazy", "key 1", build)  # cached: not built again
    assert built == [1] and f.class_name() == g.class_name() == "External"
    np.testing.assert_array_equal(np.array(g([0.3, -1.2])), np.array(build()([0.3, -1.2])))
    codegen.compiled_lazily("probe_lazy", "key 2", build)  # another key is another library
    assert len(built) == 3
    with pytest.raises(ValueError, match="probe_other"):
        codegen.compiled_lazily("probe_other", "key 3", build)
    monkeypatch.setenv("REDPLAN_COMPILE", "0")
    assert codegen.compiled_lazily("probe_lazy", "key 1", build).class_name() == "SXFunction"


def test_compilation_off_and_too_large_stay_in_the_virtual_machine(tmp_path, monkeypatch):
    monkeypatch.setenv("REDPLAN_CACHE", str(tmp_path))
    f = _fn("probe_off")
    monkeypatch.setenv("REDPLAN_COMPILE", "0")
    assert codegen.compiled(f) is f
    monkeypatch.setenv("REDPLAN_COMPILE", "auto")
    monkeypatch.setattr(codegen, "MAX_SOURCE_BYTES", 10)
    assert codegen.try_compiled(f) is None and codegen.compiled(f) is f


def test_compiled_nlp_solver_equals_the_virtual_machine(tmp_path, monkeypatch):
    monkeypatch.setenv("REDPLAN_CACHE", str(tmp_path))
    x, p = ca.SX.sym("x", 3), ca.SX.sym("p", 2)
    nlp = {"x": x, "p": p, "f": ca.sumsqr(x - p[0]) + ca.sin(x[0] * x[1]),
           "g": ca.vertcat(x[0] ** 2 + x[1] ** 2 + x[2] - p[1], x[0] - x[2])}
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-12}
    vm = ca.nlpsol("probe_nlp", "ipopt", nlp, opts)
    cc = codegen.compiled_nlpsol("probe_nlp", "ipopt", nlp, opts)
    assert cc.get_function("nlp_hess_l").class_name() == "External"
    assert vm.get_function("nlp_hess_l").class_name() != "External"
    args = {"x0": [0.3, -0.2, 0.1], "p": [0.5, 2.0], "lbg": [0, 0], "ubg": [0, 0]}
    a, b = vm(**args), cc(**args)
    for k in ("x", "f", "g", "lam_g"):
        np.testing.assert_allclose(np.array(a[k]), np.array(b[k]), rtol=0, atol=1e-13)
    assert vm.stats()["iter_count"] == cc.stats()["iter_count"]
    assert len(list((tmp_path / "codegen").glob("nlp_probe_nlp_*.so"))) == 1
    with monkeypatch.context() as m:  # a cache hit builds the solver from the library alone
        m.setattr(codegen, "_source", lambda *_: (_ for _ in ()).throw(AssertionError("generated code")))
        again = codegen.compiled_nlpsol("probe_nlp", "ipopt", nlp, opts)
        np.testing.assert_allclose(np.array(again(**args)["x"]), np.array(b["x"]), rtol=0, atol=0)
    monkeypatch.setenv("REDPLAN_COMPILE", "0")
    off = codegen.compiled_nlpsol("probe_nlp", "ipopt", nlp, opts)
    assert off.get_function("nlp_hess_l").class_name() != "External"


def test_an_nlp_too_large_to_compile_whole_runs_over_compiled_pieces(tmp_path, monkeypatch):
    """Over the size limit, the NLP's MX graph calls per-sample functions compiled with their
    first and second derivatives: same solution and iterations as the virtual machine."""
    monkeypatch.setenv("REDPLAN_CACHE", str(tmp_path))
    q, p = ca.SX.sym("q", 3), ca.SX.sym("p", 2)
    stage = ca.Function("probe_stage", [q, p], [ca.vertcat(ca.sin(q[0]) * q[1] - p[0], q[2] ** 2 + q[0] * q[1] - p[1]),
                                                ca.exp(0.3 * q[0]) + ca.cos(q[1] * q[2])])
    M = 6

    def graph(wrap):
        Q, P = ca.MX.sym("Q", 3, M), ca.MX.sym("P", 2, M)
        rows, cost = wrap(stage).map(M)(Q, P)
        return {"x": ca.vec(Q), "p": ca.vec(P), "f": ca.sum2(cost) + ca.sumsqr(Q[:, 1:] - Q[:, :-1]),
                "g": ca.vec(rows)}

    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-12}
    nlp = graph(lambda f: f)
    args = {"x0": np.full(3 * M, 0.5), "p": np.tile([0.2, 0.7], M), "lbg": 0, "ubg": 0}
    vm = ca.nlpsol("probe_pieces", "ipopt", nlp, opts)
    adj = stage.reverse(1)
    piece = len(codegen._source("probe_stage", [stage, stage.forward(1), adj, adj.forward(1)]))
    monkeypatch.setattr(codegen, "MAX_SOURCE_BYTES", piece + 1)  # the pieces compile, the whole does not
    cc = codegen.compiled_nlpsol("probe_pieces", "ipopt", nlp, opts, pieces=graph)
    a, b = vm(**args), cc(**args)
    assert vm.stats()["success"] and cc.stats()["iter_count"] == vm.stats()["iter_count"]
    for k in ("x", "f", "lam_g"):
        np.testing.assert_allclose(np.array(a[k]), np.array(b[k]), rtol=0, atol=1e-10)
    assert len(list((tmp_path / "codegen").glob("probe_stage_d2_*.so"))) == 1  # one library for every M
    assert not list((tmp_path / "codegen").glob("nlp_probe_pieces_*.so"))


def test_plans_do_not_depend_on_compilation(monkeypatch):
    from planner.planning import plan
    from planner.studies.bench import PANDA_POSE
    from tests.helpers import problem_from

    task = {k: v for k, v in PANDA_POSE.items() if k != "name"}
    task = {**task, "path": {**task["path"], "samples": 40}}
    fast = plan(problem_from(task))
    monkeypatch.setenv("REDPLAN_COMPILE", "0")
    vm = plan(problem_from(task))
    np.testing.assert_allclose(fast.Q, vm.Q, rtol=0, atol=1e-11)
    assert fast.sample_class == vm.sample_class and fast.status == vm.status


def test_numpy_function_equals_casadi_dense_and_sparse_outputs_from_threads(tmp_path, monkeypatch):
    from concurrent.futures import ThreadPoolExecutor

    monkeypatch.setenv("REDPLAN_CACHE", str(tmp_path))
    x, p = ca.SX.sym("x", 3), ca.SX.sym("p", 2)
    y = ca.vertcat(ca.sin(x[0]) * p[0] + x[1] ** 3, ca.exp(-x[2] * p[1]))
    A = ca.horzcat(x, 2 * x)  # dense 3 x 2 matrix output: column-major in the buffer
    f = ca.Function("probe_np", [x, p], [y, ca.jacobian(y, x), A, ca.SX(0, 1)])  # the Jacobian is sparse
    assert not f.sparsity_out(1).is_dense()
    g = codegen.numpy_function(f)
    assert g.f.class_name() == "External"
    rng = np.random.default_rng(1)
    args = [(rng.normal(size=3), rng.normal(size=2)) for _ in range(40)]

    def both(a):
        return g(*a), [np.array(o) for o in f(*a)]

    with ThreadPoolExecutor(4) as pool:  # buffers per thread
        for got, want in pool.map(both, args):
            for u, v in zip(got, want, strict=True):
                assert u.shape == v.shape
                np.testing.assert_array_equal(u, v)
    out = g(*args[0])
    again = g(*args[1])
    assert not np.shares_memory(out[0], again[0])  # each call returns new arrays
    # an MX function (a mapaccum, as the Newton sweep) in the virtual machine, matrix arguments
    monkeypatch.setenv("REDPLAN_COMPILE", "0")
    s = ca.MX.sym("s", 2)
    u = ca.MX.sym("u", 1)
    acc = ca.Function("acc", [s, u], [s * 0.5 + u, ca.sum1(s)]).mapaccum("acc4", 4)
    h = codegen.numpy_function(acc)
    assert h.f is acc
    U = rng.normal(size=(1, 4))
    for a, b in zip(h(np.ones(2), U), acc(np.ones(2), U), strict=True):
        np.testing.assert_array_equal(a, np.array(b))


def test_background_compilation_runs_the_virtual_machine_and_fills_the_cache(tmp_path, monkeypatch):
    """Inside `compile_in_background` a function not compiled yet stays in the virtual machine
    while the compiler builds it; when the block ends the library is in the cache, and the next
    request loads it."""
    monkeypatch.setenv("REDPLAN_CACHE", str(tmp_path))
    monkeypatch.delenv("REDPLAN_COMPILE", raising=False)
    f = _fn("background_probe")
    with codegen.compile_in_background():
        assert codegen.compiled(f) is f
    assert list((tmp_path / "codegen").glob("background_probe_*.so"))
    g = codegen.compiled(_fn("background_probe"))
    assert g.class_name() != f.class_name()


def test_deferred_compilation_starts_after_the_block_in_a_detached_child(tmp_path, monkeypatch):
    """With `deferred`, nothing is generated or compiled inside the block (the function stays in
    the virtual machine and no source or library appears); when the block ends, a forked child
    builds the library for the next process, while this one goes on at once."""
    import time

    monkeypatch.setenv("REDPLAN_CACHE", str(tmp_path))
    monkeypatch.delenv("REDPLAN_COMPILE", raising=False)
    f = _fn("deferred_probe")
    with codegen.compile_in_background(wait=False, deferred=True):
        assert codegen.compiled(f) is f
        assert codegen.compiled(_fn("deferred_probe")).class_name() == f.class_name()  # noted once
        assert not (tmp_path / "codegen").exists() or not list((tmp_path / "codegen").iterdir())
    t0 = time.perf_counter()
    while not list((tmp_path / "codegen").glob("deferred_probe_*.so")) and time.perf_counter() - t0 < 60:
        time.sleep(0.1)
    assert list((tmp_path / "codegen").glob("deferred_probe_*.so"))
    assert codegen.compiled(_fn("deferred_probe")).class_name() != f.class_name()
    while list((tmp_path / "codegen").glob(codegen.DEFERRED_MARKER + "*")) and time.perf_counter() - t0 < 60:
        time.sleep(0.1)
    assert codegen._DEFERRED[0] is None  # outside a block, libraries are built as they are asked for


def test_a_failing_compiler_falls_back_to_the_virtual_machine(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("REDPLAN_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", "false")  # found, exits 1
    monkeypatch.setenv("REDPLAN_COMPILE", "auto")
    f = _fn("probe_failing")
    with caplog.at_level("WARNING", logger=codegen.__name__):
        assert codegen.compiled(f) is f
    assert "compiling probe_failing failed" in caplog.text and "exited with 1" in caplog.text
    assert not list((tmp_path / "codegen").glob("probe_failing_*.so"))
    monkeypatch.setenv("REDPLAN_COMPILE", "on")
    with pytest.raises(RuntimeError, match="false exited with 1"):
        codegen.compiled(_fn("probe_failing_on"))
