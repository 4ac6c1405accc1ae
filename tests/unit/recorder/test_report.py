"""`landsite report DIR`."""
from __future__ import annotations

import json

from sim.cli.main import main
from sim.record.recorder import Recorder


def test_report_of_finished_run(finished_run, capsys):
    assert main(["report", str(finished_run)]) == 0
    out = capsys.readouterr().out
    assert "outcome    landed at site2" in out
    assert "site1 (bad, truth blocked) -> site2 (good, truth clear)" in out
    assert "262.5 spent vs 250.0 expected (+5.0 %)" in out
    assert "site1: not landable (step 0.4 m)" in out
    assert "policy     site1? land site1 : (site2? land site2 : (site3? land site3 : (return to base)))" in out
    assert "scenario   demo (seed 7)" in out
    assert "telemetry  2000 samples" in out
    assert "summary.json" in out and "telemetry.npz" in out


def test_report_of_interrupted_run_exits_1(tmp_path, demo_scenario, fly_script, capsys):
    scenario, geometry = demo_scenario
    try:
        with Recorder(tmp_path) as rec:
            fly_script(rec, scenario, geometry.terrain, until_s=10.0)
            raise KeyboardInterrupt
    except KeyboardInterrupt:
        pass
    assert main(["report", str(tmp_path)]) == 1
    captured = capsys.readouterr()
    assert "aborted" in captured.out and "recorder_closed" in captured.out
    assert "did not finish" in captured.err


def test_report_of_killed_run_without_summary(tmp_path, capsys):
    (tmp_path / "events.jsonl").write_text(json.dumps({"t_s": 1.0, "kind": "mission_start"}) + "\n{\"t_s\": 2")
    assert main(["report", str(tmp_path)]) == 1
    assert "INCOMPLETE" in capsys.readouterr().out


def test_report_bad_folders_exit_2(tmp_path, capsys):
    assert main(["report", str(tmp_path / "missing")]) == 2
    assert "no such folder" in capsys.readouterr().err
    assert main(["report", str(tmp_path)]) == 2
    assert "not a run folder" in capsys.readouterr().err
    (tmp_path / "summary.json").write_text("{oops")
    assert main(["report", str(tmp_path)]) == 2
    assert "summary.json: not JSON" in capsys.readouterr().err
    (tmp_path / "summary.json").write_bytes(b"\xff\xfe{}")
    assert main(["report", str(tmp_path)]) == 2
    assert "summary.json: not UTF-8" in capsys.readouterr().err


def test_report_lists_the_replans_and_the_unmapped_structures(tmp_path, capsys):
    summary = {"scenario": "switch", "seed": 1, "outcome": "landed", "landed_site": "site2", "replans": 2,
               "policy_replans": 1, "max_replan_time_s": 0.0123,
               "unmapped": [{"name": "new_block", "first_seen_s": 20.2, "min_clearance_m": 5.46},
                            {"name": "shed", "first_seen_s": None, "min_clearance_m": 30.0}]}
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    events = [{"t_s": 0.0, "kind": "mission_start", "sites": ["site1", "site2"]},
              {"t_s": 20.2, "kind": "replan", "scope": "leg", "old_length_m": 62.2, "new_length_m": 61.4,
               "planning_time_s": 0.006, "target_site": "site1"},
              {"t_s": 23.1, "kind": "replan", "scope": "policy", "old_length_m": 61.4, "new_length_m": 15.4,
               "planning_time_s": 0.0123, "target_site": "site1",
               "policy": {"fly_to": 1, "if_good": {"land": 1}, "if_bad": {"return_to_base": True}}},
              {"t_s": 24.0, "kind": "replan", "scope": "leg", "old_length_m": 10.0, "new_length_m": None,
               "planning_time_s": 0.002, "target_site": "site2", "reason": "no free path"}]
    (tmp_path / "events.jsonl").write_text("".join(json.dumps(e) + "\n" for e in events))
    main(["report", str(tmp_path)])
    out = capsys.readouterr().out
    assert "replans    2 of the leg, 1 of the policy, longest 12.3 ms" in out
    assert "replan     20.2 s leg, to site1: 62.2 m left -> 61.4 m in 6.0 ms" in out
    assert "new policy site2? land site2 : (return to base)" in out
    assert "-> no path in 2.0 ms (no free path)" in out
    assert "unmapped   new_block: first seen at 20.2 s, closest approach 5.46 m" in out
    assert "unmapped   shed: never seen" in out
