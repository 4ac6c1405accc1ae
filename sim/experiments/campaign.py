"""Campaigns: many missions in parallel, stored as they finish, summarised.

A campaign spec (TOML, docs/campaigns.md, CONTRACTS section 7) names
scenarios (files, folders, globs, and/or a `[generate]` table), seeds, truth
draws, algorithms and memory slots; one run is one element of their product.
Each run is built exactly as `landsite run SCENARIO --seed S --set
planner.algorithm=A --set planner.memory_slots=K --set ...` builds it (a
truth draw > 0 also redraws every site's truth from its p_good,
`sim.campaign.generate.redraw_truths`), so its summary equals that command's.

Runs go to a process pool (BLAS and numba threads pinned to 1 in every
worker) or a Dask cluster (`sim/campaign/executors.py`), several runs of one
instance per task, an instance's tasks to the worker that holds its shared
parts (`sim/campaign/reuse.py`). The parent alone writes
`DIR/runs.jsonl`, one line per finished run in a single `write` on an
O_APPEND descriptor, so a kill (Ctrl-C, SIGTERM, SIGKILL, a lost worker)
loses at most the runs in flight and a torn last line is dropped on resume.
Running the same campaign on the same DIR again runs only the missing runs.
"""
from __future__ import annotations

import errno
import glob as globlib
import json
import math
import os
import signal
import sys
import time
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Iterable, Iterator

from sim.campaign.errors import CampaignError, CampaignStopped, ChunkStopped, ExecutorLost
from sim.campaign.executors import _pin_threads, make_pool, map_chunks
from sim.record.runfolder import RUNS_FILE, RUNS_FOLDER, read_runs
from sim.world.scenario import ScenarioError, key_text, shown

PLOT_FILES = ("flown_vs_expected.png", "cost_distributions.png", "outcome_counts.png")
# Outcomes whose actual cost is the whole mission's: crashed and timed-out runs stop part way.
COMPLETE_OUTCOMES = ("landed", "returned_to_base")
COUNTED_OUTCOMES = ("landed", "returned_to_base", "crashed", "timeout")
BASELINE = "ppcp"
# Line keys besides the contract's: all deterministic, so a resumed campaign's lines equal an
# uninterrupted one's apart from wall_time_s.
EXTRA_SUMMARY_KEYS = ("reason", "landed_site", "visited", "sensed", "truth", "model_cost",
                      "touchdown_error_m", "max_tilt_deg", "min_clearance_m")
SPEC_KEYS = ("name", "description", "scenarios", "seeds", "truth_draws", "algorithms", "memory_slots", "set",
             "generate")
# Bounds of a spec, far beyond a campaign anyone flies (a million runs of 3 s is a month of one core's
# time): the run list is made in memory, and a typo such as count = 10**18 must be an error, not a hang.
MAX_SEEDS = 100_000
MAX_RUNS = 1_000_000
# In DIR: the flock that keeps a second campaign off the folder (its content, the holder's pid, is only for the message).
LOCK_FILE = ".campaign.lock"


# --------------------------------------------------------------------------
# The spec
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class ScenarioEntry:
    """One scenario of the campaign: its raw TOML dict (from a file or the generator)."""

    name: str
    source: str
    base_dir: str
    raw: dict = field(compare=False, hash=False)


@dataclass(frozen=True)
class CampaignSpec:
    name: str
    source: str
    scenarios: tuple[ScenarioEntry, ...]
    seeds: tuple[int, ...] | None  # None: every scenario's own seed
    truth_draws: int
    algorithms: tuple[str, ...]
    memory_slots: tuple[int, ...]
    overrides: tuple[tuple[str, str], ...]  # [set]: dotted key -> TOML value text, as --set takes them
    description: str = ""


@dataclass(frozen=True)
class RunSpec:
    """Everything a worker needs to fly one run (picklable, no open handles)."""

    run_id: str
    entry: ScenarioEntry
    seed: int
    truth_draw: int
    algorithm: str
    memory_slots: int
    overrides: tuple[tuple[str, str], ...]
    keep_dir: str | None = None
    # Reuse what the runs of one instance share, in the worker (`sim/campaign/reuse.py`): the same lines.
    reuse: bool = True


