"""The seed paper's experiments, measured: Fig. 7 (planning time), Fig. 8 (costs), Fig. 9 (memory).

Every instance comes from `random_problem(n, seed)` (the paper's generator,
section V.A) with seeds fixed by `BenchConfig.seed`, so two runs plan the same
problems. Times are wall-clock `Plan.planning_time_s` (setup, search, policy
extraction into Python objects) after the numba kernels are loaded, with
Python's garbage collector paused over each row as `timeit` does.
"""
from __future__ import annotations

import gc
import os
import platform
import time
from dataclasses import asdict, dataclass
from typing import Callable

import numpy as np

from planner.assumptive import assumptive_policy
from planner.exact import MAX_EXACT_SITES, belief_dp, land_when_good_dp, one_slot_dp
from planner.policy import expected_cost, format_policy, rollout
from planner.ppcp import solve_ppcp, warm_up
from planner.problem import LandingProblem, random_problem

# Fig. 7 of the seed paper: (sites, memory slots) -> (mean ms, standard deviation ms).
PAPER_FIG7_MS = {
    (5, 0): (0.6, 0.3), (10, 0): (32.0, 36.0), (15, 0): (560.0, 1000.0),
    (5, 1): (1.7, 0.9), (10, 1): (205.0, 290.0), (15, 1): (15000.0, 11000.0),
}
# Fig. 8: 2500 runs with 10 sites.
PAPER_FIG8 = {"ppcp_expected": 1839.05, "ppcp_actual": 1839.16, "assumptive_actual": 1947.25}
# The paper's Fig. 9 instance is not given; `memory_example` is ours. Its figures, for reference:
PAPER_FIG9 = {"memoryless": 279.0, "one_slot": 278.5}


@dataclass(frozen=True)
class BenchConfig:
    samples: int = 100  # instances per Fig. 7 row
    sizes: tuple[int, ...] = (5, 10, 15)
    slots: tuple[int, ...] = (0, 1)
    extended_sizes: tuple[int, ...] = (20, 25, 30, 40, 50)  # memoryless, past the paper's table
    extended_one_slot_sizes: tuple[int, ...] = (20,)
    fig8_scenarios: int = 50
    fig8_truths: int = 50
    fig8_sites: int = 10
    exact_samples: int = 10  # instances per size for the exact-DP timings
    seed: int = 0

    @classmethod
    def quick(cls) -> "BenchConfig":
        """A smoke run of every table in a few seconds."""
        return cls(samples=5, extended_sizes=(20,), extended_one_slot_sizes=(), fig8_scenarios=4, fig8_truths=10,
                   exact_samples=2)


def belief_space_size(n: int) -> int:
    """(3n + 2) x 3^n: locations B, O_i, S_i, L_i, G times unknown/bad/good per site."""
    return (3 * n + 2) * 3 ** n


def instance_seed(config: BenchConfig, n: int, i: int) -> int:
    return 1_000_000 * config.seed + 1000 * n + i


