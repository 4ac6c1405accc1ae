"""Problem JSON (`landsite plan PROBLEM.json`), fuzzed: both forms of CONTRACTS section 1 (matrix and
geometric), generated and mutated (values of every type, NaN and infinities as JSON's NaN/Infinity, huge
numbers, keys removed or unknown, sites duplicated), and files that are not JSON. The reader is
`planner.problem.LandingProblem.load`; an accepted problem must come back equal from its own `to_dict`.
docs/fuzzing.md."""
import json
import tempfile
import warnings
from pathlib import Path

import numpy as np
from hypothesis import example, given
from hypothesis import strategies as st

from fuzzing import byte_garbage, check_input_error, files_in, json_nasty_values, mutated
from planner.problem import LandingProblem, random_problem

cost = st.floats(0, 2000, allow_nan=False)


@st.composite
def matrix_problems(draw) -> dict:
    n = draw(st.integers(1, 5))
    sites = []
    for i in range(n):
        site = {"name": f"site{i}", "p_good": draw(st.floats(0, 1)), "sense_cost": draw(cost),
                "land_cost": draw(cost), "land2goal_cost": draw(cost)}
        if draw(st.booleans()):
            site["quicksense_cost"] = draw(st.floats(0, 1)) * site["sense_cost"]
        if draw(st.booleans()):
            site["return2base_cost"] = draw(cost)
        sites.append(site)
    fly = [[0.0 if a == b else draw(cost) for b in range(n + 1)] for a in range(n + 1)]
    return {"sites": sites, "fly_cost": fly}


@st.composite
def geometric_problems(draw) -> dict:
    xy = st.tuples(st.floats(-2000, 2000), st.floats(-2000, 2000)).map(list)
    sites = [{"name": f"s{i}", "xy": draw(xy), "p_good": draw(st.floats(0, 1)), "sense_cost": draw(cost),
              "land_cost": draw(cost)} for i in range(draw(st.integers(1, 5)))]
    return {"base": {"xy": draw(xy)}, "goal": {"xy": draw(xy)}, "land2goal_factor": draw(st.floats(0, 10)),
            "sites": sites}


base_problems = st.one_of(matrix_problems(), geometric_problems(),
                          st.integers(1, 6).map(lambda n: random_problem(n, n).to_dict()))
problem_texts = mutated(base_problems, json_nasty_values()).map(lambda doc: json.dumps(doc).encode("utf-8"))


def load_and_check(data: bytes) -> str | None:
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "fuzzed.json"
        path.write_bytes(data)
        try:
            with warnings.catch_warnings():  # a warning is printed, more lines on stderr: part of the property
                warnings.simplefilter("error", RuntimeWarning)
                problem = LandingProblem.load(path)
        except Exception as exc:  # noqa: BLE001 - the property says which exceptions are allowed
            return check_input_error(exc, path)
        finally:
            assert files_in(Path(folder)) == {"fuzzed.json"}
    again = LandingProblem.from_dict(json.loads(json.dumps(problem.to_dict(), allow_nan=False)), source="again")
    assert again.names == problem.names
    for key in ("p_good", "sense_cost", "land_cost", "land2goal_cost", "quicksense_cost", "return2base_cost",
                "fly_cost"):
        a, b = getattr(problem, key), getattr(again, key)
        assert np.isfinite(a).all() and np.array_equal(a, b), key
    return None


def _problem(**site) -> bytes:
    one = {"name": "a", "p_good": 0.5, "sense_cost": 1, "land_cost": 1, "land2goal_cost": 1, **site}
    return json.dumps({"sites": [one], "fly_cost": [[0, 1], [1, 0]]}).encode()


# Found by the fuzzer: a JSON integer too large for a float raised OverflowError (a traceback); costs near
# the float maximum were accepted and `landsite plan` then never returned (its sums overflow to inf); an
# unknown key holding a line break broke the message's one line.
@given(problem_texts)
@example(_problem(p_good=10**309))
@example(_problem(sense_cost=1e308, land_cost=1e308))
@example(_problem(**{"a\nb": 1}))
# Found by the fuzzer: geometric coordinates near the float maximum gave numpy overflow warnings (more lines
# on stderr) and an error naming fly_cost, a key the geometric file does not have.
@example(json.dumps({"base": {"xy": [-1e308, 0]}, "goal": {"xy": [0, 0]}, "land2goal_factor": 1,
                     "sites": [{"name": "a", "xy": [1e308, 0], "p_good": 0.5, "sense_cost": 1,
                                "land_cost": 1}]}).encode())
def test_a_mutated_problem_is_accepted_and_round_trips_or_is_one_line_naming_file_and_key(data):
    load_and_check(data)


@given(st.integers(1, 4).flatmap(lambda n: byte_garbage(json.dumps(random_problem(n, n).to_dict()).encode())))
def test_a_problem_file_cut_or_garbled_is_one_line_naming_the_file(data):
    load_and_check(data)