def load_spec(path: str | Path) -> CampaignSpec:
    """Read and validate a campaign spec; a CampaignError naming the file and key if it cannot be used."""
    from planner import ALGORITHMS

    from sim.world.scenario import read_toml

    path = Path(path)
    raw = read_toml(path, "campaign spec", CampaignError)
    src = str(path)
    for key in raw:
        if key not in SPEC_KEYS:
            raise CampaignError(f"{src}: {key_text(key)}: unknown key (known: {', '.join(SPEC_KEYS)})")
    name = raw.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise CampaignError(f"{src}: name: expected a non-empty string, got {name!r}")
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise CampaignError(f"{src}: description: expected a string, got {description!r}")

    entries: list[ScenarioEntry] = []
    patterns = raw.get("scenarios", [])
    if isinstance(patterns, str):
        patterns = [patterns]
    if not isinstance(patterns, list) or not all(isinstance(p, str) and p for p in patterns):
        raise CampaignError(f"{src}: scenarios: expected a list of files, folders or globs, got {patterns!r}")
    for i, pattern in enumerate(patterns):
        files = _resolve_pattern(pattern, path.parent)
        if not files:
            raise CampaignError(f"{src}: scenarios[{i}]: {pattern!r} matches no scenario file "
                                f"(relative to {path.parent} or the current folder)")
        entries.extend(_file_entry(f) for f in files)
    if "generate" in raw:
        from sim.campaign.generate import paper_instance, parse_generate

        table = raw["generate"]
        if not isinstance(table, dict):
            raise CampaignError(f"{src}: generate: expected a table [generate]")
        try:
            cfg = parse_generate(table, src)
        except ScenarioError as exc:
            raise CampaignError(str(exc)) from None
        entries.extend(ScenarioEntry(name=r["name"], source=f"{src} [generate] #{i}", base_dir=str(path.parent),
                                     raw=r)
                       for i, r in ((i, paper_instance(cfg, i)) for i in range(cfg.count)))
    if not entries:
        raise CampaignError(f"{src}: scenarios: no scenario given (list files, folders or globs, or add [generate])")
    seen: dict[str, str] = {}
    for e in entries:
        if e.name in seen and seen[e.name] != e.source:
            raise CampaignError(f"{src}: scenarios: two scenarios are named {e.name!r} ({seen[e.name]} and "
                                f"{e.source}); run ids need unique names")
        seen[e.name] = e.source
    entries = list({e.name: e for e in entries}.values())  # one file matched by two patterns runs once

    seeds = _seeds(raw.get("seeds"), src)
    truth_draws = raw.get("truth_draws", 0)
    if isinstance(truth_draws, bool) or not isinstance(truth_draws, int) or not 0 <= truth_draws <= 100_000:
        raise CampaignError(f"{src}: truth_draws: expected an integer in [0, 100000], got {truth_draws!r}")
    algorithms = raw.get("algorithms", ["ppcp"])
    if not isinstance(algorithms, list) or not algorithms or not all(isinstance(a, str) for a in algorithms):
        raise CampaignError(f"{src}: algorithms: expected a non-empty list of names, got {algorithms!r}")
    for i, a in enumerate(algorithms):
        if a not in ALGORITHMS:
            raise CampaignError(f"{src}: algorithms[{i}]: {a!r} is not one of {', '.join(ALGORITHMS)}")
    slots = raw.get("memory_slots", [0])
    if (not isinstance(slots, list) or not slots
            or not all(isinstance(k, int) and not isinstance(k, bool) and 0 <= k <= 4 for k in slots)):
        raise CampaignError(f"{src}: memory_slots: expected a non-empty list of integers 0-4, got {slots!r}")
    sets = raw.get("set", {})
    if not isinstance(sets, dict):
        raise CampaignError(f"{src}: set: expected a table [set] of \"dotted.key\" = value")
    overrides = tuple((str(k), _toml_text(v, f"{src}: set.{shown(str(k))}")) for k, v in _flatten(sets))
    factors = {"scenarios": len(entries), "seeds": len(seeds) if seeds is not None else 1,
               "truth_draws": truth_draws + 1, "algorithms": len(set(algorithms)), "memory_slots": len(set(slots))}
    total = math.prod(factors.values())
    if total > MAX_RUNS:
        biggest = max(factors, key=factors.get)
        raise CampaignError(f"{src}: {biggest}: the spec asks for {total} runs "
                            f"({' x '.join(f'{v} {k}' for k, v in factors.items())}), more than {MAX_RUNS}")
    spec = CampaignSpec(name=name, source=src, scenarios=tuple(entries), seeds=seeds, truth_draws=truth_draws,
                        algorithms=tuple(dict.fromkeys(algorithms)), memory_slots=tuple(dict.fromkeys(slots)),
                        overrides=overrides, description=description)
    # Every scenario, with the [set] overrides and each algorithm and slot count, is checked now:
    # a typo should fail in a second with exit 2, not as a thousand failed runs.
    for e in spec.scenarios:
        for a in spec.algorithms:
            for k in spec.memory_slots:
                try:
                    build_scenario(RunSpec("check", e, 0 if seeds is None else seeds[0], 0, a, k, overrides))
                except CampaignError as exc:  # the scenario's own message names its file and key
                    raise CampaignError(f"{src}: {exc}") from None
    return spec


def _resolve_pattern(pattern: str, spec_dir: Path) -> list[Path]:
    """Files of a pattern, tried relative to the spec's folder first, then the current folder."""
    for base in ([Path()] if Path(pattern).is_absolute() else [spec_dir, Path.cwd()]):
        full = base / pattern
        if full.is_dir():
            files = sorted(full.glob("*.toml"))
        elif any(ch in pattern for ch in "*?["):
            files = sorted(Path(p) for p in globlib.glob(str(full), recursive=True))
        else:
            files = [full] if full.is_file() else []
        # Absolute: a Dask worker may run in another folder (heightmaps are relative to the scenario).
        files = [f.resolve() for f in files if f.is_file()]
        if files:
            return files
    return []