def fig7(config: BenchConfig, progress: Callable[[str], None] = lambda _: None) -> list[dict]:
    """Planning time until convergence per (sites, memory slots), with the paper's figures beside."""
    rows = []
    jobs = ([(n, k) for n in config.sizes for k in config.slots] + [(n, 0) for n in config.extended_sizes]
            + [(n, 1) for n in config.extended_one_slot_sizes])
    for n, k in jobs:
        times, cpu_times, searches, touched = [], [], [], []
        problems = [random_problem(n, instance_seed(config, n, i)) for i in range(config.samples)]
        solve_ppcp(problems[0], memory_slots=k)  # warm: memory tables of this size, caches
        gc.collect()
        gc.disable()  # as timeit does: a collection is not planning (trees are acyclic, refcounting frees them)
        try:
            plans = [solve_ppcp(problem, memory_slots=k) for problem in problems]
        finally:
            gc.enable()
        for plan in plans:
            if not plan.converged:
                raise RuntimeError(f"PPCP did not converge on {n} sites")
            times.append(1000.0 * plan.planning_time_s)
            cpu_times.append(1000.0 * plan.extra["planning_cpu_time_s"])
            searches.append(plan.stats["searches"])
            touched.append(plan.stats["states_touched"])
        times_ms = np.array(times)
        paper = PAPER_FIG7_MS.get((n, k))
        row = {
            "sites": n, "memory_slots": k, "samples": config.samples,
            "mean_ms": float(times_ms.mean()), "std_ms": float(times_ms.std()),
            "median_ms": float(np.median(times_ms)), "max_ms": float(times_ms.max()),
            "cpu_mean_ms": float(np.mean(cpu_times)),
            "paper_mean_ms": paper[0] if paper else None, "paper_std_ms": paper[1] if paper else None,
            "speedup_vs_paper": paper[0] / float(times_ms.mean()) if paper else None,
            "cpu_speedup_vs_paper": paper[0] / float(np.mean(cpu_times)) if paper else None,
            "searches_mean": float(np.mean(searches)), "searches_max": int(np.max(searches)),
            "states_touched_mean": float(np.mean(touched)),
            "belief_space": belief_space_size(n),
        }
        rows.append(row)
        progress(f"fig7: {n} sites, {k} slots: {row['mean_ms']:.3f} ms mean")
    return rows


def exact_timings(config: BenchConfig, progress: Callable[[str], None] = lambda _: None) -> list[dict]:
    """What the oracles cost on the same instances, and whether PPCP's value agrees with them."""
    rows = []
    plans = (
        ("belief_dp (full memory)", belief_dp, [n for n in (5, 10, 12) if n <= MAX_EXACT_SITES]),
        ("land_when_good_dp", land_when_good_dp, [5, 10, 15]),
        ("one_slot_dp", one_slot_dp, [5, 10]),
    )
    for name, dp, sizes in plans:
        for n in sizes:
            times, agree = [], 0
            samples = config.exact_samples if n < 12 else min(config.exact_samples, 3)
            for i in range(samples):
                pr = random_problem(n, instance_seed(config, n, i))
                start = time.perf_counter()
                out = dp(pr)
                times.append(1000.0 * (time.perf_counter() - start))
                value = out[0] if isinstance(out, tuple) else out
                ppcp = solve_ppcp(pr, memory_slots=1 if name == "one_slot_dp" else 0).expected_cost
                agree += abs(ppcp - value) <= 1e-7 * value
            rows.append({"dp": name, "sites": n, "samples": samples, "mean_ms": float(np.mean(times)),
                         "ppcp_equal": agree})
            progress(f"exact: {name} {n} sites: {np.mean(times):.2f} ms")
    return rows


def fig8(config: BenchConfig, progress: Callable[[str], None] = lambda _: None) -> dict:
    """PPCP expected and actual cost vs the assumptive planner and the exact optimum."""
    n = config.fig8_sites
    rng = np.random.default_rng(10_000 + config.seed)
    expected, actual, assumptive_actual, assumptive_expected, optimum = [], [], [], [], []
    for i in range(config.fig8_scenarios):
        pr = random_problem(n, 500_000 + 1000 * config.seed + i)
        plan = solve_ppcp(pr)
        baseline = assumptive_policy(pr)
        expected.append(plan.expected_cost)
        assumptive_expected.append(expected_cost(pr, baseline))
        optimum.append(belief_dp(pr)[0] if n <= MAX_EXACT_SITES else np.nan)
        for _ in range(config.fig8_truths):
            truth = rng.random(n) < pr.p_good
            actual.append(rollout(pr, plan.policy, truth).cost)
            assumptive_actual.append(rollout(pr, baseline, truth).cost)
        if (i + 1) % 10 == 0:
            progress(f"fig8: {i + 1}/{config.fig8_scenarios} scenarios")
    out = {
        "sites": n, "scenarios": config.fig8_scenarios, "truths_per_scenario": config.fig8_truths,
        "runs": len(actual),
        "ppcp_expected": float(np.mean(expected)),
        "ppcp_actual": float(np.mean(actual)),
        "ppcp_actual_std_error": float(np.std(actual) / np.sqrt(len(actual))),
        "assumptive_actual": float(np.mean(assumptive_actual)),
        "assumptive_expected": float(np.mean(assumptive_expected)),
        "exact_optimum": float(np.mean(optimum)),
        "scenarios_ppcp_optimal": int(np.sum(np.isclose(expected, optimum, rtol=1e-9))),
        "paper": PAPER_FIG8,
    }
    out["assumptive_gap_actual"] = (out["assumptive_actual"] - out["ppcp_actual"]) / out["ppcp_actual"]
    out["assumptive_gap_expected"] = (out["assumptive_expected"] - out["ppcp_expected"]) / out["ppcp_expected"]
    out["ppcp_gap_to_optimum"] = (out["ppcp_expected"] - out["exact_optimum"]) / out["exact_optimum"]
    out["paper_assumptive_gap"] = (PAPER_FIG8["assumptive_actual"] - PAPER_FIG8["ppcp_actual"]) / PAPER_FIG8["ppcp_actual"]
    return out


