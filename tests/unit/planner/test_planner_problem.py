import json

import numpy as np
import pytest

from planner.problem import LandingProblem, ProblemError, random_problem

MATRIX = {
    "sites": [
        {"name": "site1", "p_good": 0.6, "sense_cost": 40.0, "land_cost": 100.0, "land2goal_cost": 120.0,
         "quicksense_cost": 0.0, "return2base_cost": 1400.0},
        {"name": "site2", "p_good": 0.3, "sense_cost": 20.0, "land_cost": 60.0, "land2goal_cost": 10.0},
    ],
    "fly_cost": [[0.0, 1400.0, 1300.0], [1390.0, 0.0, 50.0], [1310.0, 55.0, 0.0]],
}
GEOMETRIC = {
    "base": {"xy": [0, 0]},
    "goal": {"xy": [1000, 1000]},
    "land2goal_factor": 5.0,
    "sites": [{"name": "a", "xy": [990, 1012], "p_good": 0.3, "sense_cost": 25.0, "land_cost": 80.0},
              {"name": "b", "xy": [1003, 996], "p_good": 0.9, "sense_cost": 10.0, "land_cost": 50.0,
               "land2goal_cost": 7.0}],
}


def test_matrix_form_and_defaults():
    pr = LandingProblem.from_dict(MATRIX, "m.json")
    assert pr.names == ("site1", "site2")
    assert pr.fly_cost[1, 2] == 50.0 and pr.fly_cost[2, 1] == 55.0
    assert pr.quicksense_cost[1] == 0.0
    assert pr.return2base_cost[1] == 1310.0  # defaults to fly_cost[i + 1][0]
    np.testing.assert_allclose(pr.finish_cost, [220.0, 70.0])


def test_geometric_form():
    pr = LandingProblem.from_dict(GEOMETRIC, "g.json")
    d_a = np.hypot(990, 1012)
    assert pr.fly_cost[0, 1] == pytest.approx(d_a)
    assert pr.fly_cost[1, 2] == pytest.approx(np.hypot(13, 16))
    assert pr.land2goal_cost[0] == pytest.approx(5.0 * np.hypot(10, 12))
    assert pr.land2goal_cost[1] == 7.0  # given explicitly
    assert pr.return2base_cost[0] == pytest.approx(d_a)


def test_round_trip_through_matrix_form():
    pr = LandingProblem.from_dict(GEOMETRIC, "g.json")
    again = LandingProblem.from_dict(json.loads(json.dumps(pr.to_dict())), "rt")
    for field in ("p_good", "sense_cost", "land_cost", "land2goal_cost", "quicksense_cost", "return2base_cost",
                  "fly_cost"):
        np.testing.assert_allclose(getattr(pr, field), getattr(again, field))


def _mutated(change):
    obj = json.loads(json.dumps(MATRIX))
    change(obj)
    return obj


@pytest.mark.parametrize("change, key", [
    (lambda o: o["sites"][0].update(p_good=1.5), "sites[0].p_good"),
    (lambda o: o["sites"][1].update(sense_cost=float("nan")), "sites[1].sense_cost"),
    (lambda o: o["sites"][1].update(land_cost=-1.0), "sites[1].land_cost"),
    (lambda o: o["sites"][0].update(colour="red"), "sites[0].colour"),
    (lambda o: o.update(extra=1), "extra"),
    (lambda o: o["sites"][1].pop("land2goal_cost"), "sites[1].land2goal_cost"),
    (lambda o: o["sites"][1].update(name="site1"), "sites[1].name"),
    (lambda o: o["sites"][1].update(quicksense_cost=30.0), "sites[1].quicksense_cost"),
    (lambda o: o["sites"][1].update(p_good="high"), "sites[1].p_good"),
    (lambda o: o["sites"][1].update(p_good=True), "sites[1].p_good"),
    (lambda o: o.update(fly_cost=[[0.0, 1.0], [1.0, 0.0]]), "fly_cost"),
    (lambda o: o["fly_cost"][2].append(3.0), "fly_cost"),
    (lambda o: o["fly_cost"][1].__setitem__(2, float("inf")), "fly_cost[1][2]"),
    (lambda o: o.update(sites=[]), "sites"),
])
def test_malformed_input_names_file_and_key(change, key):
    with pytest.raises(ProblemError) as err:
        LandingProblem.from_dict(_mutated(change), "bad.json")
    assert str(err.value).startswith(f"bad.json: {key}")
    assert err.value.input_error is True


def test_geometric_errors():
    obj = json.loads(json.dumps(GEOMETRIC))
    obj["sites"][0]["xy"] = [1.0]
    with pytest.raises(ProblemError, match=r"g.json: sites\[0\].xy"):
        LandingProblem.from_dict(obj, "g.json")
    obj = json.loads(json.dumps(GEOMETRIC))
    del obj["land2goal_factor"]
    with pytest.raises(ProblemError, match="g.json: land2goal_factor: missing"):
        LandingProblem.from_dict(obj, "g.json")


def test_load_reports_bad_json(tmp_path):
    path = tmp_path / "p.json"
    path.write_text("{not json")
    with pytest.raises(ProblemError, match="p.json: invalid JSON"):
        LandingProblem.load(path)
    with pytest.raises(ProblemError, match="cannot read"):
        LandingProblem.load(tmp_path / "missing.json")
    path.write_bytes(b"\xff\xfe{}")
    with pytest.raises(ProblemError, match="p.json: not UTF-8"):
        LandingProblem.load(path)


def test_random_problem_follows_the_paper():
    pr = random_problem(15, seed=3)
    assert pr.n_sites == 15
    assert np.all((pr.site_xy >= 950) & (pr.site_xy <= 1050))
    assert np.all((pr.sense_cost >= 10) & (pr.sense_cost <= 100))
    assert np.all((pr.land_cost >= 50) & (pr.land_cost <= 150))
    np.testing.assert_allclose(pr.land2goal_cost, 5 * np.linalg.norm(pr.site_xy - 1000.0, axis=1))
    np.testing.assert_allclose(pr.fly_cost, pr.fly_cost.T)
    assert np.all(pr.quicksense_cost == 0) and pr.clear_preferences
    again = random_problem(15, seed=3)
    np.testing.assert_array_equal(pr.p_good, again.p_good)
    assert not np.array_equal(pr.p_good, random_problem(15, seed=4).p_good)


def test_clear_preferences_flag():
    obj = json.loads(json.dumps(MATRIX))
    obj["sites"][1]["return2base_cost"] = 69.0  # below land + land2goal = 70
    assert not LandingProblem.from_dict(obj).clear_preferences
    assert LandingProblem.from_dict(MATRIX).clear_preferences