def _file_entry(path: Path) -> ScenarioEntry:
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise CampaignError(f"{path}: cannot read scenario ({exc})") from None
    name = raw.get("name", path.stem)
    return ScenarioEntry(name=str(name), source=str(path), base_dir=str(path.parent), raw=raw)


def _seeds(value: Any, src: str) -> tuple[int, ...] | None:
    if value is None:
        return None
    if isinstance(value, dict):
        unknown = set(value) - {"from", "count"}
        if unknown:
            raise CampaignError(f"{src}: seeds.{key_text(sorted(unknown)[0])}: unknown key (known: from, count)")
        start, count = value.get("from", 0), value.get("count")
        for key, v, hi in (("from", start, None), ("count", count, MAX_SEEDS)):
            lo = 0 if key == "from" else 1
            if isinstance(v, bool) or not isinstance(v, int) or v < lo or (hi is not None and v > hi):
                raise CampaignError(f"{src}: seeds.{key}: expected an integer "
                                    f"{f'in [{lo}, {hi}]' if hi else f'>= {lo}'}, got {v!r}")
        return tuple(range(start, start + count))
    if (not isinstance(value, list) or not value
            or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in value)):
        raise CampaignError(f"{src}: seeds: expected a list of integers >= 0 or {{from = 0, count = N}}, "
                            f"got {value!r}")
    return tuple(dict.fromkeys(value))


def _flatten(table: dict, prefix: str = "") -> Iterator[tuple[str, Any]]:
    for k, v in table.items():
        if isinstance(v, dict):
            yield from _flatten(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}", v


def _toml_text(value: Any, where: str) -> str:
    """A TOML value as the text `--set` takes (round trip through sim.world.scenario's parser)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)  # any size: math.isfinite would overflow on a huge one
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("nan" if value != value else ("inf" if value > 0 else "-inf"))
    if isinstance(value, str):
        # A TOML basic string (json.dumps is not one: it writes astral characters as surrogate pairs,
        # which TOML refuses, and leaves DEL bare, which TOML forbids).
        return '"' + "".join(f"\\u{ord(c):04x}" if ord(c) < 0x20 or ord(c) == 0x7F else
                             "\\" + c if c in '"\\' else c for c in value) + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_text(v, where) for v in value) + "]"
    raise CampaignError(f"{where}: cannot use a {type(value).__name__} as a --set value")


def expand_runs(spec: CampaignSpec) -> list[RunSpec]:
    """The campaign's runs in a fixed order (scenario, seed, truth draw, memory slots, algorithm),
    so the runs paired against ppcp sit next to each other."""
    runs = []
    for e in spec.scenarios:
        seeds = spec.seeds if spec.seeds is not None else (int(e.raw.get("seed", 0)),)
        for seed in seeds:
            for draw in range(spec.truth_draws + 1):
                for k in spec.memory_slots:
                    for a in spec.algorithms:
                        runs.append(RunSpec(run_id=run_id(e.name, seed, draw, a, k), entry=e, seed=seed,
                                            truth_draw=draw, algorithm=a, memory_slots=k, overrides=spec.overrides))
    return runs


def run_id(scenario: str, seed: int, truth_draw: int, algorithm: str, memory_slots: int) -> str:
    return f"{scenario}/seed{seed}/truth{truth_draw}/{algorithm}/m{memory_slots}"


def algorithm_label(algorithm: str, memory_slots: int) -> str:
    """The results' name of an (algorithm, slots) pair: `ppcp`, `ppcp_m1`, `assumptive`."""
    return algorithm if memory_slots == 0 else f"{algorithm}_m{memory_slots}"


# --------------------------------------------------------------------------
# One run (in a worker)
# --------------------------------------------------------------------------


def build_scenario(run: RunSpec):
    """The run's Scenario: the raw scenario, its [set] overrides, the planner's algorithm and slots,
    the seed, then (truth draw > 0) every site's truth redrawn; exactly `landsite run`'s order."""
    import copy

    from sim.campaign.generate import redraw_truths, truth_seed
    from sim.world.scenario import _apply_override, _blame_by_message, option_text, parse_scenario

    e = run.entry
    raw = copy.deepcopy(e.raw)
    own = (("planner.algorithm", json.dumps(run.algorithm)), ("planner.memory_slots", str(run.memory_slots)))
    for key, text in (*run.overrides, *own):
        try:
            _apply_override(raw, key, text, e.source)
        except ScenarioError as exc:
            # Name the spec's key: `set.KEY` as written there (the algorithm and slots overrides fail only
            # when a [set] key made `planner` something else than a table).
            detail = str(exc).removeprefix(f"{e.source}: ").removeprefix(f"--set {shown(key)}: ")
            blame = f"set.{shown(key)}" if (key, text) in run.overrides else "set.planner"
            raise CampaignError(f"{e.source}: {blame}: {detail}") from None
    raw["seed"] = run.seed
    if run.truth_draw > 0:
        raw = redraw_truths(raw, truth_seed(e.name, run.seed, run.truth_draw))
    try:
        return parse_scenario(raw, source=e.source, base_dir=Path(e.base_dir))
    except Exception as exc:  # noqa: BLE001 - only input errors ([lidar] and [assess] raise their own class)
        if not getattr(exc, "input_error", False):
            raise
        # A bad value that came from the spec's [set] is the spec's fault: name set.KEY, not the scenario's key.
        named = _blame_by_message(str(exc), e.source, raw, dict(run.overrides))
        for key, text in run.overrides if named is not None else ():
            prefix = f"--set {option_text(key, text)}: "
            if str(named).startswith(prefix):
                raise CampaignError(f"{e.source}: set.{shown(key)}: {str(named)[len(prefix):]}") from None
        raise CampaignError(str(exc)) from None


