"""Scenario TOML (`landsite run SCENARIO.toml`), fuzzed: the repository's scenarios and generated ones,
mutated (values of every type, NaN, infinities, huge numbers, keys removed or unknown, entries duplicated),
and files that are not TOML at all. `sim.world.scenario.load_scenario` is the reader; docs/fuzzing.md."""
import tempfile
import tomllib
import warnings
from pathlib import Path

from hypothesis import example, given
from hypothesis import strategies as st

from fuzzing import byte_garbage, check_input_error, files_in, mutated, nasty_values, to_toml
from scenario_docs import REPO_DOCS, base_docs, revalidate
from sim.world.scenario import load_scenario


def load_and_check(data: bytes) -> str | None:
    """The property for one scenario file: accepted and valid again, or one line naming file and key (its
    message, returned); nothing but the file in its folder afterwards."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "fuzzed.toml"
        path.write_bytes(data)
        try:
            with warnings.catch_warnings():  # a warning is printed, more lines on stderr: part of the property
                warnings.simplefilter("error", RuntimeWarning)
                scenario = load_scenario(path)
        except Exception as exc:  # noqa: BLE001 - the property says which exceptions are allowed
            msg = check_input_error(exc, path)
        else:
            msg = None
            revalidate(scenario, tomllib.loads(data.decode("utf-8")), str(path), path.parent)
        assert files_in(Path(folder)) == {"fuzzed.toml"}
        return msg


scenario_texts = mutated(base_docs(), nasty_values()).map(lambda doc: to_toml(doc).encode("utf-8"))


# Found by the fuzzer: a quick check dearer than the full sense was accepted, and the planner refused it
# only once the world was built and the output folder made.
QUICKSENSE_ABOVE_SENSE = b"""name = "a"
base = {xy = [0.0, 6.0]}
goal = {xy = [0.0, 0.0]}
sites = [{name = "s0", xy = [0.0, 12.0], p_good = 0.5, sense_cost = 0.0, land_cost = 0.0, truth = "clear",
          quicksense_cost = 1.0}]
"""


# Found by the fuzzer: an integer too large for a float raised OverflowError (a traceback), a sense cost
# near the float maximum was accepted (the planner's sums overflow and it never converges), and an
# unknown key holding a line break broke the message's one line.
HUGE_INTEGER = QUICKSENSE_ABOVE_SENSE.replace(b'name = "a"', b'name = "a"\nworld = {relief_m = 1' + b"0" * 400 + b"}")
HUGE_COST = QUICKSENSE_ABOVE_SENSE.replace(b"sense_cost = 0.0", b"sense_cost = 1e300")
KEY_WITH_LINE_BREAK = QUICKSENSE_ABOVE_SENSE.replace(b'name = "a"', b'name = "a"\n"a\\nb" = 1')


@given(scenario_texts)
@example(QUICKSENSE_ABOVE_SENSE)
@example(HUGE_INTEGER)
@example(HUGE_COST)
@example(KEY_WITH_LINE_BREAK)
def test_a_mutated_scenario_is_accepted_and_revalidates_or_is_one_line_naming_file_and_key(data):
    load_and_check(data)


@given(st.sampled_from(sorted(REPO_DOCS)).flatmap(
    lambda name: byte_garbage(to_toml(REPO_DOCS[name]).encode("utf-8"))))
def test_a_scenario_file_cut_or_garbled_is_one_line_naming_the_file(data):
    load_and_check(data)
