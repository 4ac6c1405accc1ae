"""The mission video as a viewer gets it: decode the MP4 and look at it.

A small model of our own (a body flying over a height field) drives the
recorder, so these tests need only MuJoCo; the model has the two cameras a
mission world has, and a variant without them exercises the free-camera
fallback. Run as a script, this file is the run that the kill tests
interrupt: `python test_video.py OUT_DIR FRAMES`.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import av
import mujoco
import numpy as np
import pytest

from sim.recorder import HudState, Recorder, SiteHud
from sim.video import VideoConfig

CAMERAS = """
    <camera name="overview" pos="0 -45 40" xyaxes="1 0 0 0 0.67 0.74"/>
"""
CHASE = '<camera name="chase" mode="trackcom" pos="-5 0 2.5" xyaxes="0 -1 0 0.45 0 0.9"/>'


def toy_model(with_cameras: bool = True) -> mujoco.MjModel:
    xml = f"""
<mujoco>
  <asset>
    <hfield name="terrain" nrow="64" ncol="64" size="30 30 2 0.5"/>
    <texture name="grid" type="2d" builtin="checker" rgb1=".35 .45 .3" rgb2=".45 .55 .4" width="256" height="256"/>
    <material name="ground" texture="grid" texrepeat="16 16"/>
  </asset>
  <worldbody>
    <light pos="0 0 40" dir="0 0 -1" directional="true"/>
    <geom type="hfield" hfield="terrain" material="ground"/>
    <geom name="site_ring" type="cylinder" size="2 0.02" pos="10 10 0.1" rgba="1 0.8 0 1"
          group="4" contype="0" conaffinity="0"/>
    {CAMERAS if with_cameras else ""}
    <body name="quadrotor" pos="0 0 3">
      <freejoint/>
      <geom type="box" size="0.3 0.3 0.06" rgba="0.9 0.3 0.1 1" group="3"/>
      <geom type="cylinder" size="0.15 0.01" pos="0.3 0.3 0.08" rgba="0.9 0.9 0.9 1" group="3"/>
      {CHASE if with_cameras else ""}
    </body>
  </worldbody>
</mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    rows, cols = np.mgrid[0:64, 0:64] / 63.0
    model.hfield_data[:] = (0.5 + 0.25 * np.sin(6 * rows) * np.cos(4 * cols)).ravel()
    return model


def hud_at(t_s: float) -> HudState:
    outcome = "bad" if t_s > 1.0 else "unknown"
    return HudState(phase="cruise" if t_s < 1.0 else "sense", target_site="site1",
                    sites=(SiteHud("site1", 0.6, outcome), SiteHud("site2", 0.4)),
                    expected_cost=300.0, accumulated_cost=40.0 * t_s, message=f"t={t_s:.2f}", title="toy")


def fly(recorder: Recorder, model: mujoco.MjModel, n_frames: int, fps: int, control_hz: int = 60) -> None:
    """Move the body along a circle, sampling telemetry at control rate and
    offering a frame each tick, as the mission does."""
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    for k in range(int(n_frames * control_hz / fps)):
        t = k / control_hz
        data.time = t
        data.qpos[:3] = [8 * np.cos(0.5 * t), 8 * np.sin(0.5 * t), 3 + 0.5 * t]
        mujoco.mj_forward(model, data)
        recorder.telemetry(t, position_m=data.qpos[:3].copy(), motor_thrust_n=np.full(4, 3.7), phase="cruise")
        if k % control_hz == 0:
            recorder.event(t, "tick", k=k)
        if recorder.frame_due(t):
            ground = rng.uniform(-3, 3, size=(400, 2)) + data.qpos[:2]
            points = np.column_stack([ground, np.full(400, 0.6)])
            recorder.frame(data, hud_at(t), scan_points=points)


def decode(path: Path) -> list[np.ndarray]:
    with av.open(str(path)) as container:
        return [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]