def check_worlds(runs: Iterable[RunSpec], spec_source: str | None = None) -> int:
    """Build each distinct world of `runs` through its routes and planner's problem, as a run would before it
    flies: what fails there for input reasons (a rover that cannot drive from the goal to a site, a structure
    closing every flight path, a climb through a roof) is a CampaignError naming the spec, the scenario
    file and the problem, raised before anything is written. The world geometry and routes depend on the
    scenario with its [set] overrides and, on hills, its seed; not on truth draws (site contents are not on
    the prior map), algorithms or memory slots, so each is built once. Returns how many were built."""
    from sim.mission.routes import landing_problem, plan_routes

    seen: set[tuple[str, int | None]] = set()
    for run in runs:
        try:
            scenario = build_scenario(replace(run, truth_draw=0))
            key = (run.entry.name, scenario.seed if scenario.world.terrain == "hills" else None)
            if key in seen:
                continue
            seen.add(key)
            landing_problem(scenario, plan_routes(scenario))
        except Exception as exc:  # noqa: BLE001 - only input errors; anything else is a bug and raises
            if not getattr(exc, "input_error", False):
                raise
            raise CampaignError(f"{spec_source}: {exc}" if spec_source else str(exc)) from None
    return len(seen)


def run_one(run: RunSpec) -> dict[str, Any] | None:
    """Fly one run; its runs.jsonl line. A run that raises becomes a line with `error`;
    an interrupted one (outcome aborted) gives None: it is missing, not finished."""
    from sim.mission.executive import run_scenario

    wall_start = time.perf_counter()
    line: dict[str, Any] = {"run_id": run.run_id, "scenario": run.entry.name, "source": run.entry.source,
                            "seed": run.seed, "truth_draw": run.truth_draw, "algorithm": run.algorithm,
                            "memory_slots": run.memory_slots}
    try:
        scenario = build_scenario(run)
        line["scenario"] = scenario.name
        if run.keep_dir is not None:
            summary = _run_recorded(scenario, Path(run.keep_dir), run.reuse)
        elif run.reuse:
            from sim.campaign.reuse import fly_reusing

            summary = fly_reusing(scenario)
        else:
            summary = run_scenario(scenario)
    except KeyboardInterrupt:
        return None
    except Exception as exc:  # noqa: BLE001 - recorded per run; the campaign goes on
        if getattr(exc, "run_failure", False):
            raise  # the run folder could not be written (a full disk): the campaign stops, the run is missing
        return line | {"outcome": None, "expected_cost": None, "actual_cost": None, "sim_time_s": None,
                       "wall_time_s": time.perf_counter() - wall_start,
                       "error": f"{type(exc).__name__}: {exc}"}
    if summary["outcome"] == "aborted":
        return None
    from sim.record.recorder import to_jsonable

    return to_jsonable(line | {
        "outcome": summary["outcome"], "expected_cost": summary["expected_cost"],
        "actual_cost": summary["actual_cost"], "sim_time_s": summary["sim_time_s"],
        "wall_time_s": time.perf_counter() - wall_start, "error": summary.get("error"),
        **{k: summary.get(k) for k in EXTRA_SUMMARY_KEYS}})


def _run_recorded(scenario, out: Path, reuse: bool = False) -> dict[str, Any]:
    """As `landsite run --no-video --no-plots --out DIR` does it."""
    from sim.mission.executive import Mission, plan_mission
    from sim.record.recorder import Recorder
    from sim.world.build import build_world

    if reuse:
        from sim.campaign.reuse import prepare

        world, problem, plan, routes = prepare(scenario)
    else:
        world = build_world(scenario, markers=False)  # no video
        problem, plan, routes = plan_mission(scenario, world)
    with Recorder(out, world.model, run_info={"scenario": scenario.name, "seed": scenario.seed,
                                              "source": scenario.source}) as rec:
        summary = Mission(scenario, world, problem, plan, routes, recorder=rec).run()
        rec.finish(summary)
    return summary


def run_chunk(runs: list[RunSpec]) -> list[dict[str, Any]]:
    """Several runs in one task (runs of 1-5 s: fewer round trips); the finished lines."""
    _pin_threads()
    out: list[dict[str, Any]] = []
    for run in runs:
        try:
            line = run_one(run)
        except Exception as exc:  # noqa: BLE001 - only a run folder that cannot be written gets here
            if getattr(exc, "run_failure", False):
                raise ChunkStopped(out, str(exc)) from None
            raise
        if line is None:
            break  # interrupted: the rest of the chunk is missing too
        out.append(line)
    return out


