"""`landsite bench perception`: the generated perception suite, measured and scored.

The suite itself (site generator, sweeps, labels, the physical touchdown
check and the scoring) is `sim/experiments/perception_suite.py`; this module
parses the command line and prints. Exit 1 when a seed misses a target: decided
sites under 98 % correct, any critical false landable, any unsafe touchdown,
0.2 s per site or more.
"""
from __future__ import annotations

import json
import re
import sys
from pathlib import Path

EXIT_OK, EXIT_FAILED = 0, 1
SEEDS_PATTERN = re.compile(r"^(\d+)(?:-(\d+))?$")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "perception", help="generated lidar/assessment suite: decided and indeterminate sites, real touchdowns",
        description="Generate COUNT real MuJoCo site worlds (flat, slopes 0-30 deg, crates and rocks "
                    "3-50 cm, parked quadrotor, ledges, rubble, partly occluded sites; range noise up to "
                    "3 cm, pose error), sweep the lidar over each, assess it and compare with the label "
                    "from the generating geometry, and land the vehicle for real wherever the assessor "
                    "says landable. Sites a shift of the footprint by the assessor's touchdown allowance "
                    "(its footprint margin) or a limit usage within 10 % of 1 decides are indeterminate "
                    "(either verdict accepted; the previous 2 cm band is printed beside it). Exit 1 if "
                    "fewer than 98 % of the "
                    "decided sites are correct, any site with an obstacle >= 15 cm or a slope >= 15 deg is "
                    "called landable, any touchdown is unsafe, or a site takes 0.2 s or more on average.")
    p.add_argument("--cases", type=int, default=220, help="number of generated sites per seed (default 220)")
    p.add_argument("--seed", type=int, default=None, help="suite seed (default 0)")
    p.add_argument("--seeds", metavar="A-B", help="run seeds A to B (inclusive), one table row per seed and "
                                                  "the total")
    p.add_argument("--plots", metavar="DIR", help="write one assessment PNG per site into DIR")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the tables")
    p.set_defaults(handler=bench)


def parse_seeds(text: str) -> list[int]:
    """`A-B` (or one seed `A`) -> [A, ..., B]; anything else is an input error."""
    from perception import PerceptionError

    m = SEEDS_PATTERN.match(text.strip())
    if not m or (m.group(2) is not None and int(m.group(2)) < int(m.group(1))):
        raise PerceptionError(f"--seeds: expected A-B with 0 <= A <= B (e.g. 5-9), got {text!r}")
    lo = int(m.group(1))
    return list(range(lo, int(m.group(2) or lo) + 1))


def bench(args) -> int:
    from perception import PerceptionError
    from sim.experiments.perception_suite import combine, run_seeds

    if args.cases < 1:
        raise PerceptionError(f"--cases: must be >= 1, got {args.cases}")
    if args.seeds is not None and args.seed is not None:
        raise PerceptionError("--seed and --seeds: give one of them")
    if args.seed is not None and args.seed < 0:
        raise PerceptionError(f"--seed: must be >= 0, got {args.seed}")
    seeds = parse_seeds(args.seeds) if args.seeds is not None else [args.seed or 0]

    def progress(seed: int, done: int, total: int) -> None:
        if done % 20 == 0 or done == total:
            print(f"  perception suite seed {seed}: {done}/{total} sites", file=sys.stderr, flush=True)

    summaries = run_seeds(args.cases, seeds, Path(args.plots) if args.plots else None, progress)
    if args.seeds is None:
        s = summaries[seeds[0]]
        if args.json:
            print(json.dumps(s))
        else:
            _print_tables(s)
        return EXIT_OK if s["passed"] else EXIT_FAILED
    total = combine(summaries)
    if args.json:
        print(json.dumps({"per_seed": {str(k): v for k, v in summaries.items()}, "total": total}))
    else:
        for seed, s in summaries.items():
            print(f"==== seed {seed} ====")
            _print_tables(s)
            print()
        _print_seed_table(summaries, total)
    return EXIT_OK if total["passed"] else EXIT_FAILED


