"""`landsite sites propose | calibrate`: candidate sites and their priors from a prior map (docs/sites.md)."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from sim.cli.argtypes import non_negative_int, positive_float, positive_int


def register(subparsers) -> None:
    parser = subparsers.add_parser("sites", help="propose landing sites from a prior map; calibrate their p_good",
                                   description="Landing-site proposal from a coarse, noisy, outdated prior map "
                                               "(docs/sites.md).")
    sub = parser.add_subparsers(dest="sites_command", required=True, metavar="ACTION")

    p = sub.add_parser("propose", help="write a scenario whose [[sites]] are proposed from its prior map",
                       description="Propose COUNT sites for SCENARIO.toml from a survey of its world (or a "
                                   "surface-model file) alone, with p_good and land_cost from the terrain "
                                   "analysis, and their truth drawn by the truth generator. Writes the whole "
                                   "scenario (every other table kept) to --out, or prints it.")
    p.add_argument("scenario", metavar="SCENARIO.toml")
    p.add_argument("--count", type=positive_int, required=True, metavar="N", help="number of sites")
    p.add_argument("--out", type=Path, default=None, metavar="NEW.toml", help="write here (default: print)")
    p.add_argument("--prior", default=None, metavar="DSM.npy|.png",
                   help="surface model covering the map (row 0 north; .npy in m) instead of a survey of the world")
    p.add_argument("--prior-relief-m", type=positive_float, default=None, help="metres of a .png prior's top grey")
    p.add_argument("--prior-cell-m", type=positive_float, default=3.0, help="survey cell size (default 3 m)")
    p.add_argument("--prior-age-years", type=float, default=2.0, help="years since the survey (default 2)")
    p.add_argument("--prior-sigma-m", type=float, default=0.25, help="survey height noise, 1 sigma (default 0.25 m)")
    p.add_argument("--prior-seed", type=non_negative_int, default=None, help="survey seed (default: scenario seed)")
    p.add_argument("--truth-seed", type=non_negative_int, default=None, help="truth seed (default: scenario seed)")
    p.add_argument("--spacing-m", type=positive_float, default=None, help="least distance between sites "
                                                                          "(default 4 x pad_radius_m)")
    p.add_argument("--reach-m", type=positive_float, default=40.0, help="goal preference length (default 40 m)")
    p.add_argument("--sense-cost", type=float, default=20.0, help="sense_cost of every site (default 20)")
    p.add_argument("--model", type=Path, default=None, help="p_good model file (default sim/sites/site_model.toml)")
    p.add_argument("--plot", type=Path, default=None, metavar="PNG", help="draw the prior map and the sites")
    p.add_argument("--json", action="store_true", help="print the sites as one JSON object")
    p.set_defaults(handler=run_propose)

    c = sub.add_parser("calibrate", help="reliability diagram and expected calibration error on held-out worlds",
                       description="Propose sites on generated worlds' surveys, draw their truths, and compare "
                                   "p_good with the fraction found clear on held-out world seeds. --fit first "
                                   "refits the p_good model on the development seeds and writes it.")
    c.add_argument("--fit", action="store_true", help="refit sim/sites/site_model.toml on the development seeds first")
    c.add_argument("--worlds", type=positive_int, default=200, help="held-out worlds (default 200, 15 sites each)")
    c.add_argument("--dev-worlds", type=positive_int, default=120, help="development worlds for --fit (default 120)")
    c.add_argument("--plot", type=Path, default=Path("runs/sites/reliability.png"), metavar="PNG",
                   help="reliability diagram (default runs/sites/reliability.png)")
    c.add_argument("--model", type=Path, default=None, help="p_good model file (default sim/sites/site_model.toml)")
    c.add_argument("--json", action="store_true", help="print one JSON object")
    c.set_defaults(handler=run_calibrate)


def run_propose(args: argparse.Namespace) -> int:
    from sim.sites.proposal import MODEL_PATH, ProposalConfig, load_model
    from sim.sites.scenario import make_survey, proposal_json, proposal_rows, propose_to_files
    from sim.world.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    survey = make_survey(scenario, args.prior, scenario.seed if args.prior_seed is None else args.prior_seed,
                         args.prior_cell_m, args.prior_age_years, args.prior_sigma_m, args.prior_relief_m)
    config = ProposalConfig(spacing_m=args.spacing_m, reach_m=args.reach_m, sense_cost=args.sense_cost)
    proposal = propose_to_files(args.scenario, args.count, survey, truth_seed=args.truth_seed, config=config,
                                model=load_model(args.model or MODEL_PATH), out=args.out, plot=args.plot)
    rows = proposal_rows(proposal)
    if args.json:
        print(json.dumps(proposal_json(args.scenario, proposal, rows)))
    elif args.out is None:
        sys.stdout.write(proposal.text)
    else:
        print(f"{args.out}: {len(rows)} sites from {proposal.survey.source}; truth seed {proposal.truth_seed}")
        print(f"{'site':<8}{'xy':>18}{'p_good':>8}{'land':>7}{'slope':>7}{'rough':>7}{'clear_m':>9}"
              f"{'goal_m':>8}  truth")
        for r in rows:
            print(f"{r['name']:<8}{str(r['xy']):>18}{r['p_good']:>8.3f}{r['land_cost']:>7.1f}"
                  f"{r['slope_deg']:>7.1f}{r['roughness_m']:>7.2f}{r['structure_clearance_m']:>9.1f}"
                  f"{r['goal_distance_m']:>8.0f}  {r['truth']}")
        for c, t in proposal.replaced:
            print(f"replaced: a candidate at {list(c.xy)} lay under structure {t.covered_by!r}, "
                  f"which the prior map does not show there")
    if len(rows) < args.count:
        print(f"landsite: only {len(rows)} of {args.count} sites fit on the prior map", file=sys.stderr)
    return 0


def run_calibrate(args: argparse.Namespace) -> int:
    from sim.sites.calibration import BINS, calibrate

    def progress(message: str) -> None:
        print(message, file=sys.stderr, flush=True)

    result, rel, held = calibrate(args.worlds, args.plot, args.model, fit=args.fit, dev_worlds=args.dev_worlds,
                                  progress=progress)
    if args.json:
        print(json.dumps(result))
    else:
        print(f"held-out worlds {held.start}-{held.stop - 1}: {rel.sites} proposed sites, mean p_good "
              f"{rel.mean_p_good:.3f}, found clear {rel.clear_fraction:.3f}")
        print(f"expected calibration error {rel.ece:.4f} ({BINS} bins; a perfectly calibrated model would "
              f"show {rel.ece_floor:.4f} from sampling alone)")
        print(f"{'p_good bin':<12}{'sites':>7}{'mean p':>8}{'clear':>8}")
        for b in result["bins"]:
            if b["sites"]:
                print(f"{b['from']:.1f}-{b['to']:.1f}{'':<5}{b['sites']:>7}{b['mean_p_good']:>8.3f}{b['clear']:>8.3f}")
        print(f"truths: {rel.truths}; diagram: {args.plot}")
    return 0
