"""Mission video: offscreen MuJoCo rendering, an OpenCV HUD, H.264 encoding.

Three parts, used in this order for every frame by `sim.record.recorder.Recorder`:

- `SceneRenderer` draws the main view (chase camera, or a cut to a bird's
  view at key moments) and, at a lower rate, an overview inset into one
  offscreen framebuffer, with shadows, reflections and multisampling off and
  off-screen terrain tiles culled, and draws the current lidar sweep as small
  camera-facing triangles (a third of the cost of boxes in the renderer), and
  the planned path of each leg flown so far as line geoms. The ceiling of an
  indoor world (geomgroup 5) is never drawn: it would hide the vehicle.
- `draw_hud` writes sim time, phase, target site, each site's prior and
  perceived outcome, and expected vs accumulated cost onto the image.
- `VideoEncoder` encodes in a background thread with PyAV/libx264 (PyAV
  releases the GIL while encoding), so encoding overlaps the rendering of the
  next frame. The MP4 is fragmented with a keyframe each second: a player can
  read every finished fragment even when the process died without closing it.

`MUJOCO_GL=egl` must be set before mujoco is first imported.
"""
from __future__ import annotations

import math
import os
import queue
import threading
import time
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import cv2
import mujoco
import numpy as np

from sim.physics.vehicle import ROOT_BODY, VEHICLE_GEOMGROUP
from sim.world.build import CEILING_GROUP, MARKER_GROUP

AIRSPACE_HEIGHT_M = 10.0   # the overview frames the markers and this much air above them

VEHICLE_MARK_RGB = (255, 170, 0)   # the vehicle on the overview map; outcome colours are for sites
FLOWN_TRACK_RGB = (40, 90, 255)
PLANNED_PATH_RGB = (255, 60, 230)  # magenta: apart from the blue track, the orange vehicle and the site colours
# Planned-path segments added to the main scene per frame: each is a geom of the
# scene's fixed budget, so long polylines are subsampled to fit.
MAX_PATH_SEGMENTS = 200
PATH_WIDTH_PX = 2.0                # line width of the planned paths in the 3D view, at 360 px frame height
OUTCOME_COLORS_RGB = {
    "unknown": (170, 170, 170),
    "good": (70, 220, 90),
    "bad": (240, 70, 60),
}


class VideoError(ValueError):
    """Bad video configuration (resolution, frame rate, codec settings)."""

    input_error = True


@dataclass(frozen=True)
class VideoConfig:
    """How the mission video looks and is encoded.

    Frames are spaced 1/fps in sim time, so the video plays at real-time speed.
    """

    width_px: int = 640
    height_px: int = 360
    fps: int = 30
    crf: int = 26                      # x264 constant rate factor; lower = better, bigger
    preset: str = "veryfast"           # x264 speed preset
    chase_camera: str = "chase"
    overview_camera: str = "auto"      # "auto" frames the markers (sites, base, goal); else a model camera name
    inset_scale: float = 0.3           # inset width as a fraction of the frame width
    inset_fps: float = 5.0             # the inset is redrawn this often (sim time)
    cut_events: tuple[str, ...] = ("sense_start", "site_assessed", "touchdown")
    cut_duration_s: float = 2.5        # sim seconds the cut view stays the main view after a cut event
    cut_view: str = "bird"             # "bird" (steep view down on the vehicle) or "overview"
    bird_distance_m: float = 14.0      # the bird view tracks the vehicle from this far, this steeply
    bird_elevation_deg: float = -60.0
    end_card_s: float = 2.0            # the last frame held, captioned with the outcome
    max_scan_points: int = 600         # lidar points drawn per frame (subsampled evenly)
    scan_point_size_m: float = 0.12
    scan_color_span_m: float = 0.4     # points this high above the ground are drawn yellow, the ground blue
    filename: str = "video.mp4"
    poster_filename: str = "poster.png"   # the decisive moment as a still (VideoWriter), beside the video

    def __post_init__(self) -> None:
        if self.width_px % 2 or self.height_px % 2 or not (64 <= self.width_px <= 3840) \
                or not (64 <= self.height_px <= 2160):
            raise VideoError(f"video size {self.width_px}x{self.height_px}: need even sizes in 64..3840 x 64..2160")
        if not (1 <= self.fps <= 120):
            raise VideoError(f"video fps {self.fps}: need 1..120")
        if not (0 <= self.crf <= 51):
            raise VideoError(f"video crf {self.crf}: need 0..51")
        if not (0.0 <= self.inset_scale <= 0.5):
            raise VideoError(f"video inset_scale {self.inset_scale}: need 0..0.5")
        if self.cut_view not in ("bird", "overview"):
            raise VideoError(f"video cut_view {self.cut_view!r}: need 'bird' or 'overview'")
        if not (0.0 < self.inset_fps <= self.fps):
            raise VideoError(f"video inset_fps {self.inset_fps}: need 0 < inset_fps <= fps")
        if self.cut_duration_s < 0 or self.end_card_s < 0 or self.max_scan_points < 0 \
                or self.scan_point_size_m <= 0 or self.scan_color_span_m <= 0:
            raise VideoError("video cut_duration_s, end_card_s, max_scan_points must be >= 0, "
                             "scan_point_size_m and scan_color_span_m > 0")

    @classmethod
    def hd(cls, **overrides) -> "VideoConfig":
        """1280x720 at 30 fps."""
        return cls(**({"width_px": 1280, "height_px": 720} | overrides))

    @classmethod
    def from_options(cls, size: str | None = None, fps: int | None = None) -> "VideoConfig":
        """From command-line text: size "WIDTHxHEIGHT" (e.g. "1280x720"), frames per second."""
        changes: dict = {} if fps is None else {"fps": int(fps)}
        if size is not None:
            try:
                width, height = (int(v) for v in size.lower().split("x"))
            except ValueError:
                raise VideoError(f"video size {size!r}: expected WIDTHxHEIGHT, e.g. 1280x720") from None
            changes |= {"width_px": width, "height_px": height}
        return cls(**changes)