def _print_seed_table(summaries: dict, total: dict) -> None:
    print(f"{'seed':>6s}{'decided correct':>22s}{'indet.':>8s}{'FL':>5s}{'crit.':>7s}{'FU':>5s}"
          f"{'landings':>10s}{'unsafe':>8s}{'s/site (max)':>15s}{'2 cm band: decided':>26s}  result")
    rows = [(str(seed), s, len(s["touchdowns"])) for seed, s in summaries.items()]
    rows.append(("total", total, total["touchdowns"]))
    for name, s, landings in rows:
        d = s["decided"]
        if s["passed"]:
            verdict = "pass"
        elif name == "total":
            verdict = f"MISS (seeds {', '.join(map(str, s['seeds_missed']))})"
        else:
            verdict = "MISS: " + "; ".join(s["missed"])
        print(f"{name:>6s}{d['correct']:>9d}/{d['cases']:<4d}({100 * d['correct_fraction']:5.1f} %)"
              f"{s['indeterminate']['cases']:>8d}{s['false_landable']:>5d}{s['critical_false_landable']:>7d}"
              f"{s['false_unlandable']:>5d}{landings:>10d}{s['unsafe_touchdowns']:>8d}"
              f"{s['seconds_per_site']:>8.3f} ({s['max_seconds_per_site']:.3f})"
              f"{_fraction(s['band_2cm']['decided']):>26s}  {verdict}")


def _fraction(d: dict) -> str:
    return f"{d['correct']}/{d['cases']} ({100 * d['correct_fraction']:.1f} %)"


