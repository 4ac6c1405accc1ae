"""Everything a mission run writes to disk, written as the run goes.

- `events.jsonl`: one JSON object per line, flushed per event.
- `telemetry.npz`: rewritten atomically at least every `telemetry_flush_s`
  wall seconds, so a killed run loses at most that much.
- `video.mp4`: see `sim.record.video` (fragmented MP4, finalized on the way out).
- `summary.json`: written last and atomically, by `finish` or, when the run
  is interrupted, with `outcome: "aborted"` by the context manager.

The mission calls the recorder; the recorder never calls the mission.
Formats: docs/recording.md.
"""
from __future__ import annotations

import json
import math
import os
import signal
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import asdict, dataclass, is_dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim.record.video import HudState, SiteHud, VideoConfig

__all__ = ["Recorder", "RecorderError", "OutputFolderError", "OutputWriteError", "RecorderStats", "Terminated", "HudState", "SiteHud", "VideoConfig",
           "EVENTS_FILE", "TELEMETRY_FILE", "SUMMARY_FILE", "SWEEPS_DIR", "MAP_FILE"]

EVENTS_FILE = "events.jsonl"
TELEMETRY_FILE = "telemetry.npz"
SUMMARY_FILE = "summary.json"
SWEEPS_DIR = "sweeps"          # sweep_<NNN>_<site>.npz, one per lidar sweep, written as each ends
MAP_FILE = "map.npz"           # the world geometry and the sites, written at the start


class RecorderError(ValueError):
    """Inconsistent use of the recorder (telemetry fields changing, finish twice)."""


class OutputFolderError(ValueError):
    """The output folder cannot be created (a file is in the way, no permission)."""

    input_error = True


class OutputWriteError(RuntimeError):
    """A file of the run folder could not be written (a full disk, a quota, a file size limit): the run
    stops. Temporary files are removed, `events.jsonl` is cut back to its last whole line, a video is
    removed (a cut one would be taken for the run's); what was completely written before stays. The CLI
    prints it on one line and exits 1 (`run_failure`)."""

    run_failure = True


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread while a Recorder is open."""


def to_jsonable(value: Any) -> Any:
    """numpy, dataclasses and paths to plain JSON; non-finite floats to null."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, np.generic):
        return to_jsonable(value.item())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if is_dataclass(value) and not isinstance(value, type):
        return to_jsonable(asdict(value))
    if isinstance(value, Path):
        return str(value)
    if value is None or isinstance(value, (str, int, bool)):
        return value
    if hasattr(value, "to_dict"):
        return to_jsonable(value.to_dict())
    raise RecorderError(f"cannot write {type(value).__name__} to JSON: {value!r}")