@dataclass(frozen=True)
class SiteHud:
    """One candidate site as the HUD shows it."""

    name: str
    p_good: float                      # planner prior
    outcome: str = "unknown"           # perceived: "unknown" | "good" | "bad"
    position_m: tuple[float, float, float] | None = None   # site centre on the ground, for the overview map

    def __post_init__(self) -> None:
        if self.outcome not in OUTCOME_COLORS_RGB:
            raise ValueError(f"SiteHud {self.name}: outcome {self.outcome!r} not in {tuple(OUTCOME_COLORS_RGB)}")


# Cells the flight mapped occupied that the prior map lacked (issue 29): cyan (the planned paths are magenta),
# big enough to show through the face of the structure whose cells they are (their centres lie inside it).
LEARNED_CELL_RGBA = (0.1, 0.85, 0.95, 1.0)
LEARNED_CELL_SIZE_M = 0.8


@dataclass(frozen=True)
class HudState:
    """What the mission tells the viewer, besides the sim time."""

    phase: str
    target_site: str | None
    sites: tuple[SiteHud, ...] = ()
    expected_cost: float = float("nan")
    accumulated_cost: float = 0.0
    message: str = ""
    title: str = ""
    planned_paths_m: tuple[np.ndarray, ...] = ()   # (k, 3) planned polylines of the legs flown so far
    learned_cells_m: np.ndarray | None = None       # (k, 3) centres of cells the flight mapped occupied, not on the prior map


# ---------------------------------------------------------------- rendering


def _named_camera(model: mujoco.MjModel, name: str) -> mujoco.MjvCamera | None:
    cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
    if cam_id < 0:
        return None
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
    cam.fixedcamid = cam_id
    return cam


def _tracking_camera(model: mujoco.MjModel, distance_m: float, elevation_deg: float,
                     azimuth_deg: float) -> mujoco.MjvCamera:
    body_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ROOT_BODY)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    cam.trackbodyid = body_id if body_id >= 0 else min(1, model.nbody - 1)
    cam.distance, cam.elevation, cam.azimuth = distance_m, elevation_deg, azimuth_deg
    return cam


def _azimuth_deg(data: mujoco.MjData, cam: mujoco.MjvCamera) -> float:
    """Horizontal viewing direction of a camera, as a free camera's azimuth."""
    if cam.type == mujoco.mjtCamera.mjCAMERA_FIXED:
        forward = -data.cam_xmat[cam.fixedcamid].reshape(3, 3)[:, 2]
        return math.degrees(math.atan2(forward[1], forward[0]))
    return float(cam.azimuth)


def _framing_camera(model: mujoco.MjModel, data: mujoco.MjData, azimuth_deg: float, aspect: float,
                    elevation_deg: float = -70.0) -> mujoco.MjvCamera | None:
    """A free camera that frames the mission area: the marker geoms (site
    rings, base pad, goal flag) and the vehicle. None without markers."""
    markers = np.flatnonzero(model.geom_group == MARKER_GROUP)
    if markers.size == 0:
        return None
    body_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ROOT_BODY)
    ground = np.vstack([data.geom_xpos[markers]] + ([data.xpos[body_id][None]] if body_id >= 0 else []))
    points = np.vstack([ground, ground + [0.0, 0.0, AIRSPACE_HEIGHT_M]])   # and the air the vehicle flies in
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    forward = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    right = np.array([math.sin(az), -math.cos(az), 0.0])
    up = np.cross(right, forward)
    lookat = 0.5 * (points.min(axis=0) + points.max(axis=0))
    tan_y = 0.85 * math.tan(math.radians(model.vis.global_.fovy) / 2.0)   # 15 % border
    tan_x = tan_y * aspect

    def projected(distance_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        v = points - (lookat - distance_m * forward)
        depth = v @ forward
        return depth, (v @ right) / np.maximum(depth, 1e-6), (v @ up) / np.maximum(depth, 1e-6)

    def fits(distance_m: float) -> bool:
        depth, x, y = projected(distance_m)
        return bool(np.all(depth > 0.1) and np.all(np.abs(x) <= tan_x) and np.all(np.abs(y) <= tan_y))

    def fitted_distance() -> float:
        near, far = 1.0, 10.0 * (float(np.ptp(points, axis=0).max()) + 10.0)
        for _ in range(30):   # bisection: fitting is monotonic in the distance
            mid = 0.5 * (near + far)
            near, far = (near, mid) if fits(mid) else (mid, far)
        return far

    # Perspective pushes the near side further off-centre: recentre the image once, then refit.
    distance_m = fitted_distance()
    _, x, y = projected(distance_m)
    lookat = lookat + distance_m * (0.5 * (x.max() + x.min()) * right + 0.5 * (y.max() + y.min()) * up)
    distance_m = fitted_distance()
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = lookat
    cam.distance = distance_m
    cam.azimuth, cam.elevation = azimuth_deg, elevation_deg
    return cam


def _whole_model_camera(model: mujoco.MjModel) -> mujoco.MjvCamera:
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = model.stat.center
    cam.distance = 1.6 * float(model.stat.extent)
    cam.azimuth, cam.elevation = 90.0, -55.0
    return cam


def _make_context(model: mujoco.MjModel, width_px: int, height_px: int) -> mujoco.MjrContext:
    """An offscreen context without multisampling and with coarse built-in
    shapes (site rings are dozens of capsules). These visual settings are read
    only here, so the caller's model gets its own values back."""
    quality, glob = model.vis.quality, model.vis.global_
    saved = (quality.offsamples, quality.numslices, quality.numstacks, glob.offwidth, glob.offheight)
    quality.offsamples, quality.numslices, quality.numstacks = 0, 8, 4
    glob.offwidth, glob.offheight = max(glob.offwidth, width_px), max(glob.offheight, height_px)
    try:
        ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
    finally:
        quality.offsamples, quality.numslices, quality.numstacks, glob.offwidth, glob.offheight = saved
    mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, ctx)
    return ctx


