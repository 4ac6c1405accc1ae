"""Campaign specs (`landsite campaign SPEC.toml`), fuzzed: specs of the documented shape (scenario files,
`[generate]` instances, seed lists and ranges, truth draws, algorithms, memory slots, `[set]`), mutated, and
files that are not TOML. The reader is `sim.experiments.campaign.load_spec`; an accepted spec expands into
its runs, each of which builds a scenario that validates again. docs/fuzzing.md."""
import datetime as dt
import math
import os
import tempfile
import tomllib
import warnings
from pathlib import Path

from hypothesis import example, given
from hypothesis import strategies as st

from fuzzing import REPO, byte_garbage, check_input_error, files_in, mutated, nasty_values, to_toml
from scenario_docs import revalidate
from sim.experiments.campaign import CampaignError, _toml_text, build_scenario, expand_runs, load_spec
from sim.world.scenario import _parse_value

CLEAR = str(REPO / "scenarios" / "regression" / "high_probability_clear.toml")
SPECS = (
    {"name": "files", "scenarios": [CLEAR], "seeds": [1, 2], "truth_draws": 1, "algorithms": ["ppcp", "assumptive"],
     "memory_slots": [0, 1], "set": {"mission.cruise_speed_mps": 8.0, "planner": {"land2goal_factor": 4.0}}},
    {"name": "generated", "generate": {"count": 2, "sites": 3, "seed": 1, "scale": 0.25},
     "seeds": {"from": 0, "count": 3}, "algorithms": ["ppcp"]},
    {"scenarios": CLEAR, "description": "one string", "seeds": {"count": 2}},
)


def load_and_check(data: bytes) -> str | None:
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "spec.toml"
        path.write_bytes(data)
        cwd = os.getcwd()
        os.chdir(folder)  # a relative pattern is looked up in the current folder too: keep it to this one
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error", RuntimeWarning)
                spec = load_spec(path)
        except Exception as exc:  # noqa: BLE001 - the property says which exceptions are allowed
            return check_input_error(exc, path, inner_file_ok=True)
        finally:
            os.chdir(cwd)
            assert files_in(Path(folder)) == {"spec.toml"}
    runs = expand_runs(spec)
    per = len(spec.seeds or [0]) * (spec.truth_draws + 1) * len(spec.algorithms) * len(spec.memory_slots)
    assert len(runs) == len(spec.scenarios) * per and len({r.run_id for r in runs}) == len(runs)
    for run in runs[:: max(1, len(runs) // 4)]:  # a few of them, built as a worker builds them
        scenario = build_scenario(run)
        raw = tomllib.loads(to_toml(run.entry.raw)) if run.truth_draw == 0 else None
        if raw is not None and not run.overrides:
            raw["seed"], raw.setdefault("planner", {})["algorithm"] = run.seed, run.algorithm
            raw["planner"]["memory_slots"] = run.memory_slots
            revalidate(scenario, raw, run.entry.source, Path(run.entry.base_dir))
    return None


spec_texts = mutated(st.sampled_from(SPECS), nasty_values()).map(lambda doc: to_toml(doc).encode("utf-8"))


def _spec(extra: str) -> bytes:
    return f'scenarios = ["{CLEAR}"]\n{extra}\n'.encode()


# Found by the fuzzer: seeds = {count = 2**53} made a tuple of 2**53 seeds (MemoryError, after minutes); a
# [set] key replacing the planner table made the algorithm's override fail with a message naming neither
# the spec nor its key; a huge integer in [set] raised OverflowError.
@given(spec_texts)
@example(_spec("seeds = {count = 9007199254740993}"))
@example(_spec("set = {planner = 0}"))
@example(_spec('set = {"mission.cruise_speed_mps" = 1' + "0" * 400 + "}"))
def test_a_mutated_campaign_spec_is_accepted_and_expands_or_is_one_line_naming_file_and_key(data):
    load_and_check(data)


@given(st.sampled_from(SPECS).flatmap(lambda doc: byte_garbage(to_toml(doc).encode("utf-8"))))
def test_a_campaign_spec_cut_or_garbled_is_one_line_naming_the_file(data):
    load_and_check(data)


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return type(a) is type(b) and a == b


# Found by the fuzzer: a [set] string with a character outside the BMP (an emoji) or DEL reached the run as
# different text, quotes and escapes included (json.dumps is not TOML).
@given(nasty_values().filter(lambda v: not isinstance(v, (dict, dt.date, dt.datetime, dt.time))
                             and "dict" not in repr(type(v))))
@example("😀")
@example("x\x7fy")
def test_a_set_value_reaches_the_run_unchanged(value):
    """A spec's [set] value goes to each run as --set text; parsed back it is the same value."""
    try:
        text = _toml_text(value, "spec: set.k")
    except CampaignError as exc:  # a table or a date inside a list: said on one line
        check_input_error(exc, "spec")
        return
    assert _same(_parse_value(text), value), (value, text)
