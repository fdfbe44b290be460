from __future__ import annotations

import numpy as np
import pytest

from planner.model.sources import load_robot


def random_q(robot, rng, n=1):
    lo = np.where(np.isfinite(robot.lower), robot.lower, -np.pi)
    hi = np.where(np.isfinite(robot.upper), robot.upper, np.pi)
    return rng.uniform(lo, hi, size=(n, robot.n))


@pytest.fixture(scope="session", autouse=True)
def _array_cache(tmp_path_factory):
    """The fitted-data cache (sphere covers, start searches) starts empty in every session, so
    that no test depends on what an earlier session fitted."""
    import os

    os.environ["REDPLAN_ARRAY_CACHE"] = str(tmp_path_factory.mktemp("array-cache"))
    yield


@pytest.fixture(scope="session")
def planar3r():
    return load_robot("planar3r")


@pytest.fixture(scope="session")
def planar3r_abs():
    return load_robot("planar3r", coordinates="absolute")


@pytest.fixture(scope="session")
def panda():
    return load_robot("panda")


@pytest.fixture(scope="session")
def case_3_2_plan(tmp_path_factory):
    """Case 3.2 as its file says, planned once per session by the command line (a plan file to
    read back, damage or inspect; tests copy it before they change it)."""
    from click.testing import CliRunner

    from cli.main import cli
    from tests.helpers import PATENT

    out = tmp_path_factory.mktemp("case_3_2") / "p.h5"
    res = CliRunner().invoke(cli, ["plan", str(PATENT / "case_3_2_gravity.yaml"), "-o", str(out)])
    assert res.exit_code == 0, res.output
    return out


@pytest.fixture(scope="session")
def plans():
    """The patent's cases 3.1 to 3.4 as their files say, planned once per session."""
    from planner.planning import plan
    from tests.helpers import patent

    return {c: plan(patent(c)) for c in ("3_1", "3_2", "3_3", "3_4")}