def _height_colors(z_m: np.ndarray, span_m: float) -> np.ndarray:
    """RGBA per point, blue on the ground to yellow `span_m` above it (the
    ground taken as a low percentile, so range noise stays blue)."""
    s = np.clip((z_m - np.percentile(z_m, 5)) / span_m, 0.0, 1.0)[:, None]
    low, high = np.array([0.1, 0.45, 1.0]), np.array([1.0, 0.9, 0.1])
    rgb = low + s * (high - low)
    return np.hstack([rgb, np.ones((len(z_m), 1))]).astype(np.float32)


class _Frustum:
    """A rendered GL camera: position, axes (right, up, forward) and half-angle tangents."""

    def __init__(self, gl_cam: mujoco.MjvGLCamera, aspect: float):
        self.pos = np.array(gl_cam.pos)
        self.forward, self.up = np.array(gl_cam.forward), np.array(gl_cam.up)
        self.right = np.cross(self.forward, self.up)
        self.tan_y = max(abs(gl_cam.frustum_top), abs(gl_cam.frustum_bottom)) / gl_cam.frustum_near
        self.tan_x = self.tan_y * aspect


def _cull_height_fields(scene: mujoco.MjvScene, aspect: float) -> None:
    """Drop height-field tiles wholly outside the view frustum from the scene.

    MuJoCo draws every geom it is given, and on software GL the terrain's
    triangles are most of a frame's cost; a chase camera sees a fraction of
    the tiles.
    """
    view = _Frustum(scene.camera[0], aspect)
    tan_x, tan_y = view.tan_x, view.tan_y
    slack_x, slack_y = math.sqrt(1.0 + tan_x ** 2), math.sqrt(1.0 + tan_y ** 2)
    for i in range(scene.ngeom):
        geom = scene.geoms[i]
        if geom.type != mujoco.mjtGeom.mjGEOM_HFIELD:
            continue
        v = np.asarray(geom.pos) - view.pos
        x, y, z, r = float(v @ view.right), float(v @ view.up), float(v @ view.forward), geom.modelrbound
        if z < -r or abs(x) - tan_x * z > r * slack_x or abs(y) - tan_y * z > r * slack_y:
            geom.type = mujoco.mjtGeom.mjGEOM_NONE


class _Projection(_Frustum):
    """World point -> pixel (u right, v down) of an image rendered with a GL camera."""

    def __init__(self, gl_cam: mujoco.MjvGLCamera, shape: tuple[int, ...], aspect: float):
        super().__init__(gl_cam, aspect)
        self.height, self.width = shape[:2]

    def __call__(self, point_m: np.ndarray) -> tuple[int, int]:
        u, v = self.pixels(point_m)[0]
        return int(u), int(v)

    def pixels(self, points_m: np.ndarray) -> np.ndarray:
        """(k, 3) world points -> (k, 2) int32 pixels, for OpenCV polylines."""
        v = np.asarray(points_m, float).reshape(-1, 3) - self.pos
        depth = np.maximum(v @ self.forward, 1e-6)
        x, y = (v @ self.right) / (depth * self.tan_x), (v @ self.up) / (depth * self.tan_y)
        uv = np.column_stack([(x + 1.0) * 0.5 * self.width, (1.0 - y) * 0.5 * self.height])
        # Points behind the camera project arbitrarily far: keep them off-image but within int32.
        return np.clip(np.round(uv), -1e5, 1e5).astype(np.int32)


def _polylines(paths_m: tuple[np.ndarray, ...]) -> list[np.ndarray]:
    """The paths as (k, 3) float arrays of their finite vertices, those with a segment left."""
    paths = [np.asarray(p, float).reshape(-1, 3) for p in paths_m]
    paths = [p[np.isfinite(p).all(axis=1)] for p in paths]
    return [p for p in paths if len(p) >= 2]


