"""`landsite bench sites`: proposing 15 sites on a 500 x 500 m survey at 1 m cells (target under 2 s).

A seeded surface model (hills, 120 buildings, 400 trees) is written as .npy,
then reading it as a survey (ground and built cells, `survey_from_file`) and
proposing the sites on it are timed; the median of `repeat` runs.
"""
from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

TARGET_S = 2.0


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


def bench_proposal(repeat: int, count: int, seed: int) -> tuple[dict, tuple[float, float, float]]:
    """The figures (`landsite bench sites --json`), and the medians of reading the survey, proposing `count`
    sites and both (s, unrounded)."""
    import numpy as np

    from sim.sites.proposal import ProposalConfig, load_model, propose_sites
    from sim.sites.survey import survey_from_file
    from sim.world.scenario import WorldConfig

    world = WorldConfig(size_m=(500.0, 500.0))
    model = load_model()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "dsm.npy"
        np.save(path, surface_model(seed))
        survey_from_file(path, world, 2.0, 0.1)  # warm: imports and page cache, not measured
        reads, proposals, found = [], [], 0
        for _ in range(repeat):
            t0 = time.perf_counter()
            survey = survey_from_file(path, world, 2.0, 0.1)
            t1 = time.perf_counter()
            sites = propose_sites(survey, (-230.0, -230.0), (60.0, 40.0), count, ProposalConfig(), model)
            t2 = time.perf_counter()
            reads.append(t1 - t0)
            proposals.append(t2 - t1)
            found = len(sites)
    read_s, propose_s = float(np.median(reads)), float(np.median(proposals))
    total = float(np.median(np.add(reads, proposals)))
    result = {"grid": list(survey.heights_m.shape), "cell_m": survey.cell_m, "sites": found,
              "read_prior_s": round(read_s, 4), "propose_s": round(propose_s, 4), "total_s": round(total, 4),
              "target_s": TARGET_S, "target_met": total < TARGET_S and found == count,
              "load_average_1min": round(os.getloadavg()[0], 2), "cpus": os.cpu_count()}
    return result, (read_s, propose_s, total)
