"""The landing-site selection problem of the seed paper, validated.

A problem holds priors and costs only, never the ground truth. Costs are in one
arbitrary unit per problem (the paper uses metres of flight). Index 0 of
`fly_cost` is the base, index i + 1 is site i.
"""
from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

# The most all costs of a problem may add up to: far beyond any real mission (1e15 m is 7000 times the
# distance to the sun), far below where the planner's sums overflow or lose every digit of a small cost.
MAX_TOTAL_COST = 1e15


class ProblemError(ValueError):
    """Malformed landing problem; the message names the file and the key."""

    input_error = True


_MATRIX_TOP_KEYS = {"sites", "fly_cost"}
_MATRIX_SITE_REQUIRED = ("name", "p_good", "sense_cost", "land_cost", "land2goal_cost")
_MATRIX_SITE_OPTIONAL = ("quicksense_cost", "return2base_cost", "xy")
_GEOM_TOP_REQUIRED = ("base", "goal", "land2goal_factor", "sites")
_GEOM_SITE_REQUIRED = ("name", "xy", "p_good", "sense_cost", "land_cost")
_GEOM_SITE_OPTIONAL = ("land2goal_cost", "quicksense_cost", "return2base_cost")
_OPTIONAL_TOP_KEYS = {"name", "description"}


