"""`--set KEY=VALUE` overrides (`landsite run SCENARIO --set ...`, a campaign's [set]), fuzzed: keys that
exist, keys that do not, keys of odd shape, and values of every kind, as TOML literals or raw text. The
reader is `parse_set_options` then `load_scenario(path, overrides)`; an error names the file or the
`--set` option. docs/fuzzing.md."""
import tempfile
import tomllib
import warnings
from pathlib import Path

from hypothesis import example, given
from hypothesis import strategies as st

from fuzzing import _paths, check_input_error, files_in, identifiers, nasty_values, to_toml, toml_value
from scenario_docs import REPO_DOCS, revalidate
from sim.world.scenario import load_scenario, parse_set_options

BASES = ("high_probability_clear.toml", "town_block.toml", "demo.toml", "windy_crate.toml")
KNOWN = ("planner.memory_slots", "planner.algorithm", "planner.land2goal_factor", "mission.cruise_speed_mps",
         "mission.clearance_m", "world.size_m", "world.terrain", "world.relief_m", "wind.mean_mps",
         "controller.position.xy_p", "controller.velocity.xy_i", "controller.rate.roll_p", "lidar.range_max_m",
         "assess.max_slope_deg", "rover.enabled", "estimator.position_sigma_m", "expect.outcome", "seed", "name")
ODD = ("", ".", "..", "a..b", "sites", "sites.nosuch.truth", "world.size_m.x", "sites.0.truth", "world.",
       ".world", "controller", "controller.nosuch.gain", "lidar", "a b", "sites..p_good")


def _dotted(doc: dict) -> list[str]:
    """Every dotted key of the document, sites by name as --set names them."""
    out = []
    for path in _paths(doc):
        if path[0] == "sites" and len(path) >= 3 and isinstance(path[1], int):
            name = doc["sites"][path[1]].get("name")
            if isinstance(name, str):
                out.append(".".join(["sites", name, *map(str, path[2:])]))
        elif all(isinstance(p, str) for p in path):
            out.append(".".join(path))
    return out


@st.composite
def overrides(draw) -> tuple[str, list[str]]:
    base = draw(st.sampled_from(BASES))
    doc = REPO_DOCS[base]
    keys = st.one_of(st.sampled_from(KNOWN), st.sampled_from(_dotted(doc)), st.sampled_from(_dotted(doc)),
                     st.sampled_from(ODD),
                     st.lists(identifiers, min_size=1, max_size=3).map(".".join))
    # Plausible values too (numbers in the usual ranges, the enum words), so that overrides are also
    # accepted, and the accepted branch is tried, not only the errors.
    plausible = st.one_of(st.integers(0, 4).map(str), st.floats(0.5, 8).map(repr), st.booleans().map(toml_value),
                          st.sampled_from(['"ppcp"', '"assumptive"', '"hills"', '"flat"', '"landed"', "[40, 40]"]))
    values = st.one_of(plausible, plausible, nasty_values().map(toml_value), st.text(max_size=12),
                       st.sampled_from(["nan", "inf", "-inf", "1e999", "[1,", '"', "'", "{", "true", "0x10",
                                        "1_000", "a\nb", "=", "[]", "{}"]))
    count = draw(st.sampled_from([1, 1, 1, 2, 3]))
    items = draw(st.lists(st.tuples(keys, values).map(lambda kv: f"{kv[0]}={kv[1]}"), min_size=count,
                          max_size=count))
    if draw(st.integers(0, 9)) == 0:
        items.append(draw(st.sampled_from(["novalue", "=1", " =2", ""])))
    return base, items


def set_and_check(base: str, items: list[str]) -> str | None:
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / base
        text = to_toml(REPO_DOCS[base])
        path.write_text(text)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error", RuntimeWarning)
                scenario = load_scenario(path, overrides=parse_set_options(items))
        except Exception as exc:  # noqa: BLE001 - the property says which exceptions are allowed
            msg = check_input_error(exc, path, set_option_ok=True)
        else:
            msg = None
            finite = scenario  # accepted: the overridden document validates again
            from sim.world.scenario import _apply_override

            raw = tomllib.loads(text)
            for key, value in parse_set_options(items).items():
                _apply_override(raw, key, value, str(path))
            revalidate(finite, raw, str(path), path.parent)
        assert files_in(Path(folder)) == {base}
        return msg


# Found by the fuzzer: an option with a line break in its value broke the message's one line; one override
# replacing `sites` by a number made the blame of another (`sites.<name>.<key>`) raise TypeError.
@given(overrides())
@example(("high_probability_clear.toml", ["planner.memory_slots=0\n0"]))
@example(("high_probability_clear.toml", ["sites.sure.p_good=", "sites=nan"]))
def test_set_overrides_are_accepted_and_revalidate_or_are_one_line_naming_the_option_or_file(case):
    set_and_check(*case)