def _print_tables(s: dict) -> None:
    from sim.experiments.perception_suite import INDETERMINATE_USAGE, MIN_CORRECT_FRACTION

    k, b, d, i = s["clear_cut"], s["margin_band"], s["decided"], s["indeterminate"]
    old_d, old_i = s["band_2cm"]["decided"], s["band_2cm"]["indeterminate"]
    print(f"perception suite: {s['cases']} sites = {d['cases']} decided + {i['cases']} indeterminate (a "
          f"{100 * s['indeterminate_shift_m']:.1f} cm shift of the footprint, the assessor's touchdown allowance, "
          f"flips the bare-airframe label, or the limit usage is within {100 * INDETERMINATE_USAGE:.0f} % of 1); "
          f"truth is the bare-geometry label")
    print(f"decided (judged, target >= {100 * MIN_CORRECT_FRACTION:.0f} %): {_headline(d)}")
    print(f"indeterminate (either verdict accepted): {_indeterminate(i)}")
    print(f"previous band ({100 * s['band_2cm']['shift_m']:.0f} cm shift), for comparison: decided {_headline(old_d)}; "
          f"indeterminate {_indeterminate(old_i)}")
    shift = s["map_shift_m"]
    print(f"physical touchdowns (every landable verdict landed in MuJoCo): {len(s['touchdowns'])}, "
          f"unsafe {s['unsafe_touchdowns']} (geometric check: {s['geometric_unsafe_touchdowns']})"
          + (f"; the attitude bias's shift of the map at the touchdowns: median {100 * shift['median']:.1f} cm, "
             f"max {100 * shift['max']:.1f} cm (in the landing)" if shift["median"] is not None else ""))
    print(f"result: {'pass' if s['passed'] else 'MISS: ' + '; '.join(s['missed'])}")
    print()
    print(f"clear-cut (outside the {100 * b['margin_m']:.0f} cm margin band): {_headline(k)}")
    print(f"all sites:                              {_headline(s)}")
    print(f"margin band: {b['cases']} sites ({b['truth_landable']} landable bare): {b['landed']} landed safely, "
          f"{b['cautious_unlandable']} cautious 'not landable' (designed), {b['correct_unlandable']} rightly "
          f"not landable, {b['false_landable']} false landable ({b['critical_false_landable']} critical)")
    print(f"critical (obstacle >= 15 cm or slope >= 15 deg called landable), all sites: "
          f"{s['critical_false_landable']}; unsafe touchdowns: {s['unsafe_touchdowns']}")
    print()
    _print_matrix("clear-cut", k["confusion"])
    _print_matrix("all sites", s["confusion"])
    print(f"{'truth limit usage':18s}{'cases':>7s}{'wrong':>7s}{'in band':>9s}   (usage: the best touchdown point's "
          f"largest metric / its limit; > 1 not landable)")
    for u in s["by_truth_limit_usage"]:
        print(f"{u['usage_from']:>6.2f} - {u['usage_to']:<9.2f}{u['cases']:>7d}{u['wrong']:>7d}{u['wrong_in_margin_band']:>9d}")
    print()
    print("exact-geometry ceiling (an assessor knowing every surface exactly, keeping a positional allowance): "
          + ", ".join(f"{100 * e['allowance_m']:.0f} cm {100 * e['correct_fraction']:.1f} %"
                      for e in s["exact_geometry_ceiling"]))
    print()
    print(f"{'category':18s}{'cases':>7s}{'band':>6s}{'correct':>9s}{'false L':>9s}{'false U':>9s}{'undecid.':>10s}")
    for name, e in s["per_category"].items():
        print(f"{name:18s}{e['cases']:>7d}{e['margin_band']:>6d}{e['correct']:>9d}{e['false_landable']:>9d}"
              f"{e['false_unlandable']:>9d}{e['undecidable']:>10d}")
    print()
    print(f"sweep ({s['scans_per_site']:.0f} scans) + map + assessment: {s['seconds_per_site']:.3f} s per site "
          f"(max {s['max_seconds_per_site']:.3f} s; target < 0.2 s)")
    print(f"lidar {s['lidar_rays_per_s'] / 1e6:.2f} M rays/s (noise, timing, points included) vs bare "
          f"mj_multiRay {s['bare_multiray_rays_per_s'] / 1e6:.2f} M rays/s in this run: ratio {s['lidar_over_bare']:.2f}")
    listed = {e["case"] for e in s["errors"]}
    for e in s["errors"] + [e for e in b["cases_list"] if e["case"] not in listed]:
        truth = "landable" if e["truth"] else f"not landable ({e['truth_reason']})"
        said = "landable" if e["predicted"] else f"not landable ({e['reason']})"
        verdict = "wrong" if e["case"] in listed else "right"
        where = (" [indeterminate]" if e["indeterminate"] else "") + (" [margin band]" if e["margin_band"] else "")
        print(f"  {verdict}: {e['case']}{where}: truth {truth}, said {said}"
              f"{'' if e['touchdown_safe'] else ', touchdown point unsafe (geometry)'}"
              f"{', landing: ' + e['touchdown']['reason'] if e['touchdown'] and e['touchdown']['reason'] else ''}")


def _indeterminate(i: dict) -> str:
    return (f"{i['cases']} sites, {i['landed']} landed, {i['said_not_landable']} said not landable, "
            f"{i['false_landable']} false landable ({i['critical_false_landable']} critical), "
            f"{i['unsafe_touchdowns']} unsafe touchdowns")


def _headline(s: dict) -> str:
    text = (f"{s['correct']}/{s['cases']} correct ({100 * s['correct_fraction']:.1f} %), "
            f"{s['false_landable']} false landable, {s['false_unlandable']} false unlandable")
    return text + (f", {s['undecidable']} undecidable" if "undecidable" in s else "")


def _print_matrix(title: str, c: dict) -> None:
    print(f"{title:22s}{'said landable':>15s}{'said not':>10s}")
    print(f"{'  truth landable':22s}{c['truth_landable']['predicted_landable']:>15d}"
          f"{c['truth_landable']['predicted_unlandable']:>10d}")
    print(f"{'  truth not landable':22s}{c['truth_unlandable']['predicted_landable']:>15d}"
          f"{c['truth_unlandable']['predicted_unlandable']:>10d}")
    print()
