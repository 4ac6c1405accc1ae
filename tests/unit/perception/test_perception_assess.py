import math

import numpy as np
import pytest

from perception import AssessConfig, ElevationMap, assess_site, plot_assessment


def surface_map(height, center=(3.0, -2.0), noise_m=0.01, density=4000, seed=0, keep=None) -> ElevationMap:
    """A map of points sampled from `height(x, y)` (relative to the centre) with Gaussian noise."""
    rng = np.random.default_rng(seed)
    m = ElevationMap(center, half_size_m=1.5)
    n = int(density * 9)
    xy = rng.uniform(-1.5, 1.5, (n, 2))
    if keep is not None:
        xy = xy[keep(xy[:, 0], xy[:, 1])]
    z = height(xy[:, 0], xy[:, 1]) + rng.normal(0.0, noise_m, len(xy))
    m.add_points(np.column_stack([xy + np.asarray(center), z]))
    return m


def box(x, y, cx, cy, half, h):
    return np.where((np.abs(x - cx) <= half) & (np.abs(y - cy) <= half), h, 0.0)


def test_flat_ground_is_landable_at_the_nominal_centre(footprint):
    a = assess_site(surface_map(lambda x, y: 0.0 * x + 7.0), (3.0, -2.0), footprint)
    assert a.landable and not a.undecidable and a.reason == ""
    assert a.touchdown_xyz == pytest.approx((3.0, -2.0, 7.0), abs=0.01)
    assert a.metrics["slope_deg"] < 1.0 and a.metrics["coverage"] == pytest.approx(1.0)
    assert 1.0 <= a.landing_cost < 1.5 and a.confidence > 0.8


@pytest.mark.parametrize("slope_deg, landable", [(5.0, True), (9.0, True), (12.0, False), (25.0, False)])
def test_slope_against_the_limit(footprint, slope_deg, landable):
    t = math.tan(math.radians(slope_deg))
    a = assess_site(surface_map(lambda x, y: t * (0.6 * x + 0.8 * y)), (3.0, -2.0), footprint)
    assert a.landable == landable
    assert a.metrics["slope_deg"] == pytest.approx(slope_deg, abs=0.5)
    if not landable:
        assert a.reason.startswith("slope")


def test_an_obstacle_does_not_tilt_the_plane_and_is_measured(footprint):
    a = assess_site(surface_map(lambda x, y: box(x, y, 0.0, 0.0, 0.5, 0.25) * 0 + box(x, y, 0.05, 0.0, 0.12, 0.2)),
                    (3.0, -2.0), footprint)
    assert not a.landable
    assert a.metrics["slope_deg"] < 1.0
    assert a.metrics["max_belly_height_m"] == pytest.approx(0.2, abs=0.02)
    assert "belly" in a.reason or "foot" in a.reason


def test_small_rock_under_the_belly_is_tolerated_but_not_under_a_foot(footprint):
    under_belly = assess_site(surface_map(lambda x, y: box(x, y, 0.0, 0.0, 0.05, 0.06)), (3.0, -2.0), footprint,
                              AssessConfig(shift_radius_m=0.0))
    assert under_belly.landable, under_belly.reason
    r_foot = footprint.feet_radius_m
    under_foot = assess_site(surface_map(lambda x, y: box(x, y, r_foot, 0.0, 0.05, 0.06)), (3.0, -2.0), footprint,
                             AssessConfig(shift_radius_m=0.0))
    assert not under_foot.landable and "foot" in under_foot.reason


@pytest.mark.parametrize("seed", [0, 2])
def test_a_peak_averaged_under_the_limit_in_its_cell_is_still_a_step(footprint, seed):
    # A 5.2 cm ridge 10 cm wide under a foot: its 5 cm cell means read 3.9 cm for these
    # noise draws; the spread inside the peak's cells beyond the noise floor puts it back over 4 cm.
    r_foot = footprint.feet_radius_m + 0.013  # on the centre of the 5 cm cell the foot stands in
    m = surface_map(lambda x, y: np.maximum(0.0, 0.052 * (1.0 - np.abs(x - r_foot) / 0.05)) * (np.abs(y) < 0.1),
                    noise_m=0.002, density=8000, seed=seed)
    from_means = assess_site(m, (3.0, -2.0), footprint, AssessConfig(shift_radius_m=0.0, peak_spread_k=0.0))
    assert from_means.landable and from_means.metrics["max_step_m"] < 0.04
    a = assess_site(m, (3.0, -2.0), footprint, AssessConfig(shift_radius_m=0.0))
    assert not a.landable and "foot" in a.reason


def test_touchdown_shifts_away_from_an_obstacle_beside_the_centre(footprint):
    m = surface_map(lambda x, y: box(x, y, 0.4, 0.0, 0.08, 0.3))
    nominal_only = assess_site(m, (3.0, -2.0), footprint, AssessConfig(shift_radius_m=0.0))
    assert not nominal_only.landable
    a = assess_site(m, (3.0, -2.0), footprint)
    assert a.landable
    assert a.touchdown_xyz[0] < 3.0 - 0.05 and a.metrics["shift_m"] <= 0.2 + 1e-9