def fly_scenarios(items: list[tuple[int, str, int]]) -> list[tuple[int, dict | None, str | None]]:
    """`landsite regress` on a pool: (index, scenario file, seed) -> (index, summary, error)."""
    from sim.mission.executive import run_scenario
    from sim.world.scenario import load_scenario

    _pin_threads()
    out = []
    for index, source, seed in items:
        try:
            out.append((index, run_scenario(load_scenario(source, seed=seed)), None))
        except Exception as exc:  # noqa: BLE001 - reported as that scenario's failure
            out.append((index, None, f"{type(exc).__name__}: {exc}"))
    return out


# --------------------------------------------------------------------------
# runs.jsonl (read by `sim.record.runfolder.read_runs`, which the HTML pages share)
# --------------------------------------------------------------------------


class RunsWriter:
    """Appends one line per run with a single write on an O_APPEND descriptor."""

    def __init__(self, path: Path):
        from sim.record.recorder import OutputWriteError

        self.path = path
        try:
            self._fd: int | None = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        except OSError as exc:
            raise OutputWriteError(f"{path}: cannot be opened for writing ({exc.strerror or exc})") from None

    def append(self, line: dict) -> None:
        from sim.record.recorder import OutputWriteError

        data = (json.dumps(line, allow_nan=False) + "\n").encode("utf-8")
        end = os.lseek(self._fd, 0, os.SEEK_END)
        try:
            written = os.write(self._fd, data)
            if written != len(data):
                raise OSError(errno.ENOSPC, f"short write, {written} of {len(data)} bytes")
        except OSError as exc:
            # A full disk: do not leave half a line for the next append to glue onto (the parent alone
            # appends, so the file ended at `end`); the lines before stay.
            try:
                os.ftruncate(self._fd, end)
            except OSError:  # not a regular file (a device): nothing to cut, read_runs drops a torn line anyway
                pass
            raise OutputWriteError(f"{self.path}: cannot write ({exc.strerror or exc}); the campaign stopped, "
                                   f"the runs before are kept (run it again to go on)") from None

    def close(self, quiet: bool = False) -> None:
        """Sync and close; a sync that fails (an I/O error, a full disk on a network filesystem) is an
        OutputWriteError, one line and exit 1, unless `quiet` (the campaign is already stopping for
        another reason, which stays the one reported)."""
        from sim.record.recorder import OutputWriteError

        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        try:
            os.fsync(fd)
        except OSError as exc:
            if not quiet:
                raise OutputWriteError(f"{self.path}: cannot be synced to disk ({exc.strerror or exc}); the "
                                       f"campaign stopped, the lines before may not all have reached the disk "
                                       f"(run it again to go on: a missing line is a run flown again)") from None
        finally:
            os.close(fd)


class FolderLock:
    """An exclusive `flock` on DIR/.campaign.lock for as long as a campaign works in DIR, so that a second
    campaign on the same DIR refuses at once (CampaignStopped: one line, exit 1) instead of flying and
    appending the same runs, or cutting the first one's line in progress as torn. The kernel drops the lock
    when its holder ends, however it ends (SIGKILL, a lost machine on a local disk), so a lock file left
    behind never blocks anyone: stale-safe by construction, nothing to clean up. The file holds the holder's
    pid, for the message only. The descriptor is close-on-exec (Python's default), so workers never hold it."""

    def __init__(self, folder: Path):
        import fcntl

        self.path = folder / LOCK_FILE
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise CampaignError(f"output folder {folder}: cannot be written ({exc.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            try:
                holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
            finally:
                os.close(fd)
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise CampaignStopped(f"{self.path}: cannot lock the campaign folder ({exc.strerror})") from None
            who = f" (pid {holder})" if holder.isdigit() else ""
            raise CampaignStopped(f"{folder}: another landsite campaign{who} is running in this folder; "
                                  f"nothing was run or written (wait for it to end, or give another --out)") \
                from None
        self._fd: int | None = fd
        try:  # the pid is for the message only: a full disk must not stop the campaign here
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        except OSError:
            pass

    def release(self) -> None:
        if self._fd is not None:
            fd, self._fd = self._fd, None
            os.close(fd)  # drops the flock; the file stays (removing it would race a campaign opening it)


# --------------------------------------------------------------------------
# Running a campaign
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class CampaignResult:
    report: dict[str, Any]
    lines: tuple[dict, ...]
    plots: tuple[str, ...]


class Progress:
    """`done/total runs, failures, runs per minute, time left` on one stderr line (a new line
    every few seconds when stderr is not a terminal)."""

    def __init__(self, name: str, total: int, already: int, stream=None, every_s: float = 5.0):
        self.name, self.total, self.done, self.failed = name, total, already, 0
        self.already = already
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.every_s = every_s
        self.start = time.monotonic()
        self._shown = -math.inf

    def update(self, lines: list[dict]) -> None:
        self.done += len(lines)
        self.failed += sum(1 for line in lines if line.get("error"))
        self.show()

    def show(self, final: bool = False) -> None:
        now = time.monotonic()
        if not (final or self.tty or now - self._shown >= self.every_s):
            return
        self._shown = now
        ran = self.done - self.already
        elapsed = now - self.start
        rate = ran / elapsed * 60.0 if elapsed > 0 else 0.0
        left = (self.total - self.done) / (rate / 60.0) if rate > 0 else math.inf
        width = 24
        filled = int(width * self.done / max(self.total, 1))
        text = (f"{self.name} [{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} runs, "
                f"{self.failed} failed, {rate:.1f} runs/min, {format_duration(left)} left")
        self.stream.write(("\r" + text + " " if self.tty else text + "\n"))
        if final and self.tty:
            self.stream.write("\n")
        self.stream.flush()


def format_duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    seconds = int(round(seconds))
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}h{m:02d}m" if h else (f"{m}m{s:02d}s" if m else f"{s}s")


