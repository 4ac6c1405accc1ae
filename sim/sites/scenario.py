"""`landsite sites propose`: a scenario whose sites come from a survey of its world.

The input scenario is the world as it is. The proposer gets only a survey of
it (`sim/sites/survey.py`, or a surface-model file given with `--prior`) and
picks the sites (`sim/sites/proposal.py`); the truth generator
(`sim/sites/truth.py`) then says what each holds. The output is the input
file, text and comments kept, with its `[[sites]]` (and its `[expect]`, which
named them) replaced by the proposed ones, a comment stating the survey and
the truth seed. (The output's comments and the CLI call the survey "the prior
map", the word of the `--prior` options.)

A proposed site whose landing area a true structure covers (one the survey
did not show) cannot be written: a scenario refuses it. It is replaced by the
next candidate, and the output says so: the one place the truth touches the
choice, as an operator's look at the site would.
"""
from __future__ import annotations

import os
import re
import textwrap
from dataclasses import dataclass, replace
from pathlib import Path

from sim.sites.proposal import PGoodModel, ProposalConfig, ProposedSite, load_model, propose_sites
from sim.sites.survey import Degradation, SurveyError, SurveyMap, survey_from_file, survey_from_scenario
from sim.sites.truth import SiteTruth, TrueWorld, TruthParams, draw_truths
from sim.world.scenario import Scenario, load_scenario

# Candidates beyond --count kept in reserve for sites a true structure covers.
RESERVE = 10
_HEADER = re.compile(r"^\s*\[(\[)?\s*([A-Za-z0-9_\-\"'. ]+?)\s*\]\]?\s*(#.*)?$")
_MARK = "# Sites proposed by `landsite sites propose"


@dataclass(frozen=True)
class Proposal:
    scenario: Scenario
    survey: SurveyMap
    sites: tuple[ProposedSite, ...]
    truths: tuple[SiteTruth, ...]
    replaced: tuple[tuple[ProposedSite, SiteTruth], ...]
    truth_seed: int
    text: str


def make_survey(scenario: Scenario, survey_file: str | None, survey_seed: int, cell_m: float, age_years: float,
                height_sigma_m: float, relief_m: float | None = None) -> SurveyMap:
    if survey_file is not None:
        return survey_from_file(survey_file, scenario.world, age_years, height_sigma_m, relief_m)
    return survey_from_scenario(scenario, survey_seed,
                                Degradation(cell_m=cell_m, height_sigma_m=height_sigma_m, age_years=age_years))


def propose_scenario(path: str | Path, count: int, survey: SurveyMap | None = None, *, survey_seed: int | None = None,
                     truth_seed: int | None = None, config: ProposalConfig | None = None,
                     model: PGoodModel | None = None, out_path: str | Path | None = None,
                     degradation: Degradation = Degradation()) -> Proposal:
    """Propose `count` sites for the scenario file at `path`; the text of the new scenario is validated."""
    path = Path(path)
    scenario = load_scenario(path)
    survey_seed = scenario.seed if survey_seed is None else survey_seed
    truth_seed = scenario.seed if truth_seed is None else truth_seed
    if survey is None:
        survey = survey_from_scenario(scenario, survey_seed, degradation)
    config = replace(config or ProposalConfig(), pad_radius_m=scenario.world.pad_radius_m)
    candidates = propose_sites(survey, scenario.base_xy, scenario.goal_xy, count + RESERVE, config,
                               model or load_model())
    truths = draw_truths(TrueWorld.of(scenario), [c.xy for c in candidates], survey.age_years, truth_seed)
    kept, replaced = [], []
    for c, t in zip(candidates, truths):
        if t.truth == "covered":
            if len(kept) < count:
                replaced.append((c, t))
            continue
        if len(kept) < count:
            kept.append((replace(c, name=f"site{len(kept) + 1}"), t))
    if not kept:
        raise SurveyError(f"{path}: the prior map has no room for a site (pad_radius_m "
                          f"{scenario.world.pad_radius_m}, slope <= {config.max_slope_deg} deg)")
    text = scenario_text(path, out_path, survey, kept, replaced, truth_seed, count)
    proposal = Proposal(scenario, survey, tuple(s for s, _ in kept), tuple(t for _, t in kept), tuple(replaced),
                        truth_seed, text)
    _validate(proposal, path, out_path)
    return proposal