def _path_segments(paths_m: tuple[np.ndarray, ...], max_segments: int) -> np.ndarray:
    """(n, 2, 3) segments of the polylines, at most `max_segments`: a polyline keeps
    evenly spaced vertices (its ends among them) in proportion to its share of all
    segments; when even one segment each is too many, the oldest paths go."""
    paths = _polylines(paths_m)
    total = sum(len(p) - 1 for p in paths)
    if total == 0 or max_segments <= 0:
        return np.empty((0, 2, 3))
    segments = []
    for p in paths:
        keep = len(p) - 1 if total <= max_segments else max(1, (len(p) - 1) * max_segments // total)
        if keep < len(p) - 1:
            p = p[np.round(np.linspace(0, len(p) - 1, keep + 1)).astype(int)]
        segments.append(np.stack([p[:-1], p[1:]], axis=1))
    return np.concatenate(segments)[-max_segments:]


class SceneRenderer:
    """Main view plus inset as an upright RGB image.

    The renderer is vertex-bound on software GL (a 160 m height field at
    0.5 m costs as much at 320x180 as at 640x360), so the inset, a second
    full scene, is not redrawn every frame: a static overview is drawn once
    and used as a map, other insets are redrawn at `VideoConfig.inset_fps`.
    """

    def __init__(self, model: mujoco.MjModel, config: VideoConfig):
        self.model = model
        self.config = config
        w, h = config.width_px, config.height_px
        try:
            self._gl = mujoco.GLContext(w, h)
            self._gl.make_current()
        except Exception as exc:  # noqa: BLE001 - the backend raises assorted types
            raise RuntimeError(f"cannot create an offscreen GL context (MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}); "
                               "set MUJOCO_GL=egl before mujoco is imported and install Mesa's EGL "
                               "(libegl1, libgl1-mesa-dri)") from exc
        self._ctx = _make_context(model, w, h)
        self._main_scene = mujoco.MjvScene(model, maxgeom=model.ngeom + 200 + MAX_PATH_SEGMENTS
                                           + config.max_scan_points)
        self._inset_scene = mujoco.MjvScene(model, maxgeom=model.ngeom + 200)
        for scene in (self._main_scene, self._inset_scene):
            scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        self._option = mujoco.MjvOption()
        for group in (VEHICLE_GEOMGROUP, MARKER_GROUP):
            self._option.geomgroup[group] = 1
        # Off by default already; said here because a ceiling drawn would hide the vehicle from above.
        self._option.geomgroup[CEILING_GROUP] = 0
        self._path_width_px = PATH_WIDTH_PX * h / 360.0
        self._perturb = mujoco.MjvPerturb()
        self._cameras: dict[str, mujoco.MjvCamera] = {}
        self._full_rect = mujoco.MjrRect(0, 0, w, h)
        self._aspect = w / h
        inset_w = int(round(w * config.inset_scale)) // 2 * 2
        inset_h = int(round(inset_w * h / w)) // 2 * 2
        margin = max(4, h // 60)
        # MuJoCo viewports count from the bottom-left; the inset sits top-right.
        self._inset_rect = mujoco.MjrRect(w - inset_w - margin, h - inset_h - margin, inset_w, inset_h)
        self.inset_box_px = (w - inset_w - margin, margin, inset_w, inset_h) if inset_w else None
        self._inset_pixels = np.zeros((inset_h, inset_w, 3), np.uint8)
        self._inset_view: str | None = None
        self._inset_t_s = -math.inf
        self._overview_map: np.ndarray | None = None
        self._overview_projection: _Projection | None = None
        self._track_px: list[tuple[int, int]] = []
        self._bottom_up = np.empty((h, w, 3), np.uint8)
        self._triangle_mat = np.eye(3)
        self._zero3, self._eye9 = np.zeros(3), np.eye(3).ravel()
        self._path_rgba = np.array([*PLANNED_PATH_RGB, 255], np.float32) / 255.0

    def render(self, data: mujoco.MjData, main_view: str, out: np.ndarray,
               scan_points: np.ndarray | None = None, hud: HudState | None = None) -> None:
        """Draw `main_view` ("chase", "bird" or "overview") full frame into `out` (h, w, 3), with
        the overview as inset (the chase view when the overview is the main view); `hud`
        gives the sites to mark on the overview map and the planned paths to draw."""
        self._gl.make_current()
        mujoco.mjv_updateScene(self.model, data, self._option, self._perturb, self._view_camera(data, main_view),
                               mujoco.mjtCatBit.mjCAT_ALL, self._main_scene)
        self._main_scene.flags[mujoco.mjtRndFlag.mjRND_FOG] = int(main_view != "overview")
        _cull_height_fields(self._main_scene, self._aspect)
        if hud is not None and hud.planned_paths_m:
            self._add_paths(hud.planned_paths_m)
        if scan_points is not None and len(scan_points) and self.config.max_scan_points:
            self._add_points(scan_points)
        if hud is not None and hud.learned_cells_m is not None and len(hud.learned_cells_m) \
                and self.config.max_scan_points:
            self._add_points(hud.learned_cells_m, LEARNED_CELL_RGBA, LEARNED_CELL_SIZE_M)
        mujoco.mjr_render(self._full_rect, self._main_scene, self._ctx)
        mujoco.mjr_readPixels(self._bottom_up, None, self._full_rect, self._ctx)
        np.copyto(out, self._bottom_up[::-1])
        if self.inset_box_px is not None:
            self._update_inset(data, "chase" if main_view == "overview" else "overview", hud)
            x, y, iw, ih = self.inset_box_px
            out[y:y + ih, x:x + iw] = self._inset_pixels

    def _view_camera(self, data: mujoco.MjData, view: str) -> mujoco.MjvCamera:
        """Cameras are made on first use: some are placed from the first frame's state."""
        if view not in self._cameras:
            self._cameras[view] = self._make_camera(data, view)
        return self._cameras[view]

    def _make_camera(self, data: mujoco.MjData, view: str) -> mujoco.MjvCamera:
        cfg = self.config
        if view == "chase":
            return (_named_camera(self.model, cfg.chase_camera)
                    or _tracking_camera(self.model, distance_m=5.0, elevation_deg=-25.0, azimuth_deg=135.0))
        # Bird and overview look from the chase camera's side, so cuts keep left and right.
        azimuth_deg = _azimuth_deg(data, self._view_camera(data, "chase"))
        if view == "bird":
            return _tracking_camera(self.model, cfg.bird_distance_m, cfg.bird_elevation_deg, azimuth_deg)
        if view == "overview":
            framed = _framing_camera(self.model, data, azimuth_deg, cfg.width_px / cfg.height_px) if cfg.overview_camera == "auto" else None
            return framed or _named_camera(self.model, cfg.overview_camera) or _whole_model_camera(self.model)
        raise ValueError(f"unknown view {view!r}")

    def _update_inset(self, data: mujoco.MjData, view: str, hud: HudState | None) -> None:
        if view == "overview" and self._overview_is_static(data):
            self._draw_overview_map(data, hud)
            return
        t_s = float(data.time)
        if view == self._inset_view and 0.0 <= t_s - self._inset_t_s < 1.0 / self.config.inset_fps - 1e-9:
            return
        self._inset_view, self._inset_t_s = view, t_s
        self._render_inset(data, view, self._option)

    def _render_inset(self, data: mujoco.MjData, view: str, option: mujoco.MjvOption) -> None:
        mujoco.mjv_updateScene(self.model, data, option, self._perturb, self._view_camera(data, view),
                               mujoco.mjtCatBit.mjCAT_ALL, self._inset_scene)
        # Fog (the model's, sim/world/build.py) gives the chase and bird views depth; it
        # would veil the far side of the overview.
        self._inset_scene.flags[mujoco.mjtRndFlag.mjRND_FOG] = int(view != "overview")
        _cull_height_fields(self._inset_scene, self._aspect)
        mujoco.mjr_render(self._inset_rect, self._inset_scene, self._ctx)
        mujoco.mjr_readPixels(self._inset_pixels, None, self._inset_rect, self._ctx)
        self._inset_pixels[:] = self._inset_pixels[::-1].copy()

    def _overview_is_static(self, data: mujoco.MjData) -> bool:
        cam = self._view_camera(data, "overview")
        if cam.type == mujoco.mjtCamera.mjCAMERA_FREE:
            return True
        return (cam.type == mujoco.mjtCamera.mjCAMERA_FIXED and self.model.cam_bodyid[cam.fixedcamid] == 0
                and self.model.cam_mode[cam.fixedcamid] == mujoco.mjtCamLight.mjCAMLIGHT_FIXED)

    def _draw_overview_map(self, data: mujoco.MjData, hud: HudState | None) -> None:
        """The overview as a map: the static scene (no vehicle) rendered once;
        each frame the planned paths (magenta), the sites in their perceived-outcome
        colours, the flown track (blue) and the vehicle (an orange dot) are drawn on it. Redrawing the whole terrain for a
        vehicle a few pixels wide costs more than the main view; the marker is
        easier to see, too."""
        if self._overview_map is None:
            static = mujoco.MjvOption()   # terrain, structures (group 1) and markers; no vehicle, no ceiling
            static.geomgroup[MARKER_GROUP] = 1
            static.geomgroup[CEILING_GROUP] = 0
            self._render_inset(data, "overview", static)
            self._overview_map = self._inset_pixels.copy()
            self._overview_projection = _Projection(self._inset_scene.camera[0], self._inset_pixels.shape, self._aspect)
        inset, project = self._inset_pixels, self._overview_projection
        np.copyto(inset, self._overview_map)
        scale = max(1, inset.shape[0] // 100)
        # Under the flown track and twice as wide, so where the track follows the plan both show.
        paths = [project.pixels(p) for p in _polylines(hud.planned_paths_m)] if hud is not None else []
        if paths:
            cv2.polylines(inset, paths, False, PLANNED_PATH_RGB, 2 * scale, cv2.LINE_AA)
        for site in hud.sites if hud is not None else ():
            if site.position_m is not None:
                u, v = project(site.position_m)
                thickness = 3 * scale if site.name == hud.target_site else 2 * scale
                cv2.circle(inset, (u, v), 5 * scale, OUTCOME_COLORS_RGB[site.outcome], thickness, cv2.LINE_AA)
                cv2.putText(inset, site.name, (u + 6 * scale, v - 4 * scale), cv2.FONT_HERSHEY_SIMPLEX,
                            0.28 * scale, (255, 255, 255), 1, cv2.LINE_AA)
        body_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, ROOT_BODY)
        if body_id < 0:
            return
        u, v = project(data.xpos[body_id])
        if not self._track_px or abs(u - self._track_px[-1][0]) + abs(v - self._track_px[-1][1]) >= 1:
            self._track_px.append((u, v))
        if len(self._track_px) > 1:
            cv2.polylines(inset, [np.array(self._track_px, np.int32)], False, FLOWN_TRACK_RGB, scale, cv2.LINE_AA)
        cv2.circle(inset, (u, v), 4 * scale, (20, 20, 20), -1, cv2.LINE_AA)
        cv2.circle(inset, (u, v), 3 * scale, VEHICLE_MARK_RGB, -1, cv2.LINE_AA)
        # The rover (sim/physics/rover.py): a white square, its drive shows as the planned path it follows.
        rover_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "rover/rover")
        if rover_id >= 0:
            u, v = project(data.xpos[rover_id])
            cv2.rectangle(inset, (u - 3 * scale, v - 3 * scale), (u + 3 * scale, v + 3 * scale), (20, 20, 20), -1)
            cv2.rectangle(inset, (u - 2 * scale, v - 2 * scale), (u + 2 * scale, v + 2 * scale), (255, 255, 255), -1)

    def _add_paths(self, paths_m: tuple[np.ndarray, ...]) -> None:
        """Planned paths as line geoms: a fixed width in pixels (a thin path stays
        visible far ahead) and one primitive each, cheaper to draw than capsules."""
        scene = self._main_scene
        segments = _path_segments(paths_m, min(MAX_PATH_SEGMENTS, scene.maxgeom - scene.ngeom))
        first = scene.ngeom
        for i, (a, b) in enumerate(segments):
            geom = scene.geoms[first + i]
            mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_LINE, self._zero3, self._zero3, self._eye9,
                                self._path_rgba)
            mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_LINE, self._path_width_px, a, b)
            geom.emission = 1.0   # flat colour whatever the light
        scene.ngeom = first + len(segments)

    def _add_points(self, points_m: np.ndarray, rgba=None, size_m: float | None = None) -> None:
        """Camera-facing triangles at the points: coloured by height (lidar points), or all `rgba`."""
        scene = self._main_scene
        points_m = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        points_m = points_m[np.isfinite(points_m).all(axis=1)]
        if len(points_m) == 0:
            return
        room = min(self.config.max_scan_points, scene.maxgeom - scene.ngeom)
        if len(points_m) > room:
            points_m = points_m[np.linspace(0, len(points_m) - 1, room).astype(int)]
        # Triangles face the camera: columns of mat are the camera's right, up, back axes.
        gl_cam = scene.camera[0]
        forward, up = np.asarray(gl_cam.forward), np.asarray(gl_cam.up)
        right = np.cross(forward, up)
        self._triangle_mat[:, 0], self._triangle_mat[:, 1], self._triangle_mat[:, 2] = right, up, -forward
        mat = self._triangle_mat.ravel()
        point_m = self.config.scan_point_size_m if size_m is None else size_m
        size = np.array([point_m] * 3)
        colors = _height_colors(points_m[:, 2], self.config.scan_color_span_m) if rgba is None else \
            np.tile(np.asarray(rgba, np.float32), (len(points_m), 1))
        offset = (right + up) * (-point_m / 3)   # centre the triangle on the point
        if rgba is not None:  # learned cells: their centres lie inside the structure seen, so come forward
            offset = offset - forward * point_m
        first = scene.ngeom
        for i, (p, rgba) in enumerate(zip(points_m + offset, colors)):
            geom = scene.geoms[first + i]
            mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_TRIANGLE, size, p, mat, rgba)
            geom.emission = 0.2
            geom.specular = 0.0
        scene.ngeom = first + len(points_m)

    def close(self) -> None:
        if self._gl is not None:
            self._ctx.free()
            self._gl.free()
            self._gl = None