def assert_shows_scene(frames: list[np.ndarray], width: int, height: int) -> None:
    assert all(f.shape == (height, width, 3) for f in frames)
    for f in frames[:: max(1, len(frames) // 5)]:
        assert f.mean() > 40, "frame is (nearly) black"
        assert f.std() > 10, "frame is flat: no scene"
    # The body moves and the chase camera tracks it over changing terrain.
    first, last = frames[0].astype(float), frames[-1].astype(float)
    assert np.abs(first - last).mean() > 3.0


@pytest.mark.render
def test_video_decodes_with_expected_frames(tmp_path):
    config = VideoConfig(fps=30)
    model = toy_model()
    with Recorder(tmp_path, model, video=config) as rec:
        fly(rec, model, n_frames=45, fps=30)
        rec.finish({"outcome": "landed"})
    frames = decode(tmp_path / "video.mp4")
    assert len(frames) == 45
    assert_shows_scene(frames, 640, 360)
    assert rec.stats().frames == 45
    with av.open(str(tmp_path / "video.mp4")) as container:
        stream = container.streams.video[0]
        assert stream.codec_context.name == "h264"
        assert float(stream.average_rate) == pytest.approx(30, rel=0.05)


@pytest.mark.render
def test_hd_video_and_free_camera_fallback(tmp_path):
    model = toy_model(with_cameras=False)
    with Recorder(tmp_path, model, video=VideoConfig.hd(fps=15)) as rec:
        fly(rec, model, n_frames=10, fps=15)
        rec.finish({"outcome": "landed"})
    frames = decode(tmp_path / "video.mp4")
    assert len(frames) == 10
    assert_shows_scene(frames, 1280, 720)


@pytest.mark.render
def test_cut_event_swaps_main_view(tmp_path):
    model = toy_model()
    data = mujoco.MjData(model)
    config = VideoConfig(fps=10, cut_duration_s=0.3)
    with Recorder(tmp_path, model, video=config) as rec:
        for k in range(10):
            data.time = k / 10
            data.qpos[:3] = [0, 0, 3]
            mujoco.mj_forward(model, data)
            if k == 5:
                rec.event(data.time, "site_assessed", site="site1", landable=False)
            rec.frame(data, hud_at(data.time))
        rec.finish({"outcome": "landed"})
    frames = [f.astype(float) for f in decode(tmp_path / "video.mp4")]
    before, during, after = frames[4], frames[6], frames[9]
    # Same vehicle pose throughout: only the cut changes the picture.
    assert np.abs(before - during).mean() > 10 * max(np.abs(before - after).mean(), 0.5)


def _start_run(out_dir: Path, frames: int) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, __file__, str(out_dir), str(frames)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_frames(proc: subprocess.Popen, out_dir: Path, n_ticks: int, timeout_s: float = 40.0) -> None:
    deadline = time.monotonic() + timeout_s
    events = out_dir / "events.jsonl"
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read()
        if events.exists() and len(events.read_text().splitlines()) >= n_ticks \
                and (out_dir / "telemetry.npz").exists():
            return
        time.sleep(0.05)
    proc.kill()
    raise AssertionError("the run did not get going")


@pytest.mark.render
@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_interrupted_run_leaves_playable_video_and_logs(tmp_path, signum):
    proc = _start_run(tmp_path, frames=3000)
    _wait_for_frames(proc, tmp_path, n_ticks=3)
    proc.send_signal(signum)
    _, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 130, stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["outcome"] == "aborted"
    assert summary["error"].startswith("KeyboardInterrupt" if signum == signal.SIGINT else "Terminated")
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert events[-1]["kind"] == "recorder_closed"
    ticks = [e for e in events if e["kind"] == "tick"]
    assert len(ticks) >= 3
    telemetry = np.load(tmp_path / "telemetry.npz")
    # The final flush holds every sample up to the interrupt.
    assert telemetry["time_s"][-1] >= ticks[-1]["t_s"]
    assert telemetry["position_m"].shape == (len(telemetry["time_s"]), 3)
    frames = decode(tmp_path / "video.mp4")
    assert 2 * 30 <= len(frames) < 3000
    assert_shows_scene(frames, 640, 360)


@pytest.mark.render
@pytest.mark.slow
def test_killed_run_keeps_finished_fragments(tmp_path):
    proc = _start_run(tmp_path, frames=3000)
    _wait_for_frames(proc, tmp_path, n_ticks=4)
    proc.kill()  # SIGKILL: nothing gets to finalize
    proc.communicate(timeout=30)
    assert not (tmp_path / "summary.json").exists()
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert len([e for e in events if e["kind"] == "tick"]) >= 4
    telemetry = np.load(tmp_path / "telemetry.npz")
    # At most a flush interval (plus the current tick) lost.
    assert telemetry["time_s"][-1] >= events[-1]["t_s"] - 2.0
    frames = decode(tmp_path / "video.mp4")
    assert len(frames) >= 30  # every fragment (1 s each) finished before the kill
    assert_shows_scene(frames, 640, 360)


def _run_until_killed(out_dir: str, n_frames: int) -> int:
    model = toy_model()
    with Recorder(out_dir, model, video=VideoConfig(), run_info={"scenario": "toy"}) as rec:
        fly(rec, model, n_frames=n_frames, fps=30)
        rec.finish({"outcome": "landed"})
    return 0


if __name__ == "__main__":
    try:
        sys.exit(_run_until_killed(sys.argv[1], int(sys.argv[2])))
    except KeyboardInterrupt:
        sys.exit(130)