def memory_example() -> LandingProblem:
    """Fig. 9 in spirit: one memory slot lowers the expected cost.

    "ridge" is on the way and usually good but expensive to land on; "field" is
    cheap to land on but a coin flip, and far from the base. With one slot:
    sense ridge, remember it, try field, and come back to ridge if field is bad.
    Memoryless, ridge good means landing there at once.
    """
    fly = np.array([[0, 20, 60, 90], [20, 0, 10, 80], [60, 10, 0, 80], [90, 80, 80, 0]], float)
    return LandingProblem.from_matrix(
        names=["ridge", "field", "far"], p_good=[0.8, 0.5, 0.9], sense_cost=[20, 20, 20],
        land_cost=[100, 10, 60], land2goal_cost=[0, 0, 0], return2base_cost=[300, 300, 300], fly_cost=fly)


def fig9() -> dict:
    pr = memory_example()
    out = {"paper": PAPER_FIG9, "exact_optimum": belief_dp(pr)[0]}
    for k, key in ((0, "memoryless"), (1, "one_slot")):
        plan = solve_ppcp(pr, memory_slots=k)
        out[key] = {"expected_cost": plan.expected_cost, "policy_text": format_policy(pr, plan.policy),
                    "policy": plan.to_dict()["policy"]}
    return out


def run_all(config: BenchConfig, progress: Callable[[str], None] = lambda _: None) -> dict:
    warm_up()
    for dp in (belief_dp, land_when_good_dp, one_slot_dp):
        dp(random_problem(4, 0))
    table = fig7(config, progress)
    paper_rows = [r for r in table if r["paper_mean_ms"] is not None]
    return {
        "config": asdict(config),
        "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine(),
                    "cpus": os.cpu_count(), "load_average_1min": os.getloadavg()[0]},
        "fig7": table,
        "fig7_all_rows_faster_than_paper": all(r["mean_ms"] < r["paper_mean_ms"] for r in paper_rows),
        "fig7_min_speedup": min(r["speedup_vs_paper"] for r in paper_rows) if paper_rows else None,
        "fig7_min_cpu_speedup": min(r["cpu_speedup_vs_paper"] for r in paper_rows) if paper_rows else None,
        "exact_timings": exact_timings(config, progress),
        "fig8": fig8(config, progress),
        "fig9": fig9(),
    }