def scenario_text(path: Path, out_path, survey: SurveyMap, kept, replaced, truth_seed: int, count: int) -> str:
    lines = strip_tables(path.read_text(encoding="utf-8"), ("sites", "expect"))
    lines = _rebase_heightmap(lines, path, out_path)
    out = "\n".join(lines).rstrip() + "\n\n"
    header = [f"{_MARK} {path.name} --count {count}`",
              *textwrap.wrap(f"from the prior map alone: {survey.source}.", 98),
              "p_good: sim/sites/proposal.py with sim/sites/site_model.toml; land2goal: planner.land2goal_factor x "
              "distance.",
              f"truth: drawn by sim/sites/truth.py (TruthParams defaults), truth seed {truth_seed}.",
              "The input's [[sites]] and [expect] were replaced (the expectation named the old sites)."]
    out += "".join((line if line.startswith("#") else f"# {line}") + "\n" for line in header)
    for c, t in replaced:
        out += (f"# A candidate at {list(c.xy)} was replaced: structure {t.covered_by!r} covers its landing\n"
                f"# area and the prior map does not show it there.\n")
    for s, t in kept:
        out += (f"\n# slope {s.slope_deg:.1f} deg, roughness {s.roughness_m:.2f} m on the prior; "
                f"{_clearance(s.structure_clearance_m)}; {s.goal_distance_m:.0f} m to the goal\n"
                f"[[sites]]\nname = \"{s.name}\"\nxy = [{s.xy[0]:g}, {s.xy[1]:g}]\np_good = {s.p_good:g}\n"
                f"sense_cost = {s.sense_cost:g}\nland_cost = {s.land_cost:g}\n")
        for key, value in t.toml_items():
            out += f"{key} = \"{value}\"\n" if isinstance(value, str) else f"{key} = {value:g}\n"
    return out


def _clearance(d: float) -> str:
    return "no mapped structure" if d >= 1e5 else f"{d:.0f} m from the nearest mapped structure"


def strip_tables(text: str, names: tuple[str, ...]) -> list[str]:
    """The file's lines without the tables (and arrays of tables) named, nor the comment
    block right above each of them (the comments that describe it)."""
    out: list[str] = []
    dropping = False
    for line in text.splitlines():
        m = _HEADER.match(line)
        if m:
            root = m.group(2).strip().strip("\"'").split(".")[0]
            dropping = root in names
            if dropping:
                while out and (out[-1].lstrip().startswith("#") or not out[-1].strip()):
                    out.pop()
                continue
        if not dropping:
            out.append(line)
    return out


def _rebase_heightmap(lines: list[str], path: Path, out_path) -> list[str]:
    """A relative `world.heightmap` path stays pointing at the same file from the output's folder."""
    if out_path is None:
        return lines
    src, dst = path.resolve().parent, Path(out_path).resolve().parent
    if src == dst:
        return lines
    out, table = [], ""
    for line in lines:
        m = _HEADER.match(line)
        if m:
            table = m.group(2).strip()
        hm = re.match(r'^(\s*heightmap\s*=\s*)"([^"]*)"(.*)$', line)
        if hm and table == "world" and not os.path.isabs(hm.group(2)):
            rel = os.path.relpath(src / hm.group(2), dst)
            line = f'{hm.group(1)}"{Path(rel).as_posix()}"{hm.group(3)}'
        out.append(line)
    return out


def _validate(proposal: Proposal, path: Path, out_path) -> None:
    """The written text must load as a scenario (from where it will be written)."""
    import tempfile

    folder = Path(out_path).resolve().parent if out_path is not None else path.resolve().parent
    with tempfile.NamedTemporaryFile("w", suffix=".toml", dir=folder, delete=False, encoding="utf-8") as f:
        f.write(proposal.text)
        tmp = Path(f.name)
    try:
        load_scenario(tmp)
    finally:
        tmp.unlink()