# ---------------------------------------------------------------- HUD


# Longest site name the HUD's site table shows in full.
HUD_NAME_CHARS = 16


class _Text:
    """OpenCV text with sizes scaled to the frame height (designed at 360 px)."""

    def __init__(self, height_px: int):
        self.scale = height_px / 360.0
        self.font = cv2.FONT_HERSHEY_SIMPLEX
        self.line_px = int(round(15 * self.scale))
        self.thickness = max(1, int(round(self.scale)))

    def put(self, image: np.ndarray, text: str, x: int, y: int, rgb=(240, 240, 240), size: float = 0.42) -> int:
        """Draws at baseline y; returns the x just past the text."""
        fs = size * self.scale
        cv2.putText(image, text, (x, y), self.font, fs, rgb, self.thickness, cv2.LINE_AA)
        return x + cv2.getTextSize(text, self.font, fs, self.thickness)[0][0]


def _shade(image: np.ndarray, x: int, y: int, w: int, h: int) -> None:
    """Darken a rectangle so text on it reads over any scene."""
    roi = image[max(y, 0):y + h, max(x, 0):x + w]
    roi >>= 1


def draw_hud(image: np.ndarray, hud: HudState, t_s: float, main_view: str,
             inset_box_px: tuple[int, int, int, int] | None) -> None:
    """Draw the HUD in place on an upright RGB image."""
    h, w = image.shape[:2]
    text = _Text(h)
    pad, lh = int(6 * text.scale), text.line_px

    # Top-left: time, phase, target.
    status = f"t {t_s:6.1f} s   {hud.phase}" + (f" -> {hud.target_site}" if hud.target_site else "")
    rows = ([hud.title] if hud.title else []) + [status]
    panel_w = int(min(w * 0.55, 260 * text.scale))
    _shade(image, 0, 0, panel_w, pad + lh * len(rows) + pad // 2)
    y = pad + lh - 3
    for i, row in enumerate(rows):
        text.put(image, row, pad, y, size=0.45 if i == len(rows) - 1 else 0.38,
                 rgb=(255, 255, 255) if i == len(rows) - 1 else (200, 200, 200))
        y += lh

    # Left column: sites, prior and perceived outcome.
    max_rows = max(1, (h - y - 3 * lh) // lh - 1)
    sites = hud.sites[:max_rows]
    if sites:
        # The name column fits the longest name ("eastslope" is not "eastslop") up to a cap
        # that keeps the table off the scene; longer names end in "~".
        name_w = min(max([8] + [len(site.name) for site in sites]), HUD_NAME_CHARS)
        table_w = int((150 + 7 * (name_w - 8)) * text.scale)
        _shade(image, 0, y - lh // 2 - 2, table_w, lh * (len(sites) + 1) + pad)
        text.put(image, f"{'site':<{name_w}}prior  seen", pad, y + lh // 2, rgb=(200, 200, 200), size=0.36)
        for site in sites:
            y += lh
            rgb = OUTCOME_COLORS_RGB[site.outcome]
            marker = ">" if site.name == hud.target_site else " "
            name = site.name if len(site.name) <= name_w else site.name[:name_w - 1] + "~"
            x = text.put(image, f"{marker}{name:<{name_w}}", pad, y + lh // 2, size=0.36)
            x = text.put(image, f" {site.p_good:4.2f} ", x, y + lh // 2, size=0.36)
            text.put(image, site.outcome, x + 2, y + lh // 2, rgb=rgb, size=0.36)
        y += lh

    # Bottom: accumulated vs expected cost as a bar, and the message.
    bar_h = max(4, int(6 * text.scale))
    bottom_h = pad + lh + bar_h + pad + (lh if hud.message else 0)
    _shade(image, 0, h - bottom_h, w, bottom_h)
    cost_line = f"cost {hud.accumulated_cost:8.1f} spent / {hud.expected_cost:8.1f} expected"
    text.put(image, cost_line, pad, h - bottom_h + pad + lh - 4, size=0.4)
    bar_y = h - bottom_h + pad + lh
    bar_w = w - 2 * pad
    cv2.rectangle(image, (pad, bar_y), (pad + bar_w, bar_y + bar_h), (90, 90, 90), -1)
    if np.isfinite(hud.expected_cost) and hud.expected_cost > 0:
        # Full bar = 2x expected; the tick marks the expectation.
        frac = float(np.clip(hud.accumulated_cost / (2.0 * hud.expected_cost), 0.0, 1.0))
        over = hud.accumulated_cost > hud.expected_cost
        cv2.rectangle(image, (pad, bar_y), (pad + int(bar_w * frac), bar_y + bar_h),
                      (240, 150, 60) if over else (80, 170, 240), -1)
        tick_x = pad + bar_w // 2
        cv2.line(image, (tick_x, bar_y - 2), (tick_x, bar_y + bar_h + 2), (255, 255, 255), 1)
    if hud.message:
        text.put(image, hud.message[:100], pad, h - pad, rgb=(255, 230, 150), size=0.4)

    # Inset frame and label.
    if inset_box_px is not None:
        x, y0, iw, ih = inset_box_px
        cv2.rectangle(image, (x - 1, y0 - 1), (x + iw, y0 + ih), (255, 255, 255), 1)
        text.put(image, "chase" if main_view == "overview" else "overview", x + 3, y0 + ih - 4, size=0.33)


def draw_caption(image: np.ndarray, lines: tuple[str, ...]) -> None:
    """Large centred lines on a dark band across the middle of the image."""
    h, w = image.shape[:2]
    text = _Text(h)
    sizes = [0.9] + [0.5] * (len(lines) - 1)
    heights = [int(34 * s * text.scale) for s in sizes]
    top = (h - sum(heights)) // 2 - int(8 * text.scale)
    _shade(image, 0, top, w, sum(heights) + int(16 * text.scale))
    y = top + int(8 * text.scale)
    for line, size, height in zip(lines, sizes, heights):
        fs = size * text.scale
        thickness = max(1, int(round(2 * size * text.scale)))
        width = cv2.getTextSize(line, text.font, fs, thickness)[0][0]
        y += height
        cv2.putText(image, line, ((w - width) // 2, y - height // 4), text.font, fs, (255, 255, 255),
                    thickness, cv2.LINE_AA)


# ---------------------------------------------------------------- encoding


@dataclass
class EncoderStats:
    frames: int = 0
    encode_s: float = 0.0              # worker-thread time in PyAV (convert + encode + mux)
    wait_s: float = 0.0                # main-thread time blocked on a full queue


class VideoEncoder:
    """H.264 MP4 writer fed from the main thread, encoding in a worker thread.

    `next_buffer()` hands out a frame buffer to render into; `submit(buf, t_s)`
    queues it. Buffers cycle through a free list, so nothing is allocated per
    frame and the renderer never writes a buffer the encoder is reading.
    """

    _QUEUE_FRAMES = 4

    def __init__(self, path: Path, config: VideoConfig):
        import av  # heavy; only when video is on

        self.path = Path(path)
        self.config = config
        self.stats = EncoderStats()
        self._container = av.open(str(self.path), "w", format="mp4",
                                  options={"movflags": "frag_keyframe+empty_moov+default_base_moof",
                                           "flush_packets": "1"})
        stream = self._container.add_stream("libx264", rate=config.fps)
        stream.width, stream.height = config.width_px, config.height_px
        stream.pix_fmt = "yuv420p"
        stream.codec_context.time_base = Fraction(1, config.fps)
        stream.options = {"preset": config.preset, "crf": str(config.crf), "g": str(config.fps),
                          "keyint_min": str(config.fps)}
        self._stream = stream
        self._time_base = Fraction(1, config.fps)
        self._av = av
        self._free: queue.Queue[np.ndarray] = queue.Queue()
        for _ in range(self._QUEUE_FRAMES + 2):
            self._free.put(np.zeros((config.height_px, config.width_px, 3), np.uint8))
        self._work: queue.Queue[tuple[np.ndarray, int] | None] = queue.Queue(maxsize=self._QUEUE_FRAMES)
        self._last_pts = -1
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="video-encoder", daemon=True)
        self._thread.start()
        self._closed = False

    def next_buffer(self) -> np.ndarray:
        self._raise_worker_error()
        t0 = time.perf_counter()
        buf = self._free.get()
        self.stats.wait_s += time.perf_counter() - t0
        return buf

    def submit(self, buf: np.ndarray, t_s: float) -> None:
        """Queue a filled buffer shown at sim time t_s (frames with a time
        already used are shown for the next free 1/fps slot)."""
        pts = max(int(round(t_s * self.config.fps)), self._last_pts + 1)
        self._last_pts = pts
        t0 = time.perf_counter()
        self._work.put((buf, pts))
        self.stats.wait_s += time.perf_counter() - t0

    def _run(self) -> None:
        try:
            while (item := self._work.get()) is not None:
                buf, pts = item
                t0 = time.perf_counter()
                frame = self._av.VideoFrame.from_ndarray(buf, format="rgb24")
                self._free.put(buf)
                frame.pts = pts
                frame.time_base = self._time_base
                for packet in self._stream.encode(frame):
                    self._container.mux(packet)
                self.stats.encode_s += time.perf_counter() - t0
                self.stats.frames += 1
        except BaseException as exc:  # noqa: BLE001 - re-raised in the main thread
            self._error = exc
            while self._work.get() is not None:  # drain so the producer never blocks
                pass

    def _raise_worker_error(self) -> None:
        if self._error is not None:
            raise RuntimeError(f"video encoder failed writing {self.path}") from self._error

    def close(self) -> None:
        """Encode what is queued, flush the encoder, close the file. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._work.put(None)
        self._thread.join()
        try:
            if self._error is None:
                for packet in self._stream.encode(None):
                    self._container.mux(packet)
        finally:
            self._container.close()
        self._raise_worker_error()


def poster_rank(kind: str, fields: dict) -> int:
    """How well an event's moment sums up a run, for its poster: an assessment that
    found the site landable (the landing decision, its point cloud in view) 3, one that
    rejected it 2 (the last of them decides a return to base), a touchdown 1, others 0."""
    if kind == "site_assessed":
        return 3 if fields.get("landable") else 2
    return 1 if kind == "touchdown" else 0


@dataclass
class FrameTimes:
    """Main-thread seconds spent per stage, summed over frames."""

    render_s: float = 0.0
    hud_s: float = 0.0
    frames: int = 0


class VideoWriter:
    """Renderer + HUD + encoder for one output file; what the recorder drives."""

    def __init__(self, model: mujoco.MjModel, config: VideoConfig, out_dir: Path):
        self.config = config
        self.path = Path(out_dir) / config.filename
        self.times = FrameTimes()
        self._renderer = SceneRenderer(model, config)
        try:
            self._encoder = VideoEncoder(self.path, config)
        except BaseException:
            self._renderer.close()
            raise
        self._last_frame = np.zeros((config.height_px, config.width_px, 3), np.uint8)
        self._last_t_s: float | None = None
        self.poster_path = Path(out_dir) / config.poster_filename
        self._poster = np.zeros_like(self._last_frame)
        self._poster_rank = -1       # rank of the event the poster shows (-1: none yet)
        self._poster_pending = False

    def note_event(self, kind: str, fields: dict) -> None:
        """An event of the run: the first frame after the highest-ranked one (the
        latest among equals) becomes the poster (`poster_rank`)."""
        rank = poster_rank(kind, fields)
        if rank > 0 and rank >= self._poster_rank:
            self._poster_rank, self._poster_pending = rank, True

    def write(self, data: mujoco.MjData, hud: HudState, main_view: str,
              scan_points: np.ndarray | None = None) -> None:
        buf = self._encoder.next_buffer()
        t0 = time.perf_counter()
        self._renderer.render(data, main_view, buf, scan_points, hud)
        t1 = time.perf_counter()
        draw_hud(buf, hud, float(data.time), main_view, self._renderer.inset_box_px)
        t2 = time.perf_counter()
        np.copyto(self._last_frame, buf)
        if self._poster_pending:
            np.copyto(self._poster, buf)
            self._poster_pending = False
        self._last_t_s = float(data.time)
        self._encoder.submit(buf, self._last_t_s)
        self.times.render_s += t1 - t0
        self.times.hud_s += t2 - t1
        self.times.frames += 1

    def hold_last_frame(self, caption: tuple[str, ...], duration_s: float) -> None:
        """End card: the last frame, captioned, for duration_s more of video."""
        if self._last_t_s is None or duration_s <= 0:
            return
        card = self._last_frame.copy()
        draw_caption(card, caption)
        fps = self.config.fps
        for k in range(1, int(round(duration_s * fps)) + 1):
            buf = self._encoder.next_buffer()
            np.copyto(buf, card)
            self._encoder.submit(buf, self._last_t_s + k / fps)

    @property
    def encoder_stats(self) -> EncoderStats:
        return self._encoder.stats

    def write_poster(self) -> Path | None:
        """poster.png: the frame after the decisive event, else the last frame (none without frames)."""
        if self._last_t_s is None:
            return None
        still = self._poster if self._poster_rank > 0 and not self._poster_pending else self._last_frame
        if not cv2.imwrite(str(self.poster_path), np.ascontiguousarray(still[:, :, ::-1])):
            raise RuntimeError(f"cannot write {self.poster_path}")
        return self.poster_path

    def close(self) -> None:
        try:
            try:
                self.write_poster()
            finally:
                self._encoder.close()
        finally:
            self._renderer.close()
