import pytest

from planner.policy import (FlyTo, Land, PolicyError, ReturnToBase, expected_cost, format_policy, plot_policy,
                            policy_from_dict, policy_to_dict, rollout)

TREE = FlyTo(0, Land(0), FlyTo(1, Land(1), ReturnToBase()))


def test_json_round_trip():
    obj = policy_to_dict(TREE)
    assert obj == {"fly_to": 0, "if_good": {"land": 0},
                   "if_bad": {"fly_to": 1, "if_good": {"land": 1}, "if_bad": {"return_to_base": True}}}
    assert policy_from_dict(obj, 2) == TREE
    with pytest.raises(PolicyError, match="policy.if_bad.fly_to"):
        policy_from_dict({"fly_to": 0, "if_good": {"land": 0}, "if_bad": {"fly_to": 5, "if_good": {"land": 5},
                                                                           "if_bad": {"land": 5}}}, 2)
    with pytest.raises(PolicyError):
        policy_from_dict({"hover": 1})


def test_expected_cost_by_hand(example):
    # 0.5 (10 + 2 + 5) + 0.5 (12 + 0.5 (8 + 7) + 0.5 (8 + 30)) = 8.5 + 0.5 * 38.5
    assert expected_cost(example, TREE) == pytest.approx(27.75)


def test_rollouts(example):
    r = rollout(example, TREE, [False, True])
    assert r.cost == pytest.approx(10 + 2 + 6 + 2 + 7) and r.visited == (0, 1) and r.landed_site == 1
    r = rollout(example, TREE, [False, False])
    assert r.cost == pytest.approx(10 + 2 + 6 + 2 + 30) and r.landed_site is None


def test_resensed_site_repeats_its_outcome_and_remembered_landing(example):
    # Sense 0, go to 1, come back and sense 0 again: the second sensing of 0 is certain.
    tree = FlyTo(0, FlyTo(1, Land(1), FlyTo(0, Land(0), ReturnToBase())), FlyTo(1, Land(1), ReturnToBase()))
    good0 = 10 + 2 + 0.5 * (6 + 2 + 7) + 0.5 * (6 + 2 + 6 + 2 + 5)
    bad0 = 10 + 2 + 6 + 2 + 0.5 * 7 + 0.5 * 30
    assert expected_cost(example, tree) == pytest.approx(0.5 * good0 + 0.5 * bad0)
    remembered = FlyTo(0, FlyTo(1, Land(1), Land(0)), FlyTo(1, Land(1), ReturnToBase()))
    good0 = 12 + 0.5 * (8 + 7) + 0.5 * (8 + 6 + 0 + 5)
    assert expected_cost(example, remembered) == pytest.approx(0.5 * good0 + 0.5 * bad0)


def test_infeasible_trees_are_rejected(example):
    with pytest.raises(PolicyError, match="not known good"):
        expected_cost(example, FlyTo(0, Land(1), ReturnToBase()))
    with pytest.raises(PolicyError, match="every site is known bad"):
        expected_cost(example, FlyTo(0, Land(0), ReturnToBase()))


def test_text_and_png(example, tmp_path):
    text = format_policy(example, TREE)
    assert text.splitlines()[0].startswith("fly to site1 and sense")
    assert "good: land at site1" in text and "bad:  return to base (cost 30.0)" in text
    out = tmp_path / "tree.png"
    plot_policy(example, TREE, out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