def default_runs_per_task(pending: int, workers: int) -> int:
    # Enough tasks to keep every worker busy to the end (4 per worker), at most 4 runs each
    # so a kill loses little.
    return max(1, min(4, pending // max(1, 4 * workers)))


def instance_key(run: RunSpec) -> tuple[str, int]:
    """The instance a run belongs to: its scenario and seed (the truth draws, planners and memory slots of
    one instance share its world geometry and routes, `sim/campaign/reuse.py`)."""
    return (run.entry.name, run.seed)


def chunk_instance(chunk: list[RunSpec]) -> tuple[str, int]:
    return instance_key(chunk[0])


def instance_chunks(runs: list[RunSpec], size: int) -> list[list[RunSpec]]:
    """Tasks of at most `size` runs, each of one instance's runs only, in the runs' order."""
    chunks: list[list[RunSpec]] = []
    for run in runs:
        if chunks and len(chunks[-1]) < size and instance_key(chunks[-1][0]) == instance_key(run):
            chunks[-1].append(run)
        else:
            chunks.append([run])
    return chunks


def run_campaign(spec: CampaignSpec, out_dir: str | Path, workers: int | None = None, dask: str | None = None,
                 keep_runs: bool = False, runs_per_task: int | None = None, plots: bool = True,
                 progress_stream=None, reuse: bool = True) -> CampaignResult:
    """Run every missing run of `spec` into `out_dir`; the report over all of the spec's runs. `reuse`: each
    worker reuses what the runs of one instance share (`sim/campaign/reuse.py`; the same lines either way)."""
    from sim.record.recorder import make_output_folder

    planned = expand_runs(spec)
    runs_path = Path(out_dir) / RUNS_FILE
    # An existing folder is locked at once, so a second campaign on it refuses before any work; a new one
    # once made, after the checks (a campaign that fails them writes nothing, not even the folder).
    lock = FolderLock(Path(out_dir)) if Path(out_dir).is_dir() else None
    try:
        finished = read_runs(runs_path, cut_torn=lock is not None)
        missing = [r for r in planned if r.run_id not in finished]
        # Every world to be flown is built first, so a scenario that fails there is one line and exit 2
        # with nothing written, not a campaign of failed runs.
        check_worlds(missing, spec.source)
        try:
            out = make_output_folder(out_dir)
        except ValueError as exc:
            raise CampaignError(str(exc)) from None
        if lock is None:
            lock = FolderLock(out)
            # Another campaign may have made the folder and stored runs since the first read.
            finished = read_runs(runs_path)
            missing = [r for r in planned if r.run_id not in finished]
        missing = [replace(r, reuse=reuse) for r in missing]
        return _run_locked(spec, planned, finished, missing, out, runs_path, workers, dask, keep_runs,
                           runs_per_task, plots, progress_stream)
    finally:
        if lock is not None:
            lock.release()


def _run_locked(spec: CampaignSpec, planned: list[RunSpec], finished: dict[str, dict], missing: list[RunSpec],
                out: Path, runs_path: Path, workers: int | None, dask: str | None, keep_runs: bool,
                runs_per_task: int | None, plots: bool, progress_stream) -> CampaignResult:
    if keep_runs:
        missing = [replace(r, keep_dir=str(out / RUNS_FOLDER / r.run_id.replace("/", "__")))
                   for r in missing]
    wall_start = time.monotonic()
    executor, startup_s = None, 0.0
    if missing:
        executor = make_pool(workers, dask)
        try:
            writer = RunsWriter(runs_path)
        except BaseException:
            executor.close(kill=True)
            raise
        startup_s = time.monotonic() - wall_start
    progress = Progress(spec.name, len(planned), len(planned) - len(missing), progress_stream)
    if missing:
        size = runs_per_task or default_runs_per_task(len(missing), executor.workers)
        chunks = instance_chunks(missing, size)
        previous_term = _terminate_as_interrupt()
        killed = False

        def store(lines: list[dict]) -> None:
            new = [line for line in lines if line["run_id"] not in finished]  # once each, whatever the executor
            for line in new:
                writer.append(line)
                finished[line["run_id"]] = line
            progress.update(new)

        try:
            progress.show(final=True)
            try:
                for lines in map_chunks(run_chunk, chunks, executor, key=chunk_instance):
                    store(lines)
            except ChunkStopped as stop:  # a run's folder could not be written: keep what finished, stop
                store(stop.lines)
                raise CampaignStopped(f"{stop.message}; the campaign stopped, the runs before are kept in "
                                      f"{runs_path} (run it again to go on)") from None
            except ExecutorLost as lost:
                raise CampaignStopped(f"{lost}; the runs finished before are kept in {runs_path} (run the same "
                                      f"command again to go on)") from None
        except BaseException:
            killed = True
            raise
        finally:
            signal.signal(signal.SIGTERM, previous_term)
            try:
                writer.close(quiet=killed)
            finally:
                executor.close(kill=killed)
        progress.show(final=True)
    wall_s = time.monotonic() - wall_start
    lines = tuple(finished[r.run_id] for r in planned if r.run_id in finished)
    report = summarize(lines, len(planned), spec.name)
    report["wall_time_s"] = wall_s
    report["ran_now"] = len(missing)
    # Throughput once the workers are up (the pool's start-up, spawning and loading kernels, apart).
    report["startup_s"] = startup_s
    report["runs_per_minute"] = len(missing) / (wall_s - startup_s) * 60.0 if missing and wall_s > startup_s else None
    report["executor"] = executor.description if executor else None
    report["out"] = str(out)
    plot_paths = tuple(plot_campaign(lines, out)) if plots and lines else ()
    return CampaignResult(report=report, lines=lines, plots=plot_paths)


def _terminate_as_interrupt():
    def handler(signum, frame):
        raise KeyboardInterrupt("SIGTERM")

    if sys.platform == "win32" or not _in_main_thread():
        return signal.getsignal(signal.SIGTERM)
    return signal.signal(signal.SIGTERM, handler)


def _in_main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


# --------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------


def mean_ci95(values: list[float]) -> tuple[float | None, list[float] | None]:
    """Mean and its two-sided 95 % Student-t confidence interval (None for fewer than 2 values)."""
    import numpy as np

    if not values:
        return None, None
    x = np.asarray(values, dtype=float)
    mean = float(x.mean())
    if len(x) < 2:
        return mean, None
    from scipy.stats import t

    half = float(t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x)))
    return mean, [mean - half, mean + half]


