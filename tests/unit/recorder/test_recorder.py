"""Recorder files without video: events, telemetry, summary, interruption."""
from __future__ import annotations

import json
import math
import os
import signal

import numpy as np
import pytest

from sim.record.recorder import OutputFolderError, Recorder, RecorderError, Terminated, to_jsonable


def read_events(out_dir):
    return [json.loads(line) for line in (out_dir / "events.jsonl").read_text().splitlines()]


def sample(rec, t, phase="cruise"):
    rec.telemetry(t, position_m=[t, 0.0, 5.0], attitude_quat=[1.0, 0.0, 0.0, 0.0], phase=phase)


def test_events_are_on_disk_as_soon_as_written(tmp_path):
    with Recorder(tmp_path) as rec:
        rec.event(0.5, "phase", phase="takeoff", target_site=None)
        # Read while the run is still open: the line is flushed.
        assert read_events(tmp_path) == [{"t_s": 0.5, "kind": "phase", "phase": "takeoff", "target_site": None}]
        rec.event(1.0, "site_assessed", site="s1", metrics={"step_m": np.float32(0.25)}, xy=np.array([1.0, 2.0]))
        assert read_events(tmp_path)[1]["metrics"]["step_m"] == pytest.approx(0.25)
        assert read_events(tmp_path)[1]["xy"] == [1.0, 2.0]
        rec.finish({"outcome": "landed"})


def test_telemetry_written_periodically_and_at_finish(tmp_path):
    with Recorder(tmp_path, telemetry_flush_s=0.0) as rec:
        sample(rec, 0.0)
        sample(rec, 0.01, phase="sense")
        on_disk = np.load(tmp_path / "telemetry.npz")
        assert on_disk["time_s"].tolist() == [0.0, 0.01]
        rec.telemetry_flush_s = 3600.0
        for k in range(2, 3000):   # grows past the initial capacity
            sample(rec, k * 0.01)
        assert len(np.load(tmp_path / "telemetry.npz")["time_s"]) == 2
        rec.finish({"outcome": "landed"})
    t = np.load(tmp_path / "telemetry.npz")
    assert set(t.files) == {"time_s", "position_m", "attitude_quat", "phase"}
    assert t["position_m"].shape == (3000, 3) and t["attitude_quat"].shape == (3000, 4)
    assert t["position_m"][-1, 0] == pytest.approx(29.99)
    assert t["phase"].dtype.kind == "U" and t["phase"][1] == "sense"
    assert not list(tmp_path.glob("*.tmp"))


def test_telemetry_fields_must_not_change(tmp_path):
    with Recorder(tmp_path) as rec:
        sample(rec, 0.0)
        with pytest.raises(RecorderError, match="missing.*attitude_quat"):
            rec.telemetry(0.1, position_m=[0, 0, 0], phase="x")
        with pytest.raises(RecorderError, match="shape"):
            rec.telemetry(0.1, position_m=[0, 0], attitude_quat=[1, 0, 0, 0], phase="x")
        rec.finish({"outcome": "landed"})


def test_summary_is_written_last_with_run_info(tmp_path):
    with Recorder(tmp_path, run_info={"scenario": "demo", "seed": 3}) as rec:
        rec.event(0.0, "mission_start")
        assert not (tmp_path / "summary.json").exists()
        path = rec.finish({"outcome": "landed", "landed_site": "s2", "touchdown_error_m": float("nan")})
        with pytest.raises(RecorderError, match="twice"):
            rec.finish({"outcome": "landed"})
    summary = json.loads(path.read_text())
    assert summary["scenario"] == "demo" and summary["seed"] == 3 and summary["outcome"] == "landed"
    assert summary["touchdown_error_m"] is None      # NaN is not JSON
    assert summary["wall_time_s"] >= 0
    # finish closed the event log: the recorder added nothing after the mission's events.
    assert [e["kind"] for e in read_events(tmp_path)] == ["mission_start"]


def test_exception_leaves_aborted_summary_and_complete_logs(tmp_path):
    with pytest.raises(ZeroDivisionError):
        with Recorder(tmp_path, run_info={"scenario": "demo"}) as rec:
            sample(rec, 0.0)
            sample(rec, 2.5)
            1 / 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["outcome"] == "aborted" and summary["scenario"] == "demo"
    assert summary["error"].startswith("ZeroDivisionError")
    assert summary["sim_time_s"] == 2.5
    assert read_events(tmp_path)[-1]["kind"] == "recorder_closed"
    assert np.load(tmp_path / "telemetry.npz")["time_s"].tolist() == [0.0, 2.5]


def test_sigterm_becomes_terminated_and_handlers_are_restored(tmp_path):
    before = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    with pytest.raises(Terminated):
        with Recorder(tmp_path) as rec:
            sample(rec, 1.0)
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(10**7):  # the handler runs between bytecodes
                pass
    assert issubclass(Terminated, KeyboardInterrupt)
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == before
    assert json.loads((tmp_path / "summary.json").read_text())["error"].startswith("Terminated")


def test_no_video_means_no_frames(tmp_path):
    with Recorder(tmp_path) as rec:
        assert not rec.frame_due(0.0)
        assert rec.stats().frames == 0
        rec.finish({"outcome": "landed"})
    assert not (tmp_path / "video.mp4").exists()


def test_previous_run_files_are_replaced(tmp_path):
    (tmp_path / "summary.json").write_text("{}")
    (tmp_path / "events.jsonl").write_text('{"kind": "old"}\n')
    (tmp_path / "video.mp4").write_bytes(b"old")
    with Recorder(tmp_path) as rec:
        assert not (tmp_path / "summary.json").exists()
        assert not (tmp_path / "video.mp4").exists()
        assert read_events(tmp_path) == []
        rec.finish({"outcome": "landed"})


def test_to_jsonable():
    assert to_jsonable({"a": np.int64(3), "b": (1.5, math.inf), 4: np.zeros(2, np.float32)}) == \
        {"a": 3, "b": [1.5, None], "4": [0.0, 0.0]}
    with pytest.raises(RecorderError, match="object"):
        to_jsonable(object())


def test_output_folder_that_cannot_be_made_is_an_input_error(tmp_path):
    in_the_way = tmp_path / "a_file"
    in_the_way.write_text("")
    with pytest.raises(OutputFolderError, match=f"output folder {in_the_way}: cannot be created") as err:
        Recorder(in_the_way)
    assert err.value.input_error


def test_a_relative_output_folder_keeps_sweeps_inside_it(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with Recorder("runs/rel") as rec:
        path = rec.sweep(1.0, "site1", [(0.0, np.zeros((4, 3)), np.zeros(3))])
        rec.finish({"outcome": "landed"})
    assert path == tmp_path / "runs" / "rel" / "sweeps" / "sweep_000_site1.npz"
    assert np.load(path)["points_m"].shape == (4, 3)
