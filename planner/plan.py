"""The planner's answer: a policy tree with its cost estimate and search statistics."""
from __future__ import annotations

from dataclasses import dataclass, field

from planner.policy import Node, policy_to_dict


@dataclass
class Plan:
    """CONTRACTS.md section 2; `to_dict()` is the JSON object `landsite plan --json` prints.

    `expected_cost` is the planner's own estimate: PPCP's v(start) when
    converged, otherwise the exact expected cost of the returned tree.
    `evaluated_cost` is always the exact expected cost of `policy` over the
    priors (see `planner.policy.expected_cost`).
    """

    algorithm: str
    memory_slots: int
    expected_cost: float
    converged: bool
    planning_time_s: float
    stats: dict
    policy: Node
    clear_preferences: bool
    evaluated_cost: float | None = None
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        out = {
            "algorithm": self.algorithm,
            "memory_slots": self.memory_slots,
            "expected_cost": round(float(self.expected_cost), 9),
            "converged": bool(self.converged),
            "planning_time_s": round(float(self.planning_time_s), 6),
            "stats": self.stats,
            "policy": policy_to_dict(self.policy),
            "clear_preferences": bool(self.clear_preferences),
        }
        if self.evaluated_cost is not None:
            out["evaluated_cost"] = round(float(self.evaluated_cost), 9)
        out.update(self.extra)
        return out