def summarize(lines: Iterable[dict], planned: int, name: str = "") -> dict[str, Any]:
    """The `--json` report: per algorithm outcome counts and costs, paired differences vs ppcp."""
    lines = list(lines)
    by_label: dict[str, list[dict]] = {}
    for line in lines:
        by_label.setdefault(algorithm_label(line["algorithm"], line["memory_slots"]), []).append(line)
    by_algorithm = {}
    for label, group in by_label.items():
        ok = [g for g in group if not g.get("error")]
        complete = [g for g in ok if g["outcome"] in COMPLETE_OUTCOMES]
        actual, ci_actual = mean_ci95([g["actual_cost"] for g in complete])
        expected, ci_expected = mean_ci95([g["expected_cost"] for g in ok if g["expected_cost"] is not None])
        entry = {"runs": len(group), "failed": len(group) - len(ok)}
        entry.update({o: sum(1 for g in ok if g["outcome"] == o) for o in COUNTED_OUTCOMES})
        # Outcomes outside the contract's four (a newer mission may add some) are counted, not dropped.
        other: dict[str, int] = {}
        for g in ok:
            if g["outcome"] not in COUNTED_OUTCOMES:
                other[g["outcome"]] = other.get(g["outcome"], 0) + 1
        entry["other_outcomes"] = other
        entry.update({"mean_actual_cost": actual, "ci95_actual_cost": ci_actual, "cost_runs": len(complete),
                      "mean_expected_cost": expected, "ci95_expected_cost": ci_expected,
                      "mean_sim_time_s": mean_ci95([g["sim_time_s"] for g in ok])[0],
                      "mean_wall_time_s": mean_ci95([g["wall_time_s"] for g in group])[0]})
        by_algorithm[label] = entry
    paired = {}
    # Pairs: the same (scenario, seed, truth draw) flown by ppcp, both missions complete.
    key = lambda g: (g["scenario"], g["seed"], g["truth_draw"])  # noqa: E731
    base = {key(g): g for g in by_label.get(BASELINE, []) if not g.get("error") and g["outcome"] in COMPLETE_OUTCOMES}
    for label, group in by_label.items():
        if label == BASELINE or not base:
            continue
        diffs = [g["actual_cost"] - base[key(g)]["actual_cost"] for g in group
                 if not g.get("error") and g["outcome"] in COMPLETE_OUTCOMES and key(g) in base]
        mean, ci = mean_ci95(diffs)
        exp_diffs = [g["expected_cost"] - base[key(g)]["expected_cost"] for g in group
                     if not g.get("error") and g["expected_cost"] is not None and key(g) in base]
        paired[label] = {"mean_difference": mean, "ci95": ci, "pairs": len(diffs),
                         "mean_expected_difference": mean_ci95(exp_diffs)[0]}
    return {"name": name, "runs": planned, "finished": len(lines),
            "failed": sum(1 for g in lines if g.get("error")), "by_algorithm": by_algorithm, "paired": paired}


def report_campaign_folder(folder: Path) -> str:
    """`landsite report DIR` of a campaign folder: the table of its finished runs (runs.jsonl)."""
    from sim.record.runfolder import RUNS_FILE, read_runs

    lines = list(read_runs(Path(folder) / RUNS_FILE).values())
    return format_report(summarize(lines, planned=len(lines), name=Path(folder).name))


