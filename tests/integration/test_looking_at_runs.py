"""Looking at a run: `landsite export --rerun` read back with Rerun's API, and
`landsite report --html` opened in real headless Chromium.

One short mission (high_probability_clear, about 40 sim s, with plots, no
video) is flown once for the module.
"""
from __future__ import annotations

import collections
import functools
import http.server
import json
import shutil
import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest

from sim.cli.main import main

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "regression" / "high_probability_clear.toml"
CHROMIUM = Path("/usr/bin/chromium")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("looking") / "hpc"
    # No video: it would triple the test's time; the page links a video only when there is one.
    assert main(["run", str(SCENARIO), "--out", str(out)]) == 0
    return out


@pytest.mark.render
def test_sweeps_saved_and_rerun_export_reads_back(run_dir, tmp_path):
    from rerun.chunk import RrdReader

    events = [json.loads(line) for line in (run_dir / "events.jsonl").read_text().splitlines()]
    assessed = [e for e in events if e["kind"] == "site_assessed"]
    sweeps = sorted((run_dir / "sweeps").glob("sweep_*.npz"))
    assert len(sweeps) == sum(e["sweeps"] for e in assessed) >= 1
    total_scans = 0
    for path in sweeps:
        with np.load(path) as z:
            assert z["points_m"].dtype == np.float32 and len(z["points_m"]) == z["scan_sizes"].sum() > 10_000
            total_scans += len(z["scan_t_s"])
    assert total_scans == sum(e["scans"] for e in assessed)
    assert sum(p.stat().st_size for p in sweeps) < 3e6

    rrd = tmp_path / "x.rrd"
    assert main(["export", str(run_dir), "--rerun", str(rrd)]) == 0
    rows, static = collections.Counter(), {}
    reader = RrdReader(rrd)
    assert [s.application_id for s in reader.recordings()] == ["landsite"]
    for chunk in reader.store().stream():
        rows[chunk.entity_path] += chunk.num_rows
        static[chunk.entity_path] = chunk.is_static
        if not chunk.is_static:
            assert "sim" in chunk.timeline_names
    with np.load(run_dir / "telemetry.npz") as telemetry:
        samples = len(telemetry["time_s"])
    summary = json.loads((run_dir / "summary.json").read_text())
    assert rows["/world/vehicle"] == samples and rows["/plots/altitude_m"] == samples
    assert rows["/world/lidar/points"] == total_scans
    assert rows["/events"] == len(events)
    assert static["/world/terrain"] and static["/world/vehicle/body"]
    for name in summary["truth"]:
        assert static[f"/world/sites/{name}"]
    for name in summary["visited"]:
        assert rows[f"/world/sites/{name}/assessment"] == 1 and rows[f"/world/sites/{name}/elevation"] == 1
    assert rows["/world/trajectory"] >= int(summary["sim_time_s"]) - 1

    assert main(["export", str(tmp_path / "nothing"), "--rerun"]) == 2


def test_rerun_export_has_the_rover(run_dir, tmp_path):
    """Issue 26, item 15: the rover as an entity: where it waits (the `mission_start` event's pose), its
    drive (telemetry.npz's `rover_*` series, every 0.05 s), the track driven so far and the planned path."""
    from rerun.chunk import RrdReader

    from sim.physics.rover import TRACK_PERIOD_S

    events = [json.loads(line) for line in (run_dir / "events.jsonl").read_text().splitlines()]
    start = next(e for e in events if e["kind"] == "mission_start")
    summary = json.loads((run_dir / "summary.json").read_text())
    drive = summary["land2goal"]
    assert drive["outcome"] == "arrived"
    with np.load(run_dir / "telemetry.npz") as telemetry:
        t, pos, quat = telemetry["rover_time_s"], telemetry["rover_position_m"], telemetry["rover_attitude_quat"]
    assert pos.shape == (len(t), 3) and quat.shape == (len(t), 4)
    assert len(t) == pytest.approx(drive["drive_time_s"] / TRACK_PERIOD_S, abs=3)
    assert np.allclose(pos[0], start["rover_m"], atol=0.15)  # it drives off from where it waited
    driven = float(np.sum(np.linalg.norm(np.diff(pos, axis=0), axis=1)))
    assert driven == pytest.approx(drive["driven_m"], rel=0.05)
    rover_end = next(e for e in events if e["kind"] == "rover_start")
    assert np.linalg.norm(pos[-1, :2] - rover_end["path_m"][-1]) < 0.5  # and ends where the path does

    rrd = tmp_path / "rover.rrd"
    assert main(["export", str(run_dir), "--rerun", str(rrd)]) == 0
    rows, static = collections.Counter(), {}
    for chunk in RrdReader(rrd).store().stream():
        rows[chunk.entity_path] += chunk.num_rows
        static[chunk.entity_path] = chunk.is_static
    assert rows["/world/rover"] == 1 + len(t) and not static["/world/rover"]
    assert static["/world/rover/body"]
    assert rows["/world/rover/path"] == 1
    assert rows["/world/rover/track"] >= int(drive["drive_time_s"]) - 1


class _LoggingHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):  # quiet; requests are collected instead
        pass

    def do_GET(self):
        self.server.requests.append(self.path)
        super().do_GET()


def _chromium_screenshot(url: str, profile: Path, shot: Path) -> None:
    subprocess.run([str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                    "--disable-component-update", "--no-first-run", f"--user-data-dir={profile}",
                    "--window-size=1000,1400", f"--screenshot={shot}", url],
                   check=True, timeout=90, capture_output=True)


@pytest.mark.render
@pytest.mark.skipif(not CHROMIUM.exists(), reason="Debian's chromium is not installed (.ci/run installs it)")
def test_html_report_in_headless_chromium(run_dir, tmp_path):
    import cv2

    from sim.record.html import CSP, page_summary

    assert main(["report", str(run_dir), "--html"]) == 0
    page = (run_dir / "report.html").read_text()
    found = page_summary(page)
    assert found["external_urls"] == [] and found["csp"] == [CSP]
    assert "default-src 'none'" in CSP and "connect-src 'none'" in CSP
    assert "<video" not in page and page.count("data:image/png;base64,") >= 3
    assert 'class="taken">fly to sure and sense' in page and "evaluated_cost" in page

    # A campaign-like folder of runs: the table page links the run's own page.
    many = tmp_path / "many"
    shutil.copytree(run_dir, many / "hpc")
    assert main(["report", str(many), "--html"]) == 0
    assert 'href="hpc/report.html"' in (many / "report.html").read_text()
    assert (many / "hpc" / "report.html").exists()

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0),
                                             functools.partial(_LoggingHandler, directory=str(run_dir)))
    server.requests = []
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        shot = tmp_path / "shot.png"
        _chromium_screenshot(f"http://127.0.0.1:{server.server_address[1]}/report.html", tmp_path / "profile", shot)
    finally:
        server.shutdown()
    # Only the page itself was asked for (and nothing can leave: CSP).
    assert "/report.html" in server.requests and set(server.requests) <= {"/report.html", "/favicon.ico"}
    image = cv2.imread(str(shot))[:, :, ::-1]
    assert image.shape[0] >= 1000
    banner = np.all(np.abs(image.astype(int) - [0x1B, 0x7F, 0x3B]) < 6, axis=2)  # the "landed" banner
    assert banner.sum() > 5000
    colours = len(np.unique(image.reshape(-1, 3) // 8, axis=0))
    assert colours > 200  # the plots drew, not only text on white