@dataclass(frozen=True, eq=False)
class LandingProblem:
    """Priors and costs of one landing-site selection problem (n sites).

    `fly_cost[a, b]` is the cost of flying from a to b, a/b = 0 for the base
    and i + 1 for site i. Geometry (`site_xy`, `base_xy`, `goal_xy`, metres) is
    optional and only used for drawing.
    """

    names: tuple[str, ...]
    p_good: np.ndarray
    sense_cost: np.ndarray
    land_cost: np.ndarray
    land2goal_cost: np.ndarray
    quicksense_cost: np.ndarray
    return2base_cost: np.ndarray
    fly_cost: np.ndarray
    site_xy: np.ndarray | None = None
    base_xy: np.ndarray | None = None
    goal_xy: np.ndarray | None = None

    @property
    def n_sites(self) -> int:
        return len(self.names)

    @property
    def finish_cost(self) -> np.ndarray:
        """land + land2goal per site: the cost of ending the mission at a good site."""
        return self.land_cost + self.land2goal_cost

    @property
    def clear_preferences(self) -> bool:
        """True when the good outcome of sensing is never worse than the bad one.

        Return-to-base is allowed only once every site is bad, so a bad outcome
        gains that option. A vehicle that found site i good can still do
        whatever the bad outcome would, except that where it would return from
        site j it lands at i instead (fly back, quick-sense, land). That is no
        worse when every return cost covers it: return2base[j] >=
        fly[j -> i] + quicksense[i] + land[i] + land2goal[i] for all i, j
        (no flight or quick-sense when i = j).
        """
        return not self.clear_preference_violations()

    def clear_preference_violations(self) -> list[tuple[int, int]]:
        """(j, i) pairs where returning from site j is cheaper than landing at i instead."""
        n = self.n_sites
        land_instead = self.fly_cost[1:, 1:] + self.quicksense_cost[None, :] + self.finish_cost[None, :]
        land_instead[np.arange(n), np.arange(n)] = self.finish_cost
        j, i = np.nonzero(self.return2base_cost[:, None] < land_instead - 1e-9)
        return list(zip(j.tolist(), i.tolist()))

    # ------------------------------------------------------------ constructors
    @classmethod
    def from_matrix(
        cls,
        *,
        p_good,
        sense_cost,
        land_cost,
        land2goal_cost,
        fly_cost,
        quicksense_cost=None,
        return2base_cost=None,
        names=None,
        site_xy=None,
        base_xy=None,
        goal_xy=None,
        source: str = "<problem>",
    ) -> "LandingProblem":
        """Build a validated problem from arrays (defaults as CONTRACTS.md section 1)."""
        p = _vector(p_good, "p_good", source)
        n = p.size
        if n < 1:
            raise ProblemError(f"{source}: sites: at least one site is required")
        if np.any(p < 0.0) or np.any(p > 1.0):
            i = int(np.flatnonzero((p < 0.0) | (p > 1.0))[0])
            raise ProblemError(f"{source}: sites[{i}].p_good: must be in [0, 1], got {p[i]}")
        fly = np.asarray(fly_cost, dtype=float)
        if fly.shape != (n + 1, n + 1):
            raise ProblemError(
                f"{source}: fly_cost: must be {n + 1} x {n + 1} (base + {n} sites), got shape {fly.shape}"
            )
        _check_costs(fly, "fly_cost", source)
        costs = {}
        for key, value in (("sense_cost", sense_cost), ("land_cost", land_cost), ("land2goal_cost", land2goal_cost)):
            costs[key] = _cost_vector(value, key, n, source)
        qs = np.zeros(n) if quicksense_cost is None else _cost_vector(quicksense_cost, "quicksense_cost", n, source)
        r2b = fly[1:, 0].copy() if return2base_cost is None else _cost_vector(return2base_cost, "return2base_cost", n, source)
        bad_qs = np.flatnonzero(qs > costs["sense_cost"])
        if bad_qs.size:
            i = int(bad_qs[0])
            raise ProblemError(
                f"{source}: sites[{i}].quicksense_cost: must not exceed sense_cost ({qs[i]} > {costs['sense_cost'][i]})"
            )
        _check_total(fly, {**costs, "quicksense_cost": qs, "return2base_cost": r2b}, source)
        names = tuple(f"site{i + 1}" for i in range(n)) if names is None else tuple(str(s) for s in names)
        if len(names) != n:
            raise ProblemError(f"{source}: sites: {len(names)} names for {n} sites")
        seen: dict[str, int] = {}
        for i, name in enumerate(names):
            if name in seen:
                raise ProblemError(f"{source}: sites[{i}].name: duplicate name {name!r} (also sites[{seen[name]}])")
            seen[name] = i
        xy = None if site_xy is None else np.asarray(site_xy, dtype=float).reshape(n, 2)
        for arr in (p, fly, qs, r2b, *costs.values()):
            arr.setflags(write=False)
        return cls(
            names=names,
            p_good=p,
            sense_cost=costs["sense_cost"],
            land_cost=costs["land_cost"],
            land2goal_cost=costs["land2goal_cost"],
            quicksense_cost=qs,
            return2base_cost=r2b,
            fly_cost=fly,
            site_xy=xy,
            base_xy=None if base_xy is None else np.asarray(base_xy, dtype=float).reshape(2),
            goal_xy=None if goal_xy is None else np.asarray(goal_xy, dtype=float).reshape(2),
        )

    @classmethod
    def from_dict(cls, obj: Any, source: str = "<problem>") -> "LandingProblem":
        """Parse either JSON form of CONTRACTS.md section 1 (matrix or geometric)."""
        if not isinstance(obj, dict):
            raise ProblemError(f"{source}: top level must be a JSON object")
        if "fly_cost" in obj:
            return cls._from_matrix_dict(obj, source)
        if "base" in obj or "goal" in obj:
            return cls._from_geometric_dict(obj, source)
        raise ProblemError(f"{source}: fly_cost: missing (or give base/goal/land2goal_factor for the geometric form)")

    @classmethod
    def load(cls, path: str | Path) -> "LandingProblem":
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise ProblemError(f"{path}: cannot read: {exc.strerror}") from exc
        except UnicodeDecodeError as exc:
            raise ProblemError(f"{path}: not UTF-8 text (byte {exc.start})") from None
        try:
            obj = json.loads(text, parse_constant=lambda c: float("nan"))
        except json.JSONDecodeError as exc:
            raise ProblemError(f"{path}: invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}") from exc
        return cls.from_dict(obj, source=str(path))

    @classmethod
    def _from_matrix_dict(cls, obj: dict, source: str) -> "LandingProblem":
        _check_keys(obj, _MATRIX_TOP_KEYS, _OPTIONAL_TOP_KEYS, "", source)
        sites = _site_list(obj["sites"], source)
        for i, site in enumerate(sites):
            _check_keys(site, set(_MATRIX_SITE_REQUIRED), set(_MATRIX_SITE_OPTIONAL), f"sites[{i}].", source)
        fly = _matrix(obj["fly_cost"], "fly_cost", source)
        n = len(sites)
        if fly.shape != (n + 1, n + 1):
            raise ProblemError(
                f"{source}: fly_cost: must be {n + 1} x {n + 1} (base + {n} sites), got {fly.shape[0]} x {fly.shape[1] if fly.ndim > 1 else 0}"
            )
        r2b = [_number(s.get("return2base_cost", fly[i + 1, 0]), f"sites[{i}].return2base_cost", source) for i, s in enumerate(sites)]
        has_xy = all("xy" in s for s in sites)
        return cls.from_matrix(
            names=[_name(s["name"], i, source) for i, s in enumerate(sites)],
            p_good=_column(sites, "p_good", source),
            sense_cost=_column(sites, "sense_cost", source),
            land_cost=_column(sites, "land_cost", source),
            land2goal_cost=_column(sites, "land2goal_cost", source),
            quicksense_cost=_column(sites, "quicksense_cost", source, default=0.0),
            return2base_cost=r2b,
            fly_cost=fly,
            site_xy=[_xy(s["xy"], f"sites[{i}].xy", source) for i, s in enumerate(sites)] if has_xy else None,
            source=source,
        )

    @classmethod
    def _from_geometric_dict(cls, obj: dict, source: str) -> "LandingProblem":
        _check_keys(obj, set(_GEOM_TOP_REQUIRED), _OPTIONAL_TOP_KEYS, "", source)
        for key in ("base", "goal"):
            if not isinstance(obj[key], dict):
                raise ProblemError(f"{source}: {key}: must be an object with key xy")
            _check_keys(obj[key], {"xy"}, set(), f"{key}.", source)
        base = _xy(obj["base"]["xy"], "base.xy", source)
        goal = _xy(obj["goal"]["xy"], "goal.xy", source)
        factor = _number(obj["land2goal_factor"], "land2goal_factor", source)
        if factor < 0:
            raise ProblemError(f"{source}: land2goal_factor: must be non-negative, got {factor}")
        sites = _site_list(obj["sites"], source)
        for i, site in enumerate(sites):
            _check_keys(site, set(_GEOM_SITE_REQUIRED), set(_GEOM_SITE_OPTIONAL), f"sites[{i}].", source)
        xy = np.array([_xy(s["xy"], f"sites[{i}].xy", source) for i, s in enumerate(sites)])
        points = np.vstack([base, xy])
        with np.errstate(over="ignore", invalid="ignore"):  # coordinates near the float maximum: said below
            fly = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=2)
            l2g = factor * np.linalg.norm(xy - goal, axis=1)
        far = [a for a in range(len(points)) if not np.isfinite(fly[a]).all()]
        if far or not np.isfinite(l2g).all():
            # The file holds no fly_cost to name: name the coordinates that cannot be measured apart.
            key = ("base.xy" if far[0] == 0 else f"sites[{far[0] - 1}].xy") if far else \
                f"sites[{int(np.flatnonzero(~np.isfinite(l2g))[0])}].xy"
            raise ProblemError(f"{source}: {key}: too far from the other points for a finite distance "
                               f"(or land2goal_factor x distance)")
        l2g_given = [s.get("land2goal_cost") for s in sites]
        r2b_given = [s.get("return2base_cost") for s in sites]
        return cls.from_matrix(
            names=[_name(s["name"], i, source) for i, s in enumerate(sites)],
            p_good=_column(sites, "p_good", source),
            sense_cost=_column(sites, "sense_cost", source),
            land_cost=_column(sites, "land_cost", source),
            land2goal_cost=[l2g[i] if v is None else _number(v, f"sites[{i}].land2goal_cost", source) for i, v in enumerate(l2g_given)],
            quicksense_cost=_column(sites, "quicksense_cost", source, default=0.0),
            return2base_cost=[fly[i + 1, 0] if v is None else _number(v, f"sites[{i}].return2base_cost", source) for i, v in enumerate(r2b_given)],
            fly_cost=fly,
            site_xy=xy,
            base_xy=base,
            goal_xy=goal,
            source=source,
        )

    def to_dict(self) -> dict:
        """The matrix form of CONTRACTS.md section 1 (round-trips through from_dict)."""
        sites = []
        for i, name in enumerate(self.names):
            site = {
                "name": name,
                "p_good": float(self.p_good[i]),
                "sense_cost": float(self.sense_cost[i]),
                "land_cost": float(self.land_cost[i]),
                "land2goal_cost": float(self.land2goal_cost[i]),
                "quicksense_cost": float(self.quicksense_cost[i]),
                "return2base_cost": float(self.return2base_cost[i]),
            }
            if self.site_xy is not None:
                site["xy"] = [float(v) for v in self.site_xy[i]]
            sites.append(site)
        return {"sites": sites, "fly_cost": self.fly_cost.tolist()}