def test_ledge_edge_is_a_step_whichever_level_the_plane_takes(footprint):
    a = assess_site(surface_map(lambda x, y: np.where(x > 0.02, 0.08, 0.0)), (3.0, -2.0), footprint)
    assert not a.landable and "foot" in a.reason
    assert a.metrics["slope_deg"] < 2.0  # the step is not explained away by a tilted plane


@pytest.mark.parametrize("height_m", [0.05, 0.055])
def test_a_ledge_just_over_the_step_limit_is_not_fitted_as_a_ramp(footprint, height_m):
    # With a 1.5 cm inlier scale a 5 cm step is about 3 scales: MSAC then scores a plane tilted 4 deg across
    # the edge (residuals within +-2.7 cm) above either level, and the site passes as a gentle ramp.
    m = surface_map(lambda x, y: np.where(x > 0.0, height_m, 0.0), noise_m=0.02, density=1500)
    wide_scale = assess_site(m, (3.0, -2.0), footprint, AssessConfig(inlier_scale_m=0.015))
    assert wide_scale.landable and wide_scale.metrics["slope_deg"] > 3.0
    a = assess_site(m, (3.0, -2.0), footprint)
    assert a.metrics["slope_deg"] < 1.0
    assert not a.landable and "foot" in a.reason


def test_too_little_coverage_is_undecidable(footprint):
    m = surface_map(lambda x, y: 0.0 * x, keep=lambda x, y: np.hypot(x, y) > 0.9)
    a = assess_site(m, (3.0, -2.0), footprint)
    assert a.undecidable and not a.landable and a.reason.startswith("coverage")
    empty = assess_site(ElevationMap((0, 0), 1.5), (0.0, 0.0), footprint)
    assert empty.undecidable and not empty.landable


def test_a_drop_hidden_in_a_lidar_shadow_is_not_taken_for_flat(footprint):
    # Platform 0.4 m high for x < 0.1; the strip behind its edge is unobserved (shadow), the
    # ground beyond it is seen.
    m = surface_map(lambda x, y: np.where(x < 0.1, 0.4, 0.0), keep=lambda x, y: (x < 0.1) | (x > 0.2))
    a = assess_site(m, (3.0 - 0.05, -2.0), footprint, AssessConfig(shift_radius_m=0.0))
    assert not a.landable and "foot" in a.reason


def test_sparsely_seen_cells_beside_an_edge_hide_no_drop_from_two_cells_away(footprint):
    # Platform 0.2 m high for x < 0.35. In the strip 0.2 < x < 0.3 under the feet ring each
    # cell got a single return, too few for a height: such a cell is bounded by its direct
    # neighbours (all on the platform), not by the ground two cells off beyond the edge.
    # With no return at all the strip may be a shadow hiding that drop.
    def platform(x, y):
        return np.where(x < 0.35, 0.2, 0.0)

    def strip(x, y):
        return (x > 0.2) & (x < 0.3)

    config = AssessConfig(shift_radius_m=0.0)
    m = surface_map(platform, keep=lambda x, y: ~strip(x, y))
    shadowed = assess_site(m, (3.0, -2.0), footprint, config)
    assert not shadowed.landable and "foot" in shadowed.reason
    c = np.arange(-1.5, 1.5, m.cell_m) + 0.5 * m.cell_m
    gx, gy = np.meshgrid(c, c)
    one_each = strip(gx, gy).ravel()
    m.add_points(np.column_stack([gx.ravel()[one_each] + 3.0, gy.ravel()[one_each] - 2.0,
                                  np.full(one_each.sum(), 0.2)]))
    a = assess_site(m, (3.0, -2.0), footprint, config)
    assert a.landable, a.reason
    assert a.metrics["max_step_m"] < 0.02 and a.metrics["coverage"] < 0.9


def test_noise_up_to_3_cm_does_not_raise_false_alarms(footprint):
    for seed in range(3):
        a = assess_site(surface_map(lambda x, y: 0.0 * x, noise_m=0.03, seed=seed), (3.0, -2.0), footprint)
        assert a.landable, a.reason


def test_plot_assessment_writes_a_png(tmp_path, footprint):
    m = surface_map(lambda x, y: box(x, y, 0.0, 0.0, 0.1, 0.2))
    a = assess_site(m, (3.0, -2.0), footprint)
    path = tmp_path / "site.png"
    plot_assessment(m, a, path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert path.stat().st_size > 10_000


def test_undecidable_assessment_serialises_and_plots(tmp_path, footprint):
    import json

    m = ElevationMap((0.0, 0.0), 1.5)
    a = assess_site(m, (0.0, 0.0), footprint)
    d = json.loads(json.dumps(a.to_dict(), allow_nan=False))
    assert d["undecidable"] and d["landing_cost"] is None and d["touchdown_xyz"][2] is None
    plot_assessment(m, a, tmp_path / "empty.png")
    assert (tmp_path / "empty.png").stat().st_size > 5_000
