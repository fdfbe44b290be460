"""The sphere cover of a URDF robot's collision geometry (planner.model.spheres): never farther
from an obstacle than the geometry itself (coal), rows whose gradient is the finite-difference
one, and a Panda planned around a post on them, the post holding the optimum."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from planner.api import load_problem
from planner.model.collision import CollisionScene, CoverRows, obstacle
from tests.helpers import ROOT

POSE_LINE = ROOT / "problems" / "robots" / "panda_pose_line_gravity.yaml"
POST = ROOT / "problems" / "robots" / "panda_pose_line_post.yaml"


def _stl(path, points: np.ndarray) -> None:
    """An ASCII STL of the tetrahedron on four points."""
    faces = [(0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3)]
    lines = ["solid t"]
    for f in faces:
        lines += ["facet normal 0 0 0", "outer loop", *[f"vertex {x} {y} {z}" for x, y, z in points[list(f)]],
                  "endloop", "endfacet"]
    path.write_text("\n".join([*lines, "endsolid t"]) + "\n")


@pytest.fixture(scope="module")
def panda():
    return load_problem(POSE_LINE, samples=5).robot


def test_the_cover_is_never_farther_from_an_obstacle_than_the_links(panda, tmp_path_factory):
    """At random configurations, for every link and every shape (mesh included), the cover's
    distance is at most coal's on the collision meshes (where they do not penetrate)."""
    tmp = tmp_path_factory.mktemp("mesh")
    _stl(tmp / "part.stl", np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]]))
    specs = [{"name": "ball", "shape": "sphere", "center": [0.4, 0.2, 0.5], "radius": 0.08},
             {"name": "crate", "shape": "box", "center": [0.3, -0.3, 0.3], "size": [0.2, 0.3, 0.1], "rpy": [0, 0, 30]},
             {"name": "rod", "shape": "capsule", "start": [-0.3, 0.3, 0.0], "end": [-0.3, 0.3, 1.0], "radius": 0.03},
             {"name": "post", "shape": "cylinder", "start": [0.0, -0.3, 0.0], "end": [0.1, -0.3, 0.9], "radius": 0.04},
             {"name": "part", "shape": "mesh", "file": "part.stl", "position": [0.2, 0.3, 0.6]}]
    obstacles = [obstacle(s, np.pi / 180, tmp, f"environment.obstacles[{i}]") for i, s in enumerate(specs)]
    scene = CollisionScene(panda, obstacles, self_collision=True)
    sp = scene.spheres
    rng = np.random.default_rng(0)
    lo, hi = panda.bounds.start_box()
    checked = 0
    for q in rng.uniform(lo, hi, size=(40, panda.n)):
        obst, pairs = scene.cover_distances(q[None])
        for (i, j), exact in scene.pair_distances(q).items():
            if exact <= 0:
                continue  # penetration depths are coal's estimates
            if j >= scene.link_count:
                cover = obst[0, sp.geometry == i, j - scene.link_count].min()
            else:
                a, b = scene.sphere_pairs.T
                cover = pairs[0, (sp.geometry[a] == i) & (sp.geometry[b] == j)].min()
            assert cover <= exact + 1e-9, (scene.names[i], scene.names[j], cover, exact)
            checked += 1
    assert checked > 1000
    Q = rng.uniform(lo, hi, size=(40, panda.n))
    exact = scene.clearance(Q, remembered=False).distance
    for margin in (0.0, 0.02, 0.05):  # coal only where the cover leaves it open, the same answer
        np.testing.assert_array_equal(scene.keeps(Q, margin), exact >= margin)


def test_the_cover_rows_gradient_is_the_finite_difference_one(panda):
    specs = [{"name": "ball", "shape": "sphere", "center": [0.4, 0.2, 0.5], "radius": 0.08},
             {"name": "crate", "shape": "box", "center": [0.3, -0.3, 0.3], "size": [0.2, 0.3, 0.1]},
             {"name": "post", "shape": "cylinder", "start": [0.0, -0.3, 0.0], "end": [0.0, -0.3, 1.0], "radius": 0.04}]
    obstacles = [obstacle(s, 1.0, ROOT, f"environment.obstacles[{i}]") for i, s in enumerate(specs)]
    scene = CollisionScene(panda, obstacles, self_collision=True)
    K = len(scene.spheres.radii)
    rows = CoverRows(tuple((k, o) for k in range(K) for o in range(3)), tuple(map(tuple, scene.sphere_pairs[:200])))
    from planner.model.symbolic import SymbolicModel

    sym = SymbolicModel(panda)
    f = scene.cover_function(sym.joint_poses, sym.q, rows, 0.01)
    J = ca.Function("J", [sym.q], [ca.jacobian(f(sym.q), sym.q)])
    rng = np.random.default_rng(1)
    lo, hi = panda.bounds.start_box()
    h = 1e-6
    for q in rng.uniform(lo, hi, size=(5, panda.n)):
        fd = np.column_stack([(np.asarray(f(q + h * e)) - np.asarray(f(q - h * e))).ravel() / (2 * h)
                              for e in np.eye(panda.n)])
        # rows with a unique nearest point (box edges and segment ends are kinks): most of them
        ok = np.isclose(np.asarray(J(q)), fd, rtol=1e-5, atol=1e-6).all(axis=1)
        assert ok.mean() > 0.98
        # the rows' values are the cover distances less the margin
        obst, pairs = scene.cover_distances(q[None])
        want = np.concatenate([obst[0][tuple(np.array(rows.obstacle).T)], pairs[0, :200]]) - 0.01
        np.testing.assert_allclose(np.asarray(f(q)).ravel(), want, atol=2e-6)