def random_problem(n: int, seed: int, quicksense_cost: float = 0.0) -> LandingProblem:
    """The seed paper's generator (section V.A).

    Base at (0, 0); sites uniform on the 100 m x 100 m square centred at
    (1000, 1000), the goal at its centre; fly = Euclidean distance; sense
    U[10, 100]; land U[50, 150]; land2goal = 5 x distance to the goal; p_good
    U[0, 1]; quick-sense free; return = distance back to the base.
    """
    rng = np.random.default_rng(seed)
    goal = np.array([1000.0, 1000.0])
    xy = goal + rng.uniform(-50.0, 50.0, size=(n, 2))
    base = np.zeros(2)
    points = np.vstack([base, xy])
    fly = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=2)
    return LandingProblem.from_matrix(
        names=[f"site{i + 1}" for i in range(n)],
        p_good=rng.uniform(0.0, 1.0, size=n),
        sense_cost=rng.uniform(10.0, 100.0, size=n),
        land_cost=rng.uniform(50.0, 150.0, size=n),
        land2goal_cost=5.0 * np.linalg.norm(xy - goal, axis=1),
        quicksense_cost=np.full(n, quicksense_cost),
        return2base_cost=fly[1:, 0],
        fly_cost=fly,
        site_xy=xy,
        base_xy=base,
        goal_xy=goal,
        source=f"random_problem(n={n}, seed={seed})",
    )


