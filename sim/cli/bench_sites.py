"""`landsite bench sites`: proposing 15 sites on a 500 x 500 m prior at 1 m cells (target under 2 s)."""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

from sim.cli.argtypes import non_negative_int, positive_int

TARGET_S = 2.0


def register(bench_subparsers) -> None:
    parser = bench_subparsers.add_parser(
        "sites", help="site proposal time: 15 sites on a 500 x 500 m surface model at 1 m cells",
        description="Write a seeded 500 x 500 m surface model at 1 m cells (hills, 120 buildings, 400 trees) "
                    "as .npy, then time reading it as the prior map (ground and built cells) and proposing 15 "
                    "sites on it; median of --repeat runs. Exit 1 if the total takes 2 s or more.")
    parser.add_argument("--repeat", type=positive_int, default=3, help="timed runs (median reported)")
    parser.add_argument("--count", type=positive_int, default=15, help="sites to propose (default 15)")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="surface-model seed (default 0)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(handler=run)


def surface_model(seed: int, size_m: float = 500.0, cell_m: float = 1.0):
    """Hills (smoothed noise, about 8 m of relief) with boxes for buildings and discs for trees, heights in m."""
    import numpy as np
    from scipy import ndimage

    rng = np.random.default_rng([seed, 0xB5])
    n = int(round(size_m / cell_m))
    z = ndimage.gaussian_filter(rng.normal(size=(n, n)), 25.0 / cell_m, mode="wrap")
    z = (z - z.min()) / np.ptp(z) * 8.0
    y, x = np.mgrid[0:n, 0:n] * cell_m
    for _ in range(120):
        cx, cy, w, h = rng.uniform(0, size_m), rng.uniform(0, size_m), rng.uniform(8, 30), rng.uniform(8, 30)
        m = (np.abs(x - cx) < w / 2) & (np.abs(y - cy) < h / 2)
        z[m] = z[m].min() + rng.uniform(4, 25)
    for _ in range(400):
        cx, cy = rng.uniform(0, size_m, 2)
        r = rng.uniform(1.5, 4.0)  # a crown, as a survey sees a tree
        i0, i1 = int(max(0, (cy - r) / cell_m)), int(min(n, (cy + r) / cell_m + 1))
        j0, j1 = int(max(0, (cx - r) / cell_m)), int(min(n, (cx + r) / cell_m + 1))
        sub = (x[i0:i1, j0:j1] - cx) ** 2 + (y[i0:i1, j0:j1] - cy) ** 2 < r * r
        z[i0:i1, j0:j1][sub] += rng.uniform(5, 15)
    return z


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from sim.sites.survey import survey_from_file
    from sim.world.scenario import WorldConfig
    from sim.sites.proposal import ProposalConfig, load_model, propose_sites

    world = WorldConfig(size_m=(500.0, 500.0))
    model = load_model()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "dsm.npy"
        np.save(path, surface_model(args.seed))
        survey_from_file(path, world, 2.0, 0.1)  # warm: imports and page cache, not measured
        reads, proposals, found = [], [], 0
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            survey = survey_from_file(path, world, 2.0, 0.1)
            t1 = time.perf_counter()
            sites = propose_sites(survey, (-230.0, -230.0), (60.0, 40.0), args.count, ProposalConfig(), model)
            t2 = time.perf_counter()
            reads.append(t1 - t0)
            proposals.append(t2 - t1)
            found = len(sites)
    read_s, propose_s = float(np.median(reads)), float(np.median(proposals))
    total = float(np.median(np.add(reads, proposals)))
    result = {"grid": list(survey.heights_m.shape), "cell_m": survey.cell_m, "sites": found,
              "read_prior_s": round(read_s, 4), "propose_s": round(propose_s, 4), "total_s": round(total, 4),
              "target_s": TARGET_S, "target_met": total < TARGET_S and found == args.count,
              "load_average_1min": round(os.getloadavg()[0], 2), "cpus": os.cpu_count()}
    if args.json:
        print(json.dumps(result))
    else:
        print(f"prior map {result['grid'][1]} x {result['grid'][0]} cells of {survey.cell_m:g} m, {found} sites "
              f"(median of {args.repeat}; load average {result['load_average_1min']} on {result['cpus']} cpus)")
        print(f"  read the surface model (ground, built cells) {read_s:.3f} s")
        print(f"  propose {args.count} sites (analysis, p_good, spacing) {propose_s:.3f} s")
        print(f"  total {total:.3f} s (target < {TARGET_S:g} s): {'met' if result['target_met'] else 'MISSED'}")
    if found < args.count:
        print(f"landsite: only {found} of {args.count} sites fit", file=sys.stderr)
    return 0 if result["target_met"] else 1
