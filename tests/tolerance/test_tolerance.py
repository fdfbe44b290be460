"""Tolerance regions (`path.tolerance`): every sample inside the region and on its exact
rows, the plan optimal inside it (against an independent per-sample SLSQP reference on
Pinocchio's kinematics), the bounds' rows and gradients against finite differences, the
multipliers' signs at an active bound, a zero-width region equal to the exact plan, and bad
input named."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from cli.main import cli
from planner.io.planfile import read_plan
from planner.planning.planner import planner_for
from planner.solve.active_set import ActiveSetSolver
from planner.solve.constraints import ToleranceBounds
from planner.task.load import load_problem
from tests.helpers import ROOT
from tests.tolerance import reference

TASKS = ROOT / "problems" / "tolerance"


def _write(tmp_path, name: str, edit=None, samples: int | None = None):
    d = yaml.safe_load((TASKS / f"{name}.yaml").read_text())
    d.pop("output")
    if samples:
        d["path"]["samples"] = samples
    if edit:
        edit(d)
    task = tmp_path / f"{name}.yaml"
    task.write_text(yaml.safe_dump(d))
    return task


def _plan(tmp_path, task) -> tuple[int, str]:
    res = CliRunner().invoke(cli, ["plan", str(task), "-o", str(task.with_suffix(".h5"))])
    return res.exit_code, res.output


@pytest.fixture(scope="module", params=["ur5_seam_about_axis", "panda_spray_cone"])
def planned(request, tmp_path_factory):
    tmp = tmp_path_factory.mktemp(request.param)
    task = _write(tmp, request.param, samples=60)
    code, out = _plan(tmp, task)
    assert code == 0, out
    d = yaml.safe_load(task.read_text())
    d["path"].pop("tolerance")
    if d["robot"]["model"] == "ur5":  # the exact 6-D pose leaves a 6-joint arm no redundancy: the twist held
        d["path"]["tolerance"] = {"about_axis": [-1, 1]}
    exact = tmp / "exact.yaml"
    exact.write_text(yaml.safe_dump(d))
    code, out = _plan(tmp, exact)
    assert code == 0, out
    plan = read_plan(task.with_suffix(".h5"))  # planned again with more samples where the trajectory needed them
    return load_problem(task, samples=len(plan["path/q"])), plan, read_plan(exact.with_suffix(".h5"))


def test_every_sample_is_inside_the_region_and_on_the_exact_rows(planned):
    pr, plan, _ = planned
    Q = plan["path/q"]
    reg = pr.taskspace.spec.tolerance
    for k in range(len(Q)):
        d, twist, swing = reference.deviation(pr, k, Q[k])
        for row in reference.constraints(pr, k)[0]["fun"](Q[k]):
            assert abs(row) < 1e-9
        assert reference.constraints(pr, k)[1]["fun"](Q[k]).min() > -1e-9
        if reg.twist_tolerated:
            assert reg.about_axis[0] - 1e-9 <= twist <= reg.about_axis[1] + 1e-9
        if reg.swing_tolerated:
            assert swing <= reg.cone + 1e-9
    # the file's deviation is the independent one
    col = plan["path/deviation"][:, 0]
    ref = [reference.deviation(pr, k, Q[k])[1 if reg.twist_tolerated else 2] for k in range(len(Q))]
    assert np.allclose(col, ref, atol=1e-12)


def test_the_plan_is_the_per_sample_optimum_inside_the_region_and_better_than_exact(planned):
    pr, plan, exact = planned
    Q = plan["path/q"]
    ks = list(range(0, len(Q), 6))
    ref = reference.per_sample(pr, Q[0], ks)
    ours = sum(reference.objective(pr, Q[k]) for k in ks)
    theirs = sum(ref[k][0] for k in ks)
    assert ours <= theirs + 0.01 * abs(theirs)
    # the exact plan pays for its exact rows (compared at the same path points)
    Qe = exact["path/q"]
    at = [k * (len(Qe) - 1) // (len(Q) - 1) for k in ks]
    assert (len(Qe) - 1) % (len(Q) - 1) == 0 or (len(Q) - 1) % (len(Qe) - 1) == 0
    assert ours < sum(reference.objective(pr, Qe[j]) for j in at)
    held = [s for s in plan["path/tolerance_active"] if s]
    assert held  # the region binds on both tasks
    assert any(n["kind"] == "tolerance_held" for n in plan.notes)


def test_the_bounds_and_their_gradients_against_finite_differences(tmp_path):
    for name in ("ur5_seam_about_axis", "panda_spray_cone", "panda_pick_box_post"):
        pr = load_problem(_write(tmp_path, name, samples=5))
        b = ToleranceBounds(pr)
        rng = np.random.default_rng(3)
        lo, hi = pr.robot.bounds.start_box()
        for _ in range(3):
            q = rng.uniform(lo, hi)
            aset = ActiveSetSolver(planner_for(pr).solver.kkt, b.sample_rows())
            vals, B, _ = aset.derivatives(q, pr.params[2], np.zeros(aset.rows))
            h = 1e-6
            fd = np.stack([(aset.values(q + h * e, pr.params[2]) - aset.values(q - h * e, pr.params[2])) / (2 * h)
                           for e in np.eye(pr.n)], axis=1)
            assert np.allclose(B, fd, atol=1e-6 * max(1.0, np.abs(B).max()))
            # the rows against the region's deviations computed from Pinocchio's placement
            d, twist, swing = reference.deviation(pr, 2, q)
            reg = pr.taskspace.spec.tolerance
            expected = []
            for i, w in enumerate(reg.box or ()):
                if w > 0:
                    expected += [w + d[i], w - d[i]]
            if reg.twist_tolerated:
                expected += [twist - reg.about_axis[0], reg.about_axis[1] - twist]
            if reg.swing_tolerated:
                expected.append((np.cos(swing) - np.cos(reg.cone)) / np.sin(reg.cone))
            assert np.allclose(vals.ravel(), expected, atol=1e-12)


def test_multipliers_at_an_active_bound_have_the_right_sign(planned):
    pr, plan, _ = planned
    Q = plan["path/q"]
    k = len(Q) // 2
    pl = planner_for(pr).rebound(Q[0])  # the criteria's scales referred to the plan's start, as the plan's were
    pr = pl.problem
    aset = ActiveSetSolver(pl.solver.kkt, ToleranceBounds(pr).sample_rows())
    active = aset.values(Q[k], pr.params[k]) < 1e-8
    assert active.any()
    z, nu = aset.multipliers(Q[k], pr.params[k], active)
    assert (nu[active] > 0).all()
    point = aset.solve(z, nu, pr.params[k], Q[k - 1], active)
    assert point.ok and np.abs(point.z[: pr.n] - Q[k]).max() < 1e-7
    # with the bound released, the point is not stationary: the criterion pushes out of the region
    F = pl.solver.kkt.at(pr.params[k], Q[k - 1])(z)[0]
    assert np.abs(F[: pr.n]).max() > 1e3 * np.abs(point_residual(aset, point, pr.params[k], Q[k - 1])).max()


def test_the_active_set_is_found_from_a_far_off_wrong_guess(planned):
    """At samples a bound holds, from the plan's configuration five samples back (with its own
    least-squares multipliers) and every wrong guess of the active set (none, all, each single
    row but the right one): the active-set solve ends at the plan's point with the plan's
    active set. A guess Newton cannot converge under (the opposite bound of the twist held:
    60 deg away) is made again from the start point."""
    pr, plan, _ = planned
    Q = plan["path/q"]
    pl = planner_for(pr).rebound(Q[0])
    pr = pl.problem
    aset = ActiveSetSolver(pl.solver.kkt, ToleranceBounds(pr).sample_rows())
    rows = aset.rows
    guesses = [np.zeros(rows, dtype=bool), np.ones(rows, dtype=bool)] + list(np.eye(rows, dtype=bool))
    tried = 0
    for k in range(12, len(Q), max(1, len(Q) // 8)):
        active = aset.values(Q[k], pr.params[k]) < 1e-8
        if not active.any():
            continue
        for guess in guesses:
            if np.array_equal(guess, active):
                continue
            z0, nu0 = aset.multipliers(Q[k - 5], pr.params[k], guess)
            point = aset.solve(z0, nu0, pr.params[k], Q[k - 1], guess)
            assert point.ok and np.array_equal(point.active, active), (k, guess)
            assert np.abs(point.z[: pr.n] - Q[k]).max() < 1e-7
            tried += 1
    assert tried >= 4


def point_residual(aset, point, p, q_prev):
    """The KKT residual with the active bounds held."""
    F = aset.kkt.at(p, q_prev)(point.z)[0].copy()
    _, B, _ = aset.derivatives(point.z[: aset.n], p, point.nu)
    F[: aset.n] -= B.T @ point.nu
    return F


def test_a_zero_width_region_is_the_exact_plan(tmp_path):
    def zero(d):
        d["path"]["tolerance"] = {"about_axis": [0, 0], "position": {"box": [0, 0, 0]}}

    def none(d):
        d["path"].pop("tolerance")

    a, b = _write(tmp_path, "ur5_seam_about_axis", zero, 30), tmp_path / "exact.yaml"
    d = yaml.safe_load(a.read_text())
    none(d)
    b.write_text(yaml.safe_dump(d))
    code, out = _plan(tmp_path, a)
    code2, out2 = _plan(tmp_path, b)
    # a 6-D pose on a 6-joint arm: no redundancy either way, the same message
    assert code == code2 == 2 and "no redundancy" in out and "no redundancy" in out2
    a2 = _write(tmp_path, "panda_spray_cone", lambda d: d["path"].update(tolerance={"cone": 0}), 30)
    d = yaml.safe_load(a2.read_text())
    d["path"].pop("tolerance")
    b2 = tmp_path / "exact2.yaml"
    b2.write_text(yaml.safe_dump(d))
    assert _plan(tmp_path, a2)[0] == 0 and _plan(tmp_path, b2)[0] == 0
    assert np.allclose(read_plan(a2.with_suffix(".h5"))["path/q"], read_plan(b2.with_suffix(".h5"))["path/q"],
                       rtol=0, atol=1e-9)


BAD = [
    ({"position": {"box": [-0.01, 0, 0]}}, "path.tolerance.position.box"),
    ({"position": {"radius": -1}}, "path.tolerance.position.radius"),
    ({"about_axis": [20, -20]}, "path.tolerance.about_axis"),
    ({"about_axis": [-200, 10]}, "path.tolerance.about_axis"),
    ({"cone": 190}, "path.tolerance.cone"),
    ({"cone": -1}, "path.tolerance.cone"),
    ({"frame": "world", "position": {"box": [0, 0, 0.01]}, "_coordinates": ["x", "y"]},
     "path.tolerance.position.box"),
    ({"about_axis": [-10, 10], "_orientation": "axis"}, "path.tolerance.about_axis"),
    ({"position": {"box": [0.01, 0, 0]}, "_orientation": "axis"}, "path.tolerance.frame"),
]


@pytest.mark.parametrize(("tolerance", "field"), BAD)
def test_bad_tolerance_is_exit_2_naming_the_field(tmp_path, tolerance, field):
    tol = copy.deepcopy(tolerance)

    def edit(d):
        p = d["path"]
        if "_coordinates" in tol:
            p["coordinates"] = tol.pop("_coordinates")
            p["line"] = {"start": p["line"]["start"][:2], "end": p["line"]["end"][:2]}
            p["orientation"] = "axis"
            p.pop("rpy", None)
            p["direction"] = [0, 0, -1]
        if "_orientation" in tol:
            p["orientation"] = tol.pop("_orientation")
            p.pop("rpy", None)
            p["direction"] = [0, 0, -1]
        p["tolerance"] = tol

    task = _write(tmp_path, "panda_spray_cone", lambda d: None)
    d = yaml.safe_load(task.read_text())
    d["path"]["orientation"] = "full"
    d["path"].pop("direction")
    d["path"]["rpy"] = [180, 0, 0]
    edit(d)
    task.write_text(yaml.safe_dump(d))
    res = CliRunner().invoke(cli, ["plan", str(task), "-o", str(tmp_path / "out.h5")])
    assert res.exit_code == 2, res.output
    assert field in res.output and "Traceback" not in res.output
    assert not (tmp_path / "out.h5").exists()


def test_the_figure_shows_the_deviation_against_its_bounds(planned, tmp_path):
    _, plan, _ = planned
    res = CliRunner().invoke(cli, ["plot", str(plan.path), "-o", str(tmp_path / "fig.png")])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "fig.png").stat().st_size > 10_000


def test_the_timed_trajectory_stays_in_the_region_between_samples(planned):
    """Both tasks hold their target orientation constant along the path: the twist and the swing
    of every trajectory sample are measured against it (Pinocchio), without the path parameter."""
    pr, plan, _ = planned
    reg = pr.taskspace.spec.tolerance
    for qk in plan["trajectory/q"]:
        _, twist, swing = reference.deviation(pr, 0, qk)
        if reg.twist_tolerated:
            assert reg.about_axis[0] - 1e-3 <= twist <= reg.about_axis[1] + 1e-3
        if reg.swing_tolerated:
            assert swing <= reg.cone + 1e-3


def test_priorities_keep_the_region(tmp_path):
    """Two levels (the whole-path NLP, level by level, with the region's bounds)."""
    def levels(d):
        d["redundancy"]["tasks"] = [{"criterion": "gravity", "priority": 1},
                                    {"criterion": "joint_limits", "priority": 2}]

    task = _write(tmp_path, "panda_spray_cone", levels, samples=40)
    code, out = _plan(tmp_path, task)
    assert code == 0, out
    plan = read_plan(task.with_suffix(".h5"))
    pr = load_problem(task, samples=len(plan["path/q"]))
    for k, q in enumerate(plan["path/q"]):
        eq, ineq = reference.constraints(pr, k)
        assert np.abs(eq["fun"](q)).max() < 1e-9
        assert ineq["fun"](q).min() > -1e-9
    assert any(plan["path/tolerance_active"])


def test_the_pick_box_keeps_the_post_and_beats_its_exact_twin(tmp_path):
    """The box around the post: every sample inside the box and on the exact rows, the summed
    criterion within 1 % of the per-sample reference with the same box and the post (coal's
    distances), and below the exact twin's (every row exact, the same samples and post). The
    region's best optimum at s_0 folds; the exact twin's start and the weighing of the best
    branches give the plan below the exact one."""
    task = _write(tmp_path, "panda_pick_box_post", samples=60)
    code, out = _plan(tmp_path, task)
    assert code == 0, out
    d = yaml.safe_load(task.read_text())
    d["path"].pop("tolerance")
    exact = tmp_path / "exact.yaml"
    exact.write_text(yaml.safe_dump(d))
    code, out = _plan(tmp_path, exact)
    assert code == 0, out
    plan, Qe = read_plan(task.with_suffix(".h5")), read_plan(exact.with_suffix(".h5"))["path/q"]
    pr = load_problem(task, samples=len(plan["path/q"]))
    Q = plan["path/q"]
    for k in range(len(Q)):
        eq, ineq = reference.constraints(pr, k)
        assert np.abs(eq["fun"](Q[k])).max() < 1e-9 and ineq["fun"](Q[k]).min() > -1e-9
    assert min(pr.scene.clearance(Q, remembered=False).distance) >= pr.margin - 1e-6
    ks = list(range(0, len(Q), 6))
    ref = reference.per_sample(pr, Q[0], ks, clearance=True)
    ours = sum(reference.objective(pr, Q[k]) for k in ks)
    assert ours <= sum(ref[k][0] for k in ks) * 1.01
    # the mean over the samples (either plan may have been planned again with more samples)
    mean = np.mean([reference.objective(pr, q) for q in Q])
    assert mean < (1 - 0.005) * np.mean([reference.objective(pr, q) for q in Qe])
