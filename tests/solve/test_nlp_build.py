"""Build and solve are separate: the NLP can be inspected without running Ipopt."""

from __future__ import annotations

import numpy as np

from planner.solve.formulation import Formulation
from planner.solve.transcription import build_nlp
from tests.helpers import patent


def test_nlp_structure_without_solving():
    pr = patent("3_2", samples=50)
    form = Formulation(pr)
    nlp = build_nlp(form, 50)
    sizes = nlp.sizes
    assert sizes["samples"] == 50 and sizes["multipliers_per_sample"] == 0  # cofactor form
    assert sizes["hard_rows_per_sample"] == 1
    # variables: q and one slack per sample; constraints: task + hard rows, joint steps, one integral
    assert nlp.n_x == 50 * (3 + 1)
    assert nlp.n_g == 50 * (2 + 1) + 3 * 49 + 1
    Q = np.tile(pr.q_start, (50, 1))
    x = nlp.pack(Q)
    Q2, lam, sl = nlp.unpack(x)
    np.testing.assert_array_equal(Q2, Q)
    lbx, ubx = nlp.bounds(np.array([3, 4]))
    _, _, sl_lo = nlp.unpack(lbx)
    assert np.isinf(sl_lo[3]).all() and (sl_lo[0] == 0).all()


def test_multiplier_form_sizes():
    pr = patent("3_2", samples=20)
    task = pr.task.model_copy(update={"redundancy": pr.task.redundancy.model_copy(update={"form": "multiplier"})})
    from planner.task.problem import build_problem

    form = Formulation(build_problem(task, pr.text, pr.base_dir))
    nlp = build_nlp(form, 20)
    assert nlp.sizes["multipliers_per_sample"] == 2 and nlp.sizes["hard_rows_per_sample"] == 3


def test_window_nlp_solves_what_the_whole_path_nlp_solves():
    """One level, stationarity: only the free samples of 3.2's fold windows are variables;
    the whole-path NLP over all 200 samples reaches the same plan."""
    from planner.planning import Planner
    from planner.solve.transcription import build_window_nlp
    from planner.solve.windows import step_windows

    pr = patent("3_2")
    planner = Planner(pr)
    form = planner.formulation
    cont = planner.continuation(pr.q_start)
    N = len(cont.Q)
    free = np.array(sorted(set(cont.unmet) | set(step_windows(cont.Q, pr.options.max_step))))
    assert 0 < len(free) < N // 4
    win = build_window_nlp(form, len(free))
    # sized by the windows, not the path; q only (the stationarity rows, free there, are left out)
    assert win.n_x == len(free) * 3 and win.n_rows == 0
    w = win.solve(cont.Q, free)
    whole = build_nlp(form, N)
    c = np.zeros(1)
    full = whole.solve(whole.pack(cont.Q), free, c, np.full(1, np.inf))
    assert w.success and full.success
    np.testing.assert_allclose(w.Q, full.Q, atol=1e-6)
    L = pr.levels[0].objectives[0].bound
    assert abs(L.values(w.Q).sum() - L.values(full.Q).sum()) <= 1e-8 * L.values(full.Q).sum()
    held = np.setdiff1d(np.arange(N), free)
    np.testing.assert_array_equal(w.Q[held], cont.Q[held])
