"""Policy trees (CONTRACTS.md section 2): JSON round trip, exact evaluation, rollout, text and PNG.

Locations are indexed as in `LandingProblem.fly_cost`: 0 is the base, i + 1 is
site i. A tree is evaluated against the real belief: a site sensed again
repeats its first outcome, so forgetting policies are charged what they cost.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Union

import numpy as np

from planner.problem import LandingProblem

UNKNOWN, BAD, GOOD = 0, 1, 2


class PolicyError(ValueError):
    """Malformed or infeasible policy tree."""

    input_error = True


@dataclass(frozen=True, slots=True)
class FlyTo:
    """Fly from the current location to `site`, sense it, branch on the outcome."""

    site: int
    if_good: "Node"
    if_bad: "Node"


@dataclass(frozen=True, slots=True)
class Land:
    """Land at `site`: the one just sensed good, or a remembered good one (fly back + quick-sense)."""

    site: int


@dataclass(frozen=True, slots=True)
class ReturnToBase:
    """Every site is bad: fly home."""


Node = Union[FlyTo, Land, ReturnToBase]


@dataclass(frozen=True, slots=True)
class Rollout:
    """One execution of a tree under a ground truth."""

    cost: float
    visited: tuple[int, ...]
    landed_site: int | None


# ------------------------------------------------------------------ JSON
def policy_to_dict(node: Node) -> dict:
    if isinstance(node, FlyTo):
        return {"fly_to": node.site, "if_good": policy_to_dict(node.if_good), "if_bad": policy_to_dict(node.if_bad)}
    if isinstance(node, Land):
        return {"land": node.site}
    return {"return_to_base": True}


def policy_from_dict(obj: Any, n_sites: int | None = None, where: str = "policy") -> Node:
    if not isinstance(obj, dict):
        raise PolicyError(f"{where}: must be an object")
    keys = set(obj)
    if keys == {"fly_to", "if_good", "if_bad"}:
        return FlyTo(
            _site(obj["fly_to"], n_sites, f"{where}.fly_to"),
            policy_from_dict(obj["if_good"], n_sites, f"{where}.if_good"),
            policy_from_dict(obj["if_bad"], n_sites, f"{where}.if_bad"),
        )
    if keys == {"land"}:
        return Land(_site(obj["land"], n_sites, f"{where}.land"))
    if keys == {"return_to_base"}:
        if obj["return_to_base"] is not True:
            raise PolicyError(f"{where}.return_to_base: must be true")
        return ReturnToBase()
    raise PolicyError(f"{where}: unknown node with keys {sorted(keys)}")


def _site(value: Any, n_sites: int | None, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0 or (n_sites is not None and value >= n_sites):
        raise PolicyError(f"{where}: must be a site index in [0, {n_sites}), got {value!r}")
    return value


# ------------------------------------------------------------------ evaluation
def _land_cost(problem: LandingProblem, loc: int, site: int, status: list[int]) -> float:
    if status[site] != GOOD:
        raise PolicyError(f"land at site {site} which is not known good")
    if loc == site + 1:
        return float(problem.finish_cost[site])
    return float(problem.fly_cost[loc, site + 1] + problem.quicksense_cost[site] + problem.finish_cost[site])


def _return_cost(problem: LandingProblem, loc: int, status: list[int]) -> float:
    if loc == 0 or any(s != BAD for s in status):
        raise PolicyError("return to base before every site is known bad")
    return float(problem.return2base_cost[loc - 1])


def expected_cost(problem: LandingProblem, node: Node) -> float:
    """Exact expected cost of a tree over the priors (independent sites)."""

    def value(node: Node, loc: int, status: list[int]) -> float:
        if isinstance(node, Land):
            return _land_cost(problem, loc, node.site, status)
        if isinstance(node, ReturnToBase):
            return _return_cost(problem, loc, status)
        k = node.site
        step = float(problem.fly_cost[loc, k + 1] + problem.sense_cost[k])
        if status[k] == GOOD:
            return step + value(node.if_good, k + 1, status)
        if status[k] == BAD:
            return step + value(node.if_bad, k + 1, status)
        p = float(problem.p_good[k])
        total = step
        for outcome, weight, branch in ((GOOD, p, node.if_good), (BAD, 1.0 - p, node.if_bad)):
            if weight > 0.0:
                status[k] = outcome
                total += weight * value(branch, k + 1, status)
        status[k] = UNKNOWN
        return total

    return value(node, 0, [UNKNOWN] * problem.n_sites)


def rollout(problem: LandingProblem, node: Node, truth) -> Rollout:
    """Walk the tree with sensing outcomes taken from `truth` (True = good, per site)."""
    truth = [bool(t) for t in truth]
    if len(truth) != problem.n_sites:
        raise PolicyError(f"truth has {len(truth)} entries for {problem.n_sites} sites")
    status = [UNKNOWN] * problem.n_sites
    loc, cost, visited = 0, 0.0, []
    while isinstance(node, FlyTo):
        k = node.site
        cost += float(problem.fly_cost[loc, k + 1] + problem.sense_cost[k])
        visited.append(k)
        status[k] = GOOD if truth[k] else BAD
        loc = k + 1
        node = node.if_good if truth[k] else node.if_bad
    if isinstance(node, Land):
        return Rollout(cost + _land_cost(problem, loc, node.site, status), tuple(visited), node.site)
    return Rollout(cost + _return_cost(problem, loc, status), tuple(visited), None)


def tree_size(node: Node) -> int:
    if isinstance(node, FlyTo):
        return 1 + tree_size(node.if_good) + tree_size(node.if_bad)
    return 1


# ------------------------------------------------------------------ rendering
def format_policy(problem: LandingProblem, node: Node) -> str:
    """Readable text tree, one action per line."""
    lines: list[str] = []

    def describe(node: Node, loc: int) -> str:
        if isinstance(node, FlyTo):
            k = node.site
            return (f"fly to {problem.names[k]} and sense (p_good {problem.p_good[k]:.2f}, "
                    f"cost {problem.fly_cost[loc, k + 1] + problem.sense_cost[k]:.1f})")
        if isinstance(node, Land):
            i = node.site
            if loc == i + 1:
                return f"land at {problem.names[i]} (cost {problem.finish_cost[i]:.1f})"
            return (f"fly back to remembered {problem.names[i]}, quick-sense, land "
                    f"(cost {problem.fly_cost[loc, i + 1] + problem.quicksense_cost[i] + problem.finish_cost[i]:.1f})")
        return f"return to base (cost {problem.return2base_cost[loc - 1]:.1f})" if loc else "return to base"

    def walk(node: Node, loc: int, prefix: str, label: str, last: bool, root: bool) -> None:
        branch = "" if root else ("└─ " if last else "├─ ")
        lines.append(f"{prefix}{branch}{label}{describe(node, loc)}")
        if isinstance(node, FlyTo):
            child_prefix = prefix + ("" if root else ("   " if last else "│  "))
            walk(node.if_good, node.site + 1, child_prefix, "good: ", False, False)
            walk(node.if_bad, node.site + 1, child_prefix, "bad:  ", True, False)

    walk(node, 0, "", "", True, True)
    return "\n".join(lines)


def plot_policy(problem: LandingProblem, node: Node, path_png, site_xy=None, base_xy=None, goal_xy=None) -> None:
    """Draw the tree over the site map.

    Flights are arrows numbered by step (solid after a good outcome, dashed after a bad
    one), green arrows fly back to a remembered site, triangles mark landings.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = problem.n_sites
    xy = site_xy if site_xy is not None else problem.site_xy
    base = base_xy if base_xy is not None else problem.base_xy
    goal = goal_xy if goal_xy is not None else problem.goal_xy
    if xy is None:
        angles = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
        xy = np.c_[np.cos(angles), np.sin(angles)]
        base = np.array([0.0, 0.0]) if base is None else base
    xy = np.asarray(xy, dtype=float)
    base = np.asarray(base if base is not None else xy.mean(axis=0) - 1.5 * xy.std(axis=0).max(), dtype=float)
    # A base far from the site cluster (the paper's setting) is drawn at the cluster's edge,
    # in its true direction, so the sites stay readable.
    cluster = np.vstack([xy] + ([np.asarray(goal, dtype=float)] if goal is not None else []))
    centre = cluster.mean(axis=0)
    extent = max(float(np.abs(cluster - centre).max()), 1e-9)
    base_far = float(np.linalg.norm(base - centre)) > 3.0 * extent
    base_drawn = centre + 1.6 * extent * (base - centre) / np.linalg.norm(base - centre) if base_far else base
    points = np.vstack([base_drawn, xy])

    fig, ax = plt.subplots(figsize=(7, 6))
    scatter = ax.scatter(xy[:, 0], xy[:, 1], c=problem.p_good, cmap="RdYlGn", vmin=0, vmax=1, s=120,
                         edgecolors="k", zorder=3)
    fig.colorbar(scatter, ax=ax, label="p_good")
    for i, name in enumerate(problem.names):
        ax.annotate(name, xy[i], textcoords="offset points", xytext=(6, 6), fontsize=8)
    base_label = f"base ({np.linalg.norm(base - centre):.0f} away, not to scale)" if base_far else "base"
    ax.scatter(*base_drawn, marker="s", c="tab:blue", s=120, zorder=3, label=base_label)
    if goal is not None:
        ax.scatter(*np.asarray(goal), marker="*", c="gold", edgecolors="k", s=250, zorder=3, label="goal")

    def draw(node: Node, loc: int, depth: int, on_good_branch: bool) -> None:
        if isinstance(node, FlyTo):
            target = node.site + 1
        elif isinstance(node, Land) and node.site + 1 != loc:
            target = node.site + 1
        else:
            if isinstance(node, Land):
                ax.scatter(*points[loc], marker="v", c="tab:green", s=60, zorder=4)
            return
        style = "-" if on_good_branch else "--"
        ax.annotate("", points[target], points[loc],
                    arrowprops=dict(arrowstyle="->", ls=style, color="tab:green" if isinstance(node, Land) else "tab:gray",
                                    lw=max(0.6, 2.0 - 0.2 * depth), alpha=0.8), zorder=2)
        middle = 0.5 * (points[target] + points[loc])
        ax.annotate(str(depth + 1), middle, fontsize=7, color="tab:gray" if on_good_branch else "tab:red")
        if isinstance(node, FlyTo):
            draw(node.if_good, target, depth + 1, True)
            draw(node.if_bad, target, depth + 1, False)
        else:
            ax.scatter(*points[target], marker="v", c="tab:green", s=60, zorder=4)

    draw(node, 0, 0, True)
    ax.set_title(f"policy over {n} sites (expected cost {expected_cost(problem, node):.1f})")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    Path(path_png).parent.mkdir(parents=True, exist_ok=True)  # as `landsite run --out` does
    fig.savefig(path_png, dpi=120)
    plt.close(fig)