def format_report(result: dict) -> str:
    lines = []
    cfg = result["config"]
    lines.append(f"Fig. 7: planning time until convergence, seed paper's generator, {cfg['samples']} instances per row")
    lines.append(f"(machine: {result['machine']['cpus']} cpus, load average {result['machine']['load_average_1min']:.1f} "
                 f"at the start; on a loaded machine preemption inflates wall-clock means, the CPU-time mean "
                 f"counts this thread's time only)")
    lines.append(f"{'sites':>5} {'slots':>5} | {'mean ms':>9} {'std ms':>9} {'median':>8} {'max ms':>8} "
                 f"{'cpu mean':>9} | {'paper mean':>10} {'paper std':>9} | {'speedup':>8} {'cpu':>8} | "
                 f"{'searches':>9} {'states touched':>14} {'belief space':>12}")
    for r in result["fig7"]:
        paper = (f"{r['paper_mean_ms']:>10.1f} {r['paper_std_ms']:>9.1f} | {r['speedup_vs_paper']:>7.1f}x "
                 f"{r['cpu_speedup_vs_paper']:>7.1f}x"
                 if r["paper_mean_ms"] is not None else f"{'-':>10} {'-':>9} | {'-':>8} {'-':>8}")
        lines.append(f"{r['sites']:>5} {r['memory_slots']:>5} | {r['mean_ms']:>9.3f} {r['std_ms']:>9.3f} "
                     f"{r['median_ms']:>8.3f} {r['max_ms']:>8.2f} {r['cpu_mean_ms']:>9.3f} | {paper} | "
                     f"{r['searches_mean']:>9.1f} {r['states_touched_mean']:>14.0f} {r['belief_space']:>12.2e}")
    verdict = "yes" if result["fig7_all_rows_faster_than_paper"] else "NO"
    lines.append(f"every row faster than the paper (wall-clock mean): {verdict}; smallest speedup "
                 f"{result['fig7_min_speedup']:.1f}x wall-clock, {result['fig7_min_cpu_speedup']:.1f}x CPU time")
    lines.append("")
    lines.append("Exact dynamic programs on the same instances (and how often PPCP's value equals theirs)")
    lines.append(f"{'dp':>24} {'sites':>5} {'mean ms':>10} {'PPCP equal':>11}")
    for r in result["exact_timings"]:
        lines.append(f"{r['dp']:>24} {r['sites']:>5} {r['mean_ms']:>10.2f} {r['ppcp_equal']:>6}/{r['samples']}")
    f8 = result["fig8"]
    lines.append("")
    lines.append(f"Fig. 8: {f8['scenarios']} scenarios x {f8['truths_per_scenario']} ground truths, {f8['sites']} sites "
                 f"({f8['runs']} runs)")
    lines.append(f"{'':>22} {'measured':>10} {'paper':>10}")
    lines.append(f"{'PPCP expected':>22} {f8['ppcp_expected']:>10.2f} {f8['paper']['ppcp_expected']:>10.2f}")
    lines.append(f"{'PPCP actual':>22} {f8['ppcp_actual']:>10.2f} {f8['paper']['ppcp_actual']:>10.2f}"
                 f"   (+- {f8['ppcp_actual_std_error']:.1f} std. error)")
    lines.append(f"{'assumptive actual':>22} {f8['assumptive_actual']:>10.2f} {f8['paper']['assumptive_actual']:>10.2f}")
    lines.append(f"{'assumptive expected':>22} {f8['assumptive_expected']:>10.2f} {'-':>10}")
    lines.append(f"{'exact optimum':>22} {f8['exact_optimum']:>10.2f} {'-':>10}")
    lines.append(f"assumptive above PPCP: {100 * f8['assumptive_gap_actual']:.2f}% actual, "
                 f"{100 * f8['assumptive_gap_expected']:.2f}% expected (paper: {100 * f8['paper_assumptive_gap']:.2f}%); "
                 f"PPCP above the exact optimum: {100 * f8['ppcp_gap_to_optimum']:.4f}% "
                 f"(PPCP optimal in {f8['scenarios_ppcp_optimal']} of {f8['scenarios']} scenarios)")
    f9 = result["fig9"]
    lines.append("")
    lines.append(f"Fig. 9 (our instance): memoryless {f9['memoryless']['expected_cost']:.2f}, one slot "
                 f"{f9['one_slot']['expected_cost']:.2f}, exact {f9['exact_optimum']:.2f} "
                 f"(the paper's instance: {f9['paper']['memoryless']} vs {f9['paper']['one_slot']})")
    for key in ("memoryless", "one_slot"):
        lines.append(f"  {key}:")
        lines.extend("    " + line for line in f9[key]["policy_text"].splitlines())
    return "\n".join(lines)