def write_atomic(path: Path, write) -> None:
    """`write(binary file)` into `path` via `path.tmp` and `os.replace`: the file is whole or absent
    (or its old version); on any failure the temporary file is removed and the error raised."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_json_atomic(path: Path, obj: Any) -> None:
    data = (json.dumps(to_jsonable(obj), indent=2) + "\n").encode("utf-8")
    write_atomic(path, lambda f: f.write(data))


def _write_error(path: Path, exc: OSError) -> OutputWriteError:
    why = exc.strerror or str(exc)
    return OutputWriteError(f"{path}: cannot write ({why}); the run stopped, its folder keeps the files written "
                            f"completely before")


class _TelemetryBuffer:
    """Growing per-field arrays; the field set and shapes fixed by the first sample."""

    def __init__(self) -> None:
        self.n = 0
        self._numeric: dict[str, np.ndarray] = {}
        self._text: dict[str, list[str]] = {}

    def extend(self, t_s: np.ndarray, fields: dict[str, Any]) -> None:
        """Several samples at once: numeric fields (k, ...) arrays, text fields one string for all."""
        k = len(t_s)
        sample = {"time_s": t_s, **fields}
        if self.n == 0 and not self._numeric:
            self._start({name: value if isinstance(value, str) else value[0] for name, value in sample.items()})
        expected = set(self._numeric) | set(self._text)
        if set(sample) != expected:
            missing, extra = sorted(expected - set(sample)), sorted(set(sample) - expected)
            raise RecorderError(f"telemetry fields changed: missing {missing}, unexpected {extra}")
        size = len(self._numeric["time_s"])
        if self.n + k > size:
            while size < self.n + k:
                size *= 2
            for name, arr in self._numeric.items():
                grown = np.empty((size,) + arr.shape[1:], arr.dtype)
                grown[:self.n] = arr[:self.n]
                self._numeric[name] = grown
        for name, arr in self._numeric.items():
            values = np.asarray(sample[name], dtype=np.float64)
            if values.shape != (k,) + arr.shape[1:]:
                raise RecorderError(f"telemetry field {name}: shape {values.shape[1:]}, first sample had {arr.shape[1:]}")
            arr[self.n:self.n + k] = values
        for name, values in self._text.items():
            values.extend([str(sample[name])] * k)
        self.n += k

    def _start(self, sample: dict[str, Any]) -> None:
        for name, value in sample.items():
            if isinstance(value, str):
                self._text[name] = []
            else:
                shape = np.shape(value)
                self._numeric[name] = np.empty((1024,) + shape, np.float64)

    def arrays(self) -> dict[str, np.ndarray]:
        out = {name: arr[:self.n].copy() for name, arr in self._numeric.items()}
        out.update({name: np.array(values, dtype=str) for name, values in self._text.items()})
        return out


@dataclass(frozen=True)
class RecorderStats:
    """Where the recorder's wall time went (main thread unless noted)."""

    frames: int
    render_ms_per_frame: float
    hud_ms_per_frame: float
    encode_ms_per_frame: float        # in the encoder thread, overlapping the main thread
    encoder_wait_ms_per_frame: float  # main thread blocked on the encoder
    telemetry_samples: int
    telemetry_writes: int
    telemetry_write_ms: float         # total

    def to_dict(self) -> dict[str, float | int]:
        return asdict(self)

    def format(self) -> str:
        return (f"video {self.frames} frames: render {self.render_ms_per_frame:.1f} ms, "
                f"hud {self.hud_ms_per_frame:.1f} ms, encode {self.encode_ms_per_frame:.1f} ms (thread), "
                f"wait {self.encoder_wait_ms_per_frame:.1f} ms per frame; telemetry {self.telemetry_samples} "
                f"samples, {self.telemetry_writes} writes, {self.telemetry_write_ms:.0f} ms")


def make_output_folder(out_dir: str | os.PathLike) -> Path:
    """Create the run's output folder (and parents) and check it takes files; an OutputFolderError naming it if not."""
    path = Path(out_dir)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputFolderError(f"output folder {path}: cannot be created ({exc.strerror})") from None
    # An existing folder may still refuse writes (read-only mount, no permission); os.access
    # says yes to root on a read-only mount, so try the real thing.
    probe = path / f".landsite-write-test-{os.getpid()}"
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise OutputFolderError(f"output folder {path}: cannot be written ({exc.strerror})") from None
    return path