def test_the_panda_goes_around_the_post_and_the_post_holds_its_optimum():
    """Planned without it, link 4 passes into the post; with it, every sample keeps the margin
    on the collision meshes, the timed trajectory within 5 mm of it, and where the post holds the
    optimum the criterion would fall only by moving towards it (KKT: mu > 0)."""
    from planner.planning import plan
    from planner.timing import time_plan

    pr = load_problem(POST)
    free = load_problem(POSE_LINE)
    assert pr.scene is not None
    before = pr.scene.clearance(plan(free).Q).distance.min()
    assert before < pr.margin
    r = plan(pr)
    assert r.clearance.min() >= pr.margin - 1e-9
    assert r.worst_task_error < 1e-9 and pr.robot.bounds.contains(r.Q).all()
    timed = time_plan(r)
    assert pr.scene.clearance(timed.q).distance.min() >= pr.margin - 0.005
    held = np.asarray(r.held_by_obstacle)
    assert held.size >= 10
    from planner.diagnostics import NoteKind

    assert not r.notes_of(NoteKind.OBSTACLE_DETOUR)  # holding it costs 0.45 %: no hint
    from planner.planning import planner_for

    form = planner_for(pr).formulation
    kkt = planner_for(pr).solver.kkt
    agree = 0
    for k in held:
        z = kkt.multipliers(r.Q[k], pr.params[k])
        F, Jz = kkt.at(pr.params[k], r.Q[k])(z)
        t = np.linalg.svd(Jz[pr.n:, :pr.n])[2][-1]  # the self-motion direction (r = 1)
        qa, qb = r.Q[k] + 1e-5 * t, r.Q[k] - 1e-5 * t
        dL = float(form.top_cost(qa, pr.params[k])) - float(form.top_cost(qb, pr.params[k]))
        dd = pr.scene.clearance(np.array([qa, qb])).distance @ [1.0, -1.0]
        agree += dL * dd > 0
    assert agree >= 0.8 * held.size, (agree, held.size)


def test_the_clearance_criterion_is_a_smooth_minimum_of_the_cover_distances():
    """L = -s log sum exp(-min(d_i, influence)/s): at most the smallest cover distance and within
    s log(count) of it; its gradient is the finite-difference one; without obstacles it does not
    apply; an unknown obstacle name lists the ones that exist."""
    from planner.criteria import make_criterion
    from planner.errors import NotApplicableError, UnknownNameError

    pr = load_problem(POST, samples=5)
    crit = make_criterion("clearance", {"influence": 0.5})
    b = crit.bind(pr.ctx)
    sp = pr.scene.spheres
    rng = np.random.default_rng(2)
    lo, hi = pr.robot.bounds.start_box()
    for q in rng.uniform(lo, hi, size=(5, pr.n)):
        d = pr.scene.cover_distances(q[None])[0][0, :, 0]
        value = float(b.values(q[None])[0])
        assert value <= min(d.min(), 0.5) + 1e-12
        assert value >= min(d.min(), 0.5) - 0.01 * np.log(len(sp.radii)) - 1e-12
        g = b.gradient(q)
        h = 1e-6
        fd = [(float(b.values((q + h * e)[None])[0]) - float(b.values((q - h * e)[None])[0])) / (2 * h)
              for e in np.eye(pr.n)]
        np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-7)
    with pytest.raises(NotApplicableError):
        make_criterion("clearance").bind(load_problem(POSE_LINE, samples=5).ctx)
    with pytest.raises(UnknownNameError, match="post"):
        make_criterion("clearance", {"obstacles": ["pillar"]}).bind(pr.ctx)


def test_a_plan_among_obstacles_records_its_clearance_criterion(tmp_path):
    from planner.api import run
    from planner.io.planfile import read_plan

    out = run(POST, output=tmp_path / "p.h5")
    p = read_plan(tmp_path / "p.h5")
    series = np.asarray(p["path/criteria/clearance"])
    assert series.shape == (len(out.result.Q),)
    pr = out.result.problem
    to_post = CollisionScene(pr.robot, pr.scene.specs, self_collision=False).clearance(out.result.Q).distance
    assert np.all(series <= to_post + 1e-9)  # the cover is never farther than the links