def plot_proposal(proposal: Proposal, path: str | Path) -> None:
    """The survey (its heights, its built cells), the true structures (so what it
    missed or moved shows), the base, the goal and the proposed sites with p_good:
    the whole map, and a close-up of the sites and the goal."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.colors import LightSource, ListedColormap

    from sim.sites.survey import world_only
    from sim.world.geometry import build_structures, build_terrain

    survey, sc = proposal.survey, proposal.scenario
    xs, ys = survey.grid_xy_m()
    half = survey.cell_m / 2
    extent = (xs[0] - half, xs[-1] + half, ys[0] - half, ys[-1] + half)
    # Heights as colour, lightly shaded: the survey's noise would dominate a plain hillshade.
    rgb = LightSource(azdeg=315, altdeg=45).shade(survey.heights_m, cmap=plt.get_cmap("summer"), blend_mode="soft",
                                                  vert_exag=0.3, dx=survey.cell_m, dy=survey.cell_m)
    built = np.ma.masked_where(~survey.built, np.ones_like(survey.heights_m))
    world = world_only(sc)
    outlines = [s.footprint_outline_xy() for s in build_structures(world, build_terrain(world))]
    pts = np.array([s.xy for s in proposal.sites] + [sc.goal_xy])
    lo, hi = pts.min(axis=0) - 15.0, pts.max(axis=0) + 15.0
    fig, axes = plt.subplots(1, 2, figsize=(13, 6.5))
    for ax, close in zip(axes, (False, True)):
        ax.imshow(rgb, origin="lower", extent=extent)
        ax.imshow(built, origin="lower", extent=extent, cmap=ListedColormap(["#d62728"]), alpha=0.6)
        for o in outlines:
            ax.plot(o[:, 0], o[:, 1], color="navy", lw=0.9)
        ax.plot(*sc.base_xy, "s", color="k", ms=9)
        ax.plot(*sc.goal_xy, "*", color="red", ms=16, zorder=5)
        for s, t in zip(proposal.sites, proposal.truths):
            ax.add_patch(plt.Circle(s.xy, sc.world.pad_radius_m, fill=False, lw=2, zorder=4,
                                    color="lime" if t.clear else "magenta"))
            if close:
                ax.annotate(f"{s.name} p={s.p_good:.2f}", s.xy, xytext=(9, -3), textcoords="offset points",
                            fontsize=8, bbox={"boxstyle": "round,pad=0.15", "fc": "white", "alpha": 0.7, "lw": 0})
        ax.set_xlim(*((lo[0], hi[0]) if close else extent[:2]))
        ax.set_ylim(*((lo[1], hi[1]) if close else extent[2:]))
        ax.set_aspect("equal")
        ax.set_xlabel("x (m, east)")
        ax.set_ylabel("y (m, north)")
    axes[0].add_patch(plt.Rectangle(lo, *(hi - lo), fill=False, color="k", ls="--", lw=0.8))
    axes[0].plot([], [], color="navy", lw=0.9, label="true structures (outline)")
    axes[0].plot([], [], color="#d62728", lw=6, alpha=0.6, label="built cells on the prior map")
    axes[0].plot([], [], "s", color="k", label="base")
    axes[0].plot([], [], "*", color="red", ms=12, label="goal")
    axes[0].plot([], [], "o", mfc="none", color="lime", label="proposed site, truth clear")
    axes[0].plot([], [], "o", mfc="none", color="magenta", label="proposed site, truth bad")
    axes[0].legend(loc="lower right", fontsize=7, framealpha=0.85)
    fig.suptitle(f"{sc.name}: {len(proposal.sites)} sites from the prior map\n{survey.source}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def propose_to_files(path: str | Path, count: int, survey: SurveyMap, *, truth_seed: int | None,
                     config: ProposalConfig, model: PGoodModel, out: Path | None = None,
                     plot: Path | None = None) -> Proposal:
    """`sites propose`: the proposal, its scenario text written to `out` and its picture to `plot` when given."""
    proposal = propose_scenario(path, count, survey, truth_seed=truth_seed, config=config, model=model,
                                out_path=out)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(proposal.text, encoding="utf-8")
    if plot is not None:
        plot.parent.mkdir(parents=True, exist_ok=True)
        plot_proposal(proposal, plot)
    return proposal


def proposal_rows(proposal: Proposal) -> list[dict]:
    """Each proposed site's figures and drawn truth, as `sites propose --json` lists them."""
    return [{"name": s.name, "xy": list(s.xy), "p_good": s.p_good, "land_cost": s.land_cost,
             "slope_deg": round(s.slope_deg, 2), "roughness_m": round(s.roughness_m, 3),
             "structure_clearance_m": round(min(s.structure_clearance_m, 1e6), 1),
             "goal_distance_m": round(s.goal_distance_m, 1), "truth": t.truth}
            for s, t in zip(proposal.sites, proposal.truths)]


def proposal_json(scenario: str, proposal: Proposal, rows: list[dict]) -> dict:
    """The object `sites propose --json` prints (its key `prior` names the survey, CONTRACTS.md section 10)."""
    return {"scenario": scenario, "prior": proposal.survey.source, "truth_seed": proposal.truth_seed,
            "sites": rows, "replaced": [{"xy": list(c.xy), "covered_by": t.covered_by} for c, t in proposal.replaced]}