def format_report(report: dict[str, Any]) -> str:
    """The readable table of a campaign report."""
    def num(v, fmt=".1f"):
        return "-" if v is None else format(v, fmt)

    def ci(v):
        return "-" if v is None else f"[{v[0]:.1f}, {v[1]:.1f}]"

    head = ("algorithm", "runs", "landed", "returned", "crashed", "timeout", "other", "failed",
            "flown cost (95% CI)", "expected cost (95% CI)")
    rows = [head]
    for label, a in report["by_algorithm"].items():
        other = ",".join(f"{k} {v}" for k, v in a.get("other_outcomes", {}).items()) or "0"
        rows.append((label, str(a["runs"]), str(a["landed"]), str(a["returned_to_base"]), str(a["crashed"]),
                     str(a["timeout"]), other, str(a["failed"]),
                     f"{num(a['mean_actual_cost'])} {ci(a['ci95_actual_cost'])}",
                     f"{num(a['mean_expected_cost'])} {ci(a['ci95_expected_cost'])}"))
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    out = [f"campaign {report['name']}: {report['finished']}/{report['runs']} runs finished, "
           f"{report['failed']} failed"]
    out += ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows]
    for label, p in report["paired"].items():
        out.append(f"{label} - {BASELINE} flown cost, paired on (scenario, seed, truth): mean "
                   f"{num(p['mean_difference'], '+.1f')} {ci(p['ci95'])} over {p['pairs']} pairs")
    if report.get("runs_per_minute"):
        out.append(f"{report['ran_now']} runs in {report['wall_time_s']:.1f} s wall on {report['executor']}: "
                   f"{report['runs_per_minute']:.1f} runs/min after {report['startup_s']:.1f} s of start-up")
    return "\n".join(out)


def plot_campaign(lines: Iterable[dict], out: Path) -> list[str]:
    """flown_vs_expected.png, cost_distributions.png, outcome_counts.png in `out`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lines = [g for g in lines if not g.get("error")]
    groups: dict[str, list[dict]] = {}
    for g in lines:
        groups.setdefault(algorithm_label(g["algorithm"], g["memory_slots"]), []).append(g)
    paths = []

    fig, ax = plt.subplots(figsize=(6, 5))
    costs: list[float] = []
    for label, gs in groups.items():
        c = [g for g in gs if g["outcome"] in COMPLETE_OUTCOMES]
        ax.scatter([g["expected_cost"] for g in c], [g["actual_cost"] for g in c], s=12, alpha=0.6, label=label)
        costs += [g["expected_cost"] for g in c] + [g["actual_cost"] for g in c]
    if costs:
        # Equal axes around the data: the spread about the diagonal is what matters, not the origin.
        lo, hi = min(costs), max(costs)
        pad = 0.05 * (hi - lo) or 1.0
        ax.plot([lo - pad, hi + pad], [lo - pad, hi + pad], color="grey", lw=0.8, ls="--", label="flown = expected")
        ax.set_xlim(lo - pad, hi + pad)
        ax.set_ylim(lo - pad, hi + pad)
    ax.set_xlabel("planner's expected cost")
    ax.set_ylabel("flown cost")
    ax.set_title("flown vs expected cost per run (landed or returned)")
    ax.legend()
    fig.tight_layout()
    paths.append(_save(fig, out / PLOT_FILES[0]))

    fig, ax = plt.subplots(figsize=(6, 4))
    data = [[g["actual_cost"] for g in gs if g["outcome"] in COMPLETE_OUTCOMES] for gs in groups.values()]
    if any(data):
        ax.boxplot([d if d else [math.nan] for d in data], showmeans=True)
        ax.set_xticks(range(1, len(groups) + 1), list(groups))
    ax.set_ylabel("flown cost")
    ax.set_title("flown cost per algorithm (box: quartiles, triangle: mean)")
    fig.tight_layout()
    paths.append(_save(fig, out / PLOT_FILES[1]))

    fig, ax = plt.subplots(figsize=(6, 4))
    width = 0.8 / max(len(groups), 1)
    outcomes = list(dict.fromkeys([*COUNTED_OUTCOMES, *(g["outcome"] for g in lines)]))
    for j, (label, gs) in enumerate(groups.items()):
        counts = [sum(1 for g in gs if g["outcome"] == o) for o in outcomes]
        ax.bar([i + j * width for i in range(len(outcomes))], counts, width, label=label)
    ax.set_xticks([i + 0.4 - width / 2 for i in range(len(outcomes))], outcomes, fontsize=8)
    ax.set_ylabel("runs")
    ax.set_title("outcomes per algorithm")
    ax.legend()
    fig.tight_layout()
    paths.append(_save(fig, out / PLOT_FILES[2]))
    plt.close("all")
    return paths


def _save(fig, path: Path) -> str:
    from sim.record.recorder import OutputWriteError

    tmp = path.with_name(path.stem + ".tmp.png")
    try:
        fig.savefig(tmp, dpi=110)
        os.replace(tmp, path)
    except OSError as exc:  # a full disk: no half-written plot left behind
        tmp.unlink(missing_ok=True)
        raise OutputWriteError(f"{path}: cannot write ({exc.strerror or exc}); runs.jsonl is whole") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return str(path)
