"""The mission video as a viewer gets it: decode the MP4 and look at it.

A small model of our own (a body flying over a height field) drives the
recorder, so these tests need only MuJoCo; the model has the two cameras a
mission world has, and a variant without them exercises the free-camera
fallback. Run as a script, this file is the toy run that the SIGKILL test kills:
`python test_video.py OUT_DIR FRAMES`; SIGINT and SIGTERM interrupt the real
`landsite run --video` of the demo.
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

from sim.record.recorder import HudState, Recorder, SiteHud
from sim.record.video import VideoConfig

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
            points = np.column_stack([ground, np.full(400, 1.6)])   # just above the terrain
            recorder.frame(data, hud_at(t), scan_points=points)


def decode(path: Path, truncated_tail_ok: bool = False) -> list[np.ndarray]:
    """Every frame; with truncated_tail_ok, the frames before a cut-off end (as a player shows them)."""
    frames = []
    with av.open(str(path)) as container:
        try:
            for frame in container.decode(video=0):
                frames.append(frame.to_ndarray(format="rgb24"))
        except av.error.InvalidDataError:
            if not truncated_tail_ok:
                raise
    return frames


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
    config = VideoConfig(fps=30, end_card_s=1.0)
    model = toy_model()
    with Recorder(tmp_path, model, video=config) as rec:
        fly(rec, model, n_frames=45, fps=30)
        rec.finish({"outcome": "landed", "landed_site": "site2"})
    frames = decode(tmp_path / "video.mp4")
    assert len(frames) == 45 + 30        # the flight, then one second of end card
    assert_shows_scene(frames[:45], 640, 360)
    assert rec.stats().frames == 45
    # The end card is the last frame with a caption over it, held still.
    card = [f.astype(int) for f in frames[45:]]
    assert np.abs(card[-1] - card[len(card) // 2]).mean() < 1.0   # x264 settles within a few frames
    assert np.abs(card[-1] - frames[44].astype(int)).mean() > 3
    with av.open(str(tmp_path / "video.mp4")) as container:
        stream = container.streams.video[0]
        assert stream.codec_context.name == "h264"
        assert float(stream.average_rate) == pytest.approx(30, rel=0.05)


@pytest.mark.render
def test_hd_video_and_free_camera_fallback(tmp_path):
    model = toy_model(with_cameras=False)
    with Recorder(tmp_path, model, video=VideoConfig.hd(fps=15, end_card_s=0.0)) as rec:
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


REPO = Path(__file__).resolve().parents[2]
LANDSITE = Path(sys.executable).with_name("landsite")


def _start_toy_run(out_dir: Path, frames: int) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, __file__, str(out_dir), str(frames)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_sim_time(proc: subprocess.Popen, out_dir: Path, t_s: float, timeout_s: float = 60.0) -> None:
    """Until telemetry.npz on disk reaches sim time t_s (it is rewritten every wall second)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()[1]
        try:
            with np.load(out_dir / "telemetry.npz") as telemetry:
                if len(telemetry["time_s"]) and telemetry["time_s"][-1] >= t_s:
                    return
        except (FileNotFoundError, ValueError, OSError):
            pass
        time.sleep(0.1)
    proc.kill()
    raise AssertionError(f"the run did not reach {t_s} s of sim time")