def test_the_figure_draws_a_spatial_arms_obstacles_and_a_clearance_panel(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from planner.api import run
    from planner.io.figures import draw_obstacles_3d
    from planner.io.planfile import read_plan

    run(POST, output=tmp_path / "p.h5", plot=tmp_path / "p.png")
    assert (tmp_path / "p.png").stat().st_size > 10_000
    fig = plt.figure()
    ax = fig.add_subplot(projection="3d")
    assert draw_obstacles_3d(ax, read_plan(tmp_path / "p.h5")) == 1
    plt.close(fig)


def test_the_panda_keeps_its_own_links_apart():
    """Self-collision: without the environment link 5 comes to 4.2 cm of link 1; with a 4.5 cm
    margin every sample keeps it on the collision meshes, the two links holding the optimum."""
    from planner.diagnostics import NoteKind
    from planner.planning import plan

    pr = load_problem(ROOT / "problems" / "robots" / "panda_self_collision.yaml")
    r = plan(pr)
    assert r.clearance.min() >= pr.margin - 1e-9 and r.worst_task_error < 1e-9
    (note,) = r.notes_of(NoteKind.OBSTACLE_HELD)
    assert note.data["by"] == ["panda_link1_0 against panda_link5_0"]
    free = plan(load_problem(ROOT / "problems" / "robots" / "panda_joint_inertia.yaml"))
    assert pr.scene.clearance(free.Q).distance.min() < pr.margin


def test_the_xarm7_keeps_the_margin_on_its_links_not_on_its_cover(monkeypatch):
    """Link 4's cover is centimetres larger than its mesh where the pillar holds the optimum: held
    by the cover rows alone, the link keeps about 2.5 cm for a 1 cm margin. The calibration rounds
    relax each sample's cover row by a share of that excess: the exact clearance at the held
    samples comes within 5 mm of the margin and never below it, on the samples and (within 5 mm)
    on the timed trajectory, and the summed criterion falls."""
    import planner.planning.obstacle_nlps as planning
    from planner.planning import plan
    from planner.timing import time_plan

    pr = load_problem(ROOT / "problems" / "robots" / "xarm7_circle_pillar.yaml")
    r = plan(pr)
    assert pr.scene is not None and r.worst_task_error < 1e-9 and pr.robot.bounds.contains(r.Q).all()
    exact = pr.scene.clearance(r.Q).distance
    assert exact.min() >= pr.margin - 1e-9
    held = np.asarray(r.held_by_obstacle)
    assert held.size >= 10 and exact[held].min() <= pr.margin + 0.005
    assert pr.scene.clearance(time_plan(r).q).distance.min() >= pr.margin - 0.005
    monkeypatch.setattr(planning, "CALIBRATION_ROUNDS", 0)
    cover_only = plan(load_problem(ROOT / "problems" / "robots" / "xarm7_circle_pillar.yaml"))
    assert pr.scene.clearance(cover_only.Q[cover_only.held_by_obstacle]).distance.min() > pr.margin + 0.01
    criterion = pr.levels[0].first.values
    assert criterion(r.Q).sum() < criterion(cover_only.Q).sum()


def test_a_mesh_cover_is_cached_on_disk_and_a_damaged_entry_is_fitted_again(tmp_path, monkeypatch):
    """The second process reads the sphere cover a first one fitted (bit for bit the same); a
    cache file that is garbage, or holds NaN, is ignored and written again."""
    import coal

    from planner.model import spheres
    from planner.model.meshes import load_mesh
    from tests.model.test_robot_files import _cube_stl

    monkeypatch.setenv("REDPLAN_ARRAY_CACHE", str(tmp_path / "cache"))
    (tmp_path / "m.stl").write_text(_cube_stl(0.05))
    mesh = load_mesh(tmp_path / "m.stl", "f")
    assert isinstance(mesh, coal.BVHModelBase)
    fitted = spheres.cluster_spheres(spheres.mesh_surface(mesh))
    first = spheres.mesh_cover(mesh)
    (entry,) = (tmp_path / "cache" / "mesh_cover").glob("*.npz")
    calls = []
    monkeypatch.setattr(spheres, "cluster_spheres", lambda p: calls.append(1) or fitted)
    second = spheres.mesh_cover(mesh)
    assert not calls  # read from the cache
    for a, b in ((first, fitted), (second, fitted)):
        np.testing.assert_array_equal(a.centres, b.centres)
        np.testing.assert_array_equal(a.radii, b.radii)
    for damage in (b"not an npz file", None):
        if damage is None:
            np.savez(entry, centres=np.full((1, 3), np.nan), radii=np.ones(1))
        else:
            entry.write_bytes(damage)
        calls.clear()
        again = spheres.mesh_cover(mesh)
        assert calls == [1]
        np.testing.assert_array_equal(again.radii, fitted.radii)