class Recorder:
    """Writes one run's output folder. Use as a context manager (docs/recording.md)."""

    def __init__(self, out_dir: str | os.PathLike, model=None, video: VideoConfig | None = None,
                 run_info: dict[str, Any] | None = None, telemetry_flush_s: float = 1.0):
        # Absolute, so a path built on it is never taken as relative to it again.
        self.out_dir = make_output_folder(out_dir).resolve()
        # A previous run's files would be mistaken for this one's.
        # Derived files (report.html, run.rrd) of an earlier run would describe that run.
        for name in (EVENTS_FILE, TELEMETRY_FILE, SUMMARY_FILE, MAP_FILE, (video or VideoConfig()).filename,
                     (video or VideoConfig()).poster_filename, "report.html", "run.rrd"):
            (self.out_dir / name).unlink(missing_ok=True)
        for old in (self.out_dir / SWEEPS_DIR).glob("sweep_*.npz"):
            old.unlink()
        self._sweeps = 0
        # Sweeps are compressed in a thread of their own (~25 ms each that the flight need not wait for).
        self._sweep_writer: ThreadPoolExecutor | None = None
        self._sweep_writes: list[Future] = []
        self.run_info = dict(run_info or {})
        self.telemetry_flush_s = telemetry_flush_s
        self.video_config = video
        self._video = None
        if video is not None:
            if model is None:
                raise RecorderError("video needs the MuJoCo model")
            from sim.record.video import VideoWriter
            self._video = VideoWriter(model, video, self.out_dir)
        self._wall_start = time.monotonic()
        # Written with os.write on a raw descriptor: a failed write leaves nothing buffered to retry, and the
        # file is cut back to `_events_bytes`, the end of its last whole line.
        self._events_path = self.out_dir / EVENTS_FILE
        self._events_fd: int | None = os.open(self._events_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._events_bytes = 0
        self._write_failed: OutputWriteError | None = None
        self._telemetry = _TelemetryBuffer()
        self._series: dict[str, np.ndarray] = {}  # `telemetry_series`: on their own time base
        self._telemetry_written_at = time.monotonic()
        self._telemetry_writes = 0
        self._telemetry_write_s = 0.0
        self._last_t_s = 0.0
        self._finished = False
        self._closed = False
        self._saved_handlers: dict[int, Any] = {}
        self._next_frame_t_s = 0.0
        self._cut_until_t_s = -math.inf

    # -------------------------------------------------------------- context

    def __enter__(self) -> "Recorder":
        if threading.current_thread() is threading.main_thread():
            for signum, handler in ((signal.SIGINT, _raise_interrupt), (signal.SIGTERM, _raise_terminated)):
                self._saved_handlers[signum] = signal.signal(signum, handler)
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        # Finalizing must not itself be interrupted: hold signals until the files are closed.
        held = {signal.SIGINT, signal.SIGTERM} if self._saved_handlers else set()
        if held:
            signal.pthread_sigmask(signal.SIG_BLOCK, held)
        try:
            if not self._finished:
                reason = "left without finish()" if exc_type is None else exc_type.__name__
                error = None if exc is None else exc_type.__name__ + (f": {exc}" if str(exc) else "")
                self.close(reason=reason, error=error)
        finally:
            for signum, handler in self._saved_handlers.items():
                signal.signal(signum, handler)
            self._saved_handlers.clear()
            if held:
                signal.pthread_sigmask(signal.SIG_UNBLOCK, held)

    # -------------------------------------------------------------- writing

    def event(self, t_s: float, kind: str, **fields: Any) -> None:
        """Append one event line and flush it to the OS."""
        self._last_t_s = max(self._last_t_s, float(t_s))
        if self._write_failed is not None:
            raise self._write_failed
        line = json.dumps(to_jsonable({"t_s": float(t_s), "kind": kind, **fields}))
        data = memoryview((line + "\n").encode("utf-8"))
        try:
            while data:
                data = data[os.write(self._events_fd, data):]
        except OSError as exc:
            os.ftruncate(self._events_fd, self._events_bytes)
            raise self._failed(self._events_path, exc) from None
        self._events_bytes += len(line.encode("utf-8")) + 1
        if self._video is not None:
            self._video.note_event(kind, fields)   # picks the poster frame
        if self.video_config is not None and kind in self.video_config.cut_events:
            self._cut_until_t_s = float(t_s) + self.video_config.cut_duration_s

    def telemetry(self, t_s: float, **fields: Any) -> None:
        """One telemetry sample (fields and units: docs/recording.md)."""
        self.telemetry_rows(np.array([float(t_s)]), **{
            name: value if isinstance(value, str) else np.asarray(value, np.float64)[None]
            for name, value in fields.items()})

    def telemetry_rows(self, t_s: np.ndarray, **fields: Any) -> None:
        """Samples of several ticks at once, fields in `telemetry`'s order: each numeric field
        (ticks, ...), each text field one string for all (docs/recording.md)."""
        if len(t_s) == 0:
            return
        self._last_t_s = max(self._last_t_s, float(t_s[-1]))
        self._telemetry.extend(np.asarray(t_s, np.float64), fields)
        if time.monotonic() - self._telemetry_written_at >= self.telemetry_flush_s:
            self.flush_telemetry()

    def telemetry_series(self, **arrays: Any) -> None:
        """Series on their own time base, kept in telemetry.npz beside the per-tick fields (the rover's track:
        `rover_time_s`, `rover_position_m`, `rover_attitude_quat`; docs/recording.md). A name given again
        replaces its arrays; written with the next flush of the telemetry."""
        clash = set(arrays) & (set(self._telemetry._numeric) | set(self._telemetry._text) | {"time_s"})
        if clash:
            raise RecorderError(f"telemetry series {sorted(clash)} clash with per-tick fields")
        self._series.update({name: np.asarray(value) for name, value in arrays.items()})

    def flush_telemetry(self) -> None:
        """Rewrite telemetry.npz atomically with every sample so far."""
        t0 = time.monotonic()
        if self._write_failed is not None:
            raise self._write_failed
        path = self.out_dir / TELEMETRY_FILE
        arrays = self._telemetry.arrays()
        try:
            write_atomic(path, lambda f: np.savez(f, **arrays, **self._series))
        except OSError as exc:
            raise self._failed(path, exc) from None
        self._telemetry_written_at = time.monotonic()
        self._telemetry_writes += 1
        self._telemetry_write_s += self._telemetry_written_at - t0

    def sweep(self, t_s: float, site: str | None, scans: list[tuple[float, np.ndarray, np.ndarray]]) -> Path:
        """Save one lidar sweep, every return: `scans` is [(scan start s, points (k, 3), sensor origin (3,))].

        Written compressed as `sweeps/sweep_<NNN>_<site>.npz` as each sweep ends (about 0.8 MB for a
        3 s sweep), so the point clouds survive a killed run like the event log does; the writing
        happens in a thread, finished by `finish`/`close` (a failed write raises there, or at the next sweep).
        """
        folder = self.out_dir / SWEEPS_DIR
        folder.mkdir(exist_ok=True)
        path = folder / f"sweep_{self._sweeps:03d}_{site or 'none'}.npz"
        self._sweeps += 1
        points = [np.asarray(p, np.float64).reshape(-1, 3) for _, p, _ in scans]
        # float32 keeps points to well under a millimetre on any map here, at half the bytes of float64.
        arrays = dict(t_s=np.float64(t_s), site=np.array(site or ""),
                      scan_t_s=np.array([t for t, _, _ in scans], np.float64),
                      scan_sizes=np.array([len(p) for p in points], np.int32),
                      points_m=(np.concatenate(points) if points else np.zeros((0, 3))).astype(np.float32),
                      origin_m=np.array([o for _, _, o in scans], np.float64).reshape(-1, 3))
        self._raise_failed_sweep_writes()
        if self._sweep_writer is None:
            self._sweep_writer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="sweep-writer")
        self._sweep_writes.append(self._sweep_writer.submit(self.save_arrays, path, **arrays))
        return path

    def _raise_failed_sweep_writes(self, wait: bool = False) -> None:
        pending = []
        for future in self._sweep_writes:
            if wait or future.done():
                future.result()
            else:
                pending.append(future)
        self._sweep_writes = pending

    def save_arrays(self, path: str | os.PathLike, **arrays: Any) -> Path:
        """Write `arrays` as a compressed .npz (relative paths inside the output folder), atomically."""
        path = Path(path)
        path = path if path.is_absolute() else self.out_dir / path
        if self._write_failed is not None:
            raise self._write_failed
        try:
            write_atomic(path, lambda f: np.savez_compressed(f, **{k: np.asarray(v) for k, v in arrays.items()}))
        except OSError as exc:
            raise self._failed(path, exc) from None
        return path

    def _failed(self, path: Path, exc: OSError) -> OutputWriteError:
        """Note the run folder's first write failure (the later ones are its consequence) and return it."""
        if self._write_failed is None:
            self._write_failed = _write_error(path, exc)
        return self._write_failed

    def frame_due(self, t_s: float) -> bool:
        return t_s >= self.frame_due_from_s

    @property
    def frame_due_from_s(self) -> float:
        """Sim time from which `frame_due` is true (inf without video)."""
        return self._next_frame_t_s - 1e-9 if self._video is not None else math.inf

    def frame(self, data, hud: HudState, scan_points: np.ndarray | None = None) -> bool:
        """Render, draw the HUD and queue one frame if one is due at data.time."""
        t_s = float(data.time)
        if not self.frame_due(t_s):
            return False
        fps = self.video_config.fps
        self._next_frame_t_s = (math.floor(t_s * fps + 1e-6) + 1) / fps
        main_view = self.video_config.cut_view if t_s < self._cut_until_t_s else "chase"
        if self._write_failed is not None:
            raise self._write_failed
        try:
            self._video.write(data, hud, main_view, scan_points)
        except Exception as exc:
            cause = exc if isinstance(exc, OSError) else exc.__cause__
            if not isinstance(cause, OSError):
                raise
            raise self._failed(self.out_dir / self.video_config.filename, cause) from None
        return True

    # -------------------------------------------------------------- ending

    def finish(self, summary: dict[str, Any]) -> Path:
        """Close video and telemetry, then write summary.json (last, atomically)."""
        if self._finished:
            raise RecorderError("finish() called twice")
        self._finished = True
        path = self.out_dir / SUMMARY_FILE
        try:
            self._close_streams(end_card=_end_card(summary))
        finally:  # a failing video must not lose the mission's result
            wall_time_s = time.monotonic() - self._wall_start
            self._write_summary(path, self.run_info | {"wall_time_s": wall_time_s} | summary)
        return path

    def _write_summary(self, path: Path, summary: dict[str, Any]) -> None:
        """The summary, whole or not at all; after a write failure, tried once more (it is small and says
        how the run ended) without raising anew: the first failure is the one reported."""
        try:
            write_json_atomic(path, summary)
        except OSError as exc:
            if self._write_failed is not None:
                return
            raise self._failed(path, exc) from None

    def close(self, reason: str = "closed", error: str | None = None) -> None:
        """End an unfinished run: log why, finalize files, write an 'aborted' summary."""
        if self._finished:
            return
        self._finished = True
        if self._events_fd is not None and self._write_failed is None:
            try:
                self.event(self._last_t_s, "recorder_closed", reason=reason, error=error)
            except OutputWriteError:
                pass  # noted; the folder is cleaned up below
        try:
            self._close_streams(end_card=("ABORTED", error or reason))
        finally:
            self._write_summary(self.out_dir / SUMMARY_FILE, self.run_info | {
                "outcome": "aborted", "error": error or reason,
                "sim_time_s": self._last_t_s, "wall_time_s": time.monotonic() - self._wall_start,
            })

    def _close_streams(self, end_card: tuple[str, ...]) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            if self._video is not None:
                try:
                    if self._write_failed is None:
                        self._video.hold_last_frame(end_card, self.video_config.end_card_s)
                finally:
                    self._close_video()
        finally:
            try:
                if self._write_failed is None:
                    self.flush_telemetry()
            finally:
                if self._events_fd is not None:
                    os.close(self._events_fd)
                    self._events_fd = None
                if self._sweep_writer is not None:
                    self._sweep_writer.shutdown(wait=True)
                try:
                    self._raise_failed_sweep_writes(wait=True)
                finally:
                    if self._write_failed is not None:
                        self._remove_video()
                        raise self._write_failed

    def _close_video(self) -> None:
        try:
            self._video.close()
        except Exception as exc:
            cause = exc if isinstance(exc, OSError) else exc.__cause__
            if not isinstance(cause, OSError):
                raise
            self._failed(self.out_dir / self.video_config.filename, cause)

    def _remove_video(self) -> None:
        """After a write failure the video stops where the run did, maybe mid-fragment: not kept."""
        if self.video_config is not None:
            for name in (self.video_config.filename, self.video_config.poster_filename):
                (self.out_dir / name).unlink(missing_ok=True)

    def stats(self) -> RecorderStats:
        frames = self._video.times.frames if self._video else 0
        per_frame_ms = 1e3 / frames if frames else 0.0
        enc = self._video.encoder_stats if self._video else None
        return RecorderStats(
            frames=frames,
            render_ms_per_frame=self._video.times.render_s * per_frame_ms if frames else 0.0,
            hud_ms_per_frame=self._video.times.hud_s * per_frame_ms if frames else 0.0,
            encode_ms_per_frame=enc.encode_s * 1e3 / enc.frames if enc and enc.frames else 0.0,
            encoder_wait_ms_per_frame=enc.wait_s * per_frame_ms if enc else 0.0,
            telemetry_samples=self._telemetry.n,
            telemetry_writes=self._telemetry_writes,
            telemetry_write_ms=self._telemetry_write_s * 1e3,
        )


def _end_card(summary: dict[str, Any]) -> tuple[str, ...]:
    """The video's closing caption: outcome, where, and the cost against the plan."""
    outcome = str(summary.get("outcome", "finished")).replace("_", " ").upper()
    site = summary.get("landed_site")
    lines = [outcome + (f" AT {str(site).upper()}" if site else "")]
    if summary.get("outcome") not in ("landed", "returned_to_base") and summary.get("reason"):
        lines.append(str(summary["reason"])[:80])
    actual, expected = summary.get("actual_cost"), summary.get("expected_cost")
    if isinstance(actual, (int, float)) and isinstance(expected, (int, float)):
        lines.append(f"cost {actual:.1f}, planner expected {expected:.1f}")
    if summary.get("visited"):
        lines.append("sensed " + ", ".join(f"{name} {(summary.get('sensed') or {}).get(name, '?')}"
                                           for name in summary["visited"]))
    return tuple(lines)


def _raise_interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def _raise_terminated(signum, frame) -> None:
    raise Terminated(f"signal {signum} (SIGTERM)")