# ------------------------------------------------------------------ helpers
def _key_text(key: str) -> str:
    # A plain word bare, anything else quoted: a key holding a line break must not break the one-line message.
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else json.dumps(key)


def _check_keys(obj: dict, required: set[str], optional: set[str], prefix: str, source: str) -> None:
    for key in obj:
        if key not in required and key not in optional:
            allowed = ", ".join(sorted(required | optional))
            raise ProblemError(f"{source}: {prefix}{_key_text(key)}: unknown key (allowed: {allowed})")
    for key in sorted(required):
        if key not in obj:
            raise ProblemError(f"{source}: {prefix}{key}: missing")


def _site_list(value: Any, source: str) -> list[dict]:
    if not isinstance(value, list) or not value:
        raise ProblemError(f"{source}: sites: must be a non-empty list of objects")
    for i, site in enumerate(value):
        if not isinstance(site, dict):
            raise ProblemError(f"{source}: sites[{i}]: must be an object")
    return value


def _name(value: Any, i: int, source: str) -> str:
    if not isinstance(value, str) or not value:
        raise ProblemError(f"{source}: sites[{i}].name: must be a non-empty string")
    return value


def _number(value: Any, key: str, source: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ProblemError(f"{source}: {key}: must be a number, got {value!r}")
    try:
        value = float(value)
    except OverflowError:  # JSON integers have no size limit in Python; floats have
        raise ProblemError(f"{source}: {key}: must be finite, got an integer of {len(str(abs(value)))} digits") \
            from None
    if not math.isfinite(value):
        raise ProblemError(f"{source}: {key}: must be finite, got {value}")
    return value


def _column(sites: list[dict], key: str, source: str, default: float | None = None) -> list[float]:
    return [_number(s.get(key, default), f"sites[{i}].{key}", source) for i, s in enumerate(sites)]


def _xy(value: Any, key: str, source: str) -> list[float]:
    if not isinstance(value, list) or len(value) != 2:
        raise ProblemError(f"{source}: {key}: must be a list [x, y]")
    return [_number(v, f"{key}[{j}]", source) for j, v in enumerate(value)]


def _matrix(value: Any, key: str, source: str) -> np.ndarray:
    if not isinstance(value, list) or not all(isinstance(row, list) for row in value):
        raise ProblemError(f"{source}: {key}: must be a list of rows")
    widths = {len(row) for row in value}
    if len(widths) > 1:
        raise ProblemError(f"{source}: {key}: rows have different lengths {sorted(widths)}")
    return np.array(
        [[_number(v, f"{key}[{a}][{b}]", source) for b, v in enumerate(row)] for a, row in enumerate(value)],
        dtype=float,
    ).reshape(len(value), widths.pop() if widths else 0)


def _vector(value: Any, key: str, source: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (OverflowError, TypeError, ValueError) as exc:
        raise ProblemError(f"{source}: {key}: must be numbers, one per site ({exc})") from None
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        i = int(bad[0])
        raise ProblemError(f"{source}: sites[{i}].{key}: must be finite, got {arr[i]}")
    return arr


def _cost_vector(value: Any, key: str, n: int, source: str) -> np.ndarray:
    arr = _vector(value, key, source)
    if arr.size != n:
        raise ProblemError(f"{source}: {key}: {arr.size} values for {n} sites")
    neg = np.flatnonzero(arr < 0.0)
    if neg.size:
        i = int(neg[0])
        raise ProblemError(f"{source}: sites[{i}].{key}: must be non-negative, got {arr[i]}")
    return arr


def _check_total(fly: np.ndarray, per_site: dict[str, np.ndarray], source: str) -> None:
    """Every cost finite is not enough: the planner adds them up (a policy's expected cost is a sum over its
    legs), and costs near the float maximum overflow to inf there, and the search then never converges. So the
    sum of every cost in the problem is at most MAX_TOTAL_COST; the message names the largest entry."""
    with np.errstate(over="ignore"):
        total = float(fly.sum() + sum(float(v.sum()) for v in per_site.values()))
    if total <= MAX_TOTAL_COST:
        return
    a, b = (int(v) for v in np.unravel_index(int(np.argmax(fly)), fly.shape))
    key, value = f"fly_cost[{a}][{b}]", float(fly[a, b])
    for name, v in per_site.items():
        if v.size and float(v.max()) > value:
            i = int(np.argmax(v))
            key, value = f"sites[{i}].{name}", float(v[i])
    raise ProblemError(f"{source}: {key}: {value:.6g} is too large: all costs of a problem must add up to at most "
                       f"{MAX_TOTAL_COST:g} (the planner sums them); give them in a larger unit")


def _check_costs(matrix: np.ndarray, key: str, source: str) -> None:
    bad = np.argwhere(~np.isfinite(matrix) | (matrix < 0.0))
    if bad.size:
        a, b = (int(v) for v in bad[0])
        raise ProblemError(f"{source}: {key}[{a}][{b}]: must be a finite non-negative number, got {matrix[a, b]}")
