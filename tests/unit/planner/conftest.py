import numpy as np
import pytest

from planner.problem import LandingProblem


def asymmetric_problem(n: int, seed: int, clear: bool = True) -> LandingProblem:
    """Random instance with asymmetric flights (triangle inequality holds), quick-sense cheaper than sense."""
    rng = np.random.default_rng(seed)
    fly = rng.uniform(5.0, 100.0, size=(n + 1, n + 1))
    np.fill_diagonal(fly, 0.0)
    for via in range(n + 1):  # shortest-path closure: no detour through a site is ever cheaper
        fly = np.minimum(fly, fly[:, via:via + 1] + fly[via:via + 1, :])
    sense = rng.uniform(1.0, 30.0, size=n)
    land = rng.uniform(10.0, 150.0, size=n)
    l2g = rng.uniform(0.0, 100.0, size=n)
    qs = sense * rng.uniform(0.0, 1.0, size=n)
    # Clear preferences: returning from j never beats flying back to i and landing there.
    land_instead = fly[1:, 1:] + qs + land + l2g
    r2b = land_instead.max(axis=1) + rng.uniform(0.0, 200.0, size=n) if clear else rng.uniform(0.0, 50.0, size=n)
    return LandingProblem.from_matrix(
        p_good=rng.uniform(0.0, 1.0, size=n), sense_cost=sense, land_cost=land, land2goal_cost=l2g,
        quicksense_cost=qs, return2base_cost=r2b, fly_cost=fly,
    )


def paper_example() -> LandingProblem:
    """The seed paper's 2-site example with the costs of PPCP_NOTES.md."""
    fly = np.array([[0.0, 10.0, 12.0], [10.0, 0.0, 6.0], [12.0, 6.0, 0.0]])
    return LandingProblem.from_matrix(
        names=["site1", "site2"], p_good=[0.5, 0.5], sense_cost=[2.0, 2.0], land_cost=[5.0, 7.0],
        land2goal_cost=[0.0, 0.0], return2base_cost=[30.0, 30.0], fly_cost=fly,
    )


@pytest.fixture
def example() -> LandingProblem:
    return paper_example()


@pytest.fixture
def asymmetric():
    return asymmetric_problem