@pytest.mark.render
@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_interrupted_mission_leaves_playable_video_and_logs(tmp_path, signum):
    """`landsite run --video` of the demo, interrupted in its first leg."""
    out = tmp_path / "run"
    proc = subprocess.Popen([str(LANDSITE), "run", str(REPO / "scenarios" / "demo.toml"), "--out", str(out),
                             "--video"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    _wait_for_sim_time(proc, out, t_s=2.0)
    proc.send_signal(signum)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "aborted" and summary["scenario"] == "demo"
    assert summary["error"].startswith("KeyboardInterrupt" if signum == signal.SIGINT else "Terminated")
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    assert events[0]["kind"] == "mission_start"
    assert events[-1]["kind"] == "mission_end" and events[-1]["outcome"] == "aborted"
    # An interrupted run still has the whole summary of section 4, up to the interrupt.
    assert {"landed_site", "visited", "sensed", "actual_cost", "plan", "max_tilt_deg"} <= summary.keys()
    telemetry = np.load(out / "telemetry.npz")
    # The final flush holds every sample up to the interrupt.
    assert telemetry["time_s"][-1] == pytest.approx(summary["sim_time_s"], abs=0.05)
    assert telemetry["position_m"].shape == (len(telemetry["time_s"]), 3)
    assert np.isfinite(telemetry["position_m"]).all() and telemetry["phase"][0] != ""
    frames = decode(out / "video.mp4")
    end_card = 2 * 30
    assert len(frames) - end_card == pytest.approx(30 * summary["sim_time_s"], abs=3)
    assert_shows_scene(frames[:-end_card], 640, 360)


@pytest.mark.render
@pytest.mark.slow
def test_killed_run_keeps_finished_fragments(tmp_path):
    proc = _start_toy_run(tmp_path, frames=3000)
    _wait_for_sim_time(proc, tmp_path, t_s=4.0)
    proc.kill()  # SIGKILL: nothing gets to finalize
    proc.communicate(timeout=30)
    assert not (tmp_path / "summary.json").exists()
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert len([e for e in events if e["kind"] == "tick"]) >= 4
    telemetry = np.load(tmp_path / "telemetry.npz")
    # At most a flush interval (1 s wall, about 2.5 s sim here) lost.
    assert telemetry["time_s"][-1] >= events[-1]["t_s"] - 4.0
    # A kill while a fragment is being written leaves its tail cut off.
    frames = decode(tmp_path / "video.mp4", truncated_tail_ok=True)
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


@pytest.mark.render
def test_offscreen_terrain_tiles_are_culled_without_changing_the_picture(monkeypatch):
    import sim.record.video as video

    tiles = "".join(f'<geom type="hfield" hfield="tile" pos="{x} {y} 0" material="ground"/>'
                    for x in (-30, -10, 10, 30) for y in (-30, -10, 10, 30))
    xml = f"""
<mujoco>
  <asset>
    <hfield name="tile" nrow="21" ncol="21" size="10 10 1 0.5"/>
    <texture name="grid" type="2d" builtin="checker" rgb1=".35 .45 .3" rgb2=".45 .55 .4" width="64" height="64"/>
    <material name="ground" texture="grid" texrepeat="4 4"/>
  </asset>
  <worldbody>
    <light pos="0 0 40" dir="0 0 -1" directional="true"/>
    {tiles}
    <body name="quadrotor" pos="-25 -25 3"><freejoint/><geom type="box" size="0.3 0.3 0.06" group="3"/>
      <camera name="chase" mode="trackcom" pos="-5 0 2.5" xyaxes="0 -1 0 0.45 0 0.9"/></body>
  </worldbody>
</mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    model.hfield_data[:] = np.random.default_rng(1).random(model.hfield_data.size) * 0.5
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    config = VideoConfig(inset_scale=0.0)
    renderer = video.SceneRenderer(model, config)
    culled = np.empty((360, 640, 3), np.uint8)
    renderer.render(data, "chase", culled)
    scene = renderer._main_scene
    drawn = sum(scene.geoms[i].type == mujoco.mjtGeom.mjGEOM_HFIELD for i in range(scene.ngeom))
    assert 0 < drawn < 16
    monkeypatch.setattr(video, "_cull_height_fields", lambda scene, aspect: None)
    full = np.empty_like(culled)
    renderer.render(data, "chase", full)
    renderer.close()
    assert culled.std() > 10
    assert np.array_equal(culled, full)


@pytest.mark.render
def test_scan_points_are_drawn_into_the_scene():
    from sim.record.video import SceneRenderer

    model = toy_model()
    data = mujoco.MjData(model)
    data.qpos[:3] = [0, 0, 3]
    mujoco.mj_forward(model, data)
    renderer = SceneRenderer(model, VideoConfig(inset_scale=0.0, max_scan_points=500))
    plain, with_points = (np.empty((360, 640, 3), np.uint8) for _ in range(2))
    renderer.render(data, "chase", plain)
    xy = np.random.default_rng(2).uniform(-2, 2, size=(5000, 2)) + [3.0, 0.0]   # ahead of the vehicle
    points = np.column_stack([xy, np.full(len(xy), 2.2)])   # above the terrain, below the vehicle
    points[::7] = np.nan                                                       # dropouts are skipped
    renderer.render(data, "chase", with_points, scan_points=points)
    scene = renderer._main_scene
    triangles = sum(scene.geoms[i].type == mujoco.mjtGeom.mjGEOM_TRIANGLE for i in range(scene.ngeom))
    assert triangles == 500   # subsampled to the configured maximum
    only_dropouts = np.empty_like(plain)
    renderer.render(data, "chase", only_dropouts, scan_points=np.full((10, 3), np.nan))
    renderer.close()
    assert np.array_equal(only_dropouts, plain)
    changed = np.abs(plain.astype(int) - with_points.astype(int)).sum(axis=2) > 30
    assert changed.mean() > 0.002


@pytest.mark.render
def test_overview_inset_is_a_map_with_the_vehicle_and_its_track():
    from sim.record.video import VEHICLE_MARK_RGB, SceneRenderer

    model = toy_model()
    data = mujoco.MjData(model)
    renderer = SceneRenderer(model, VideoConfig())
    x, y, w, h = renderer.inset_box_px
    frame = np.empty((360, 640, 3), np.uint8)
    dots = []
    for k, position in enumerate(([0, 0, 3], [6, 6, 3], [10, 10, 3])):
        data.time = k
        data.qpos[:3] = position
        mujoco.mj_forward(model, data)
        renderer.render(data, "chase", frame)
        inset = frame[y:y + h, x:x + w].astype(int)
        dot = np.argwhere(np.abs(inset - VEHICLE_MARK_RGB).sum(axis=2) < 60)
        assert len(dot) > 0, "no vehicle dot on the map"
        dots.append(dot.mean(axis=0))
    renderer.close()
    # The dot moves on the map, and the track behind it is drawn.
    assert np.linalg.norm(dots[1] - dots[0]) > 2 and np.linalg.norm(dots[2] - dots[1]) > 2
    assert (np.abs(inset - [40, 90, 255]).sum(axis=2) < 60).sum() > 5


@pytest.mark.render
def test_sites_with_positions_are_marked_on_the_map_in_outcome_colours(tmp_path):
    from sim.record.video import OUTCOME_COLORS_RGB

    model = toy_model()
    data = mujoco.MjData(model)
    data.qpos[:3] = [0, 0, 3]
    mujoco.mj_forward(model, data)
    config = VideoConfig(end_card_s=0.0, crf=10)
    colours = {}
    for outcome in ("bad", "good"):
        out = tmp_path / outcome
        with Recorder(out, model, video=config) as rec:
            hud = HudState(phase="sense", target_site=None,
                           sites=(SiteHud("site1", 0.6, outcome, position_m=(10.0, 10.0, 0.1)),))
            rec.frame(data, hud)
            rec.finish({"outcome": "landed"})
        x, y, w, h = rec._video._renderer.inset_box_px
        colours[outcome] = decode(out / "video.mp4")[0][y:y + h, x:x + w].astype(int)
    def count(inset, outcome):
        return int((np.abs(inset - OUTCOME_COLORS_RGB[outcome]).sum(axis=2) < 60).sum())

    # The ring takes the outcome's colour.
    assert count(colours["good"], "good") > count(colours["bad"], "good") + 10
    assert count(colours["bad"], "bad") > count(colours["good"], "bad") + 10


@pytest.mark.render
def test_encoder_failure_ends_the_run_with_summary_and_logs(tmp_path):
    model = toy_model()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with pytest.raises(RuntimeError, match="video encoder failed"):
        with Recorder(tmp_path, model, video=VideoConfig()) as rec:
            rec.telemetry(0.0, position_m=[0.0, 0.0, 3.0])
            rec.frame(data, hud_at(0.0))
            # Make the encoder thread fail (as a full disk would): it is handed a frame it cannot encode.
            rec._video._encoder._work.put((None, 1))
            for k in range(1, 30):
                data.time = k / 30
                rec.frame(data, hud_at(data.time))
            rec.finish({"outcome": "landed"})   # not reached: a frame raised
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["outcome"] == "aborted" and "video encoder failed" in summary["error"]
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert events[-1]["kind"] == "recorder_closed"
    assert np.load(tmp_path / "telemetry.npz")["time_s"].tolist() == [0.0]
