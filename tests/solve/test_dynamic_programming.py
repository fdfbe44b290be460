"""The global search's dynamic programme: clearance asked lazily, a blocked path named."""

from __future__ import annotations

import numpy as np
import pytest

from planner.errors import PlanningError
from planner.solve.globalsearch import dynamic_programming


def _graph(seed: int, samples: int = 30, per: int = 40) -> tuple[list[np.ndarray], list[np.ndarray]]:
    rng = np.random.default_rng(seed)
    nodes = [rng.uniform(-1.0, 1.0, size=(per, 2)) for _ in range(samples)]
    costs = [rng.uniform(0.0, 1.0, size=per) for _ in range(samples)]
    return nodes, costs


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_asking_only_about_reached_nodes_chooses_the_branch_of_the_eager_costs(seed):
    """The same choice as the costs with +inf at every refused node, while `admissible` is asked
    only about nodes that a branch reaches."""
    nodes, costs = _graph(seed)
    for k in range(1, len(nodes)):  # a node at every sample that no branch reaches (far from the one before)
        nodes[k] = np.vstack([nodes[k], [3.0 * k, 0.0]])
        costs[k] = np.append(costs[k], 0.0)
    wrap = np.zeros(2, dtype=bool)
    refused = [np.linalg.norm(K, axis=1) < 0.45 for K in nodes]  # a disc no branch may enter
    eager = [np.where(r, np.inf, c) for r, c in zip(refused, costs, strict=True)]
    asked: list[np.ndarray] = []

    def admissible(k: int, X: np.ndarray) -> np.ndarray:
        asked.append(X)
        return np.linalg.norm(X, axis=1) >= 0.45

    lazy = dynamic_programming(nodes, costs, 0.6, wrap, admissible)
    assert lazy == dynamic_programming(nodes, eager, 0.6, wrap)
    assert np.vstack(asked)[:, 0].max() <= 1.0  # the nodes no branch reaches are never asked about


def test_a_blocked_sample_stops_the_pass_there_and_is_named():
    """Every node of sample 12 refused: the pass asks nothing after it, and the error names it
    with its time."""
    nodes, costs = _graph(3)
    times = np.linspace(0.0, 2.9, len(nodes))
    asked: list[int] = []

    def admissible(k: int, X: np.ndarray) -> np.ndarray:
        asked.append(k)
        return np.full(len(X), k != 12)

    with pytest.raises(PlanningError, match="closer than environment.margin") as err:
        dynamic_programming(nodes, costs, 2.0, np.zeros(2, dtype=bool), admissible, times)
    assert err.value.sample == 12 and err.value.time == pytest.approx(times[12])
    assert max(asked) == 12
