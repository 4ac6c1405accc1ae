import dataclasses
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
    # Above 1 by the noise: the steps and heights a noisy pad reads, belly and rotor heights judged a few
    # standard errors on the unsafe side.
    assert 1.0 <= a.landing_cost < 2.1 and a.confidence > 0.8  # six checks now, the drop-off check added
    limits = a.metrics["limits"]
    assert all(a.metrics[k] < 0.5 * limits[k] for k in ("max_step_m", "max_drop_m", "max_belly_height_m",
                                                         "max_rotor_height_m", "roughness_m"))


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
    # noise draws; the spread inside the peak's cells beyond the noise floor puts it back over 4 cm,
    # and so do the peak's 2.5 cm sub-cells.
    r_foot = footprint.feet_radius_m + 0.013  # on the centre of the 5 cm cell the foot stands in
    m = surface_map(lambda x, y: np.maximum(0.0, 0.052 * (1.0 - np.abs(x - r_foot) / 0.05)) * (np.abs(y) < 0.1),
                    noise_m=0.002, density=8000, seed=seed)
    ridge = (np.abs(m.cell_centers()[1] + 2.0) < 0.1) & (np.abs(m.cell_centers()[0] - 3.0 - r_foot) < 0.05)
    assert np.nanmax(np.where(ridge, m.mean, np.nan)) < 0.04  # no cell mean reaches the limit
    a = assess_site(m, (3.0, -2.0), footprint, AssessConfig(shift_radius_m=0.0))
    assert not a.landable and "foot" in a.reason
    # The peak's sub-cells stand out of their cells' means and are judged on their own as well.
    sub_cells_alone = assess_site(m, (3.0, -2.0), footprint, AssessConfig(shift_radius_m=0.0, peak_spread_k=0.0))
    assert not sub_cells_alone.landable and sub_cells_alone.metrics["max_step_m"] > 0.04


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
    # (Its verdict is no longer landable: the upper envelope reads the ledge's top edge over the ramp.)
    assert wide_scale.metrics["slope_deg"] > 3.0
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
    # Platform 6 cm high for x < 0.35 (a step under a foot, within the drop allowed under the rotors).
    # In the strip 0.2 < x < 0.3 under the feet ring each
    # cell got a single return, too few for a height: such a cell is bounded by its direct
    # neighbours (all on the platform), not by the ground two cells off beyond the edge.
    # With no return at all the strip may be a shadow hiding that drop.
    def platform(x, y):
        return np.where(x < 0.35, 0.06, 0.0)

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
                                  np.full(one_each.sum(), 0.06)]))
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


def lattice_map(height, center=(3.0, -2.0), per_sub_cell=2, noise_m=0.01) -> ElevationMap:
    """A map of points on a regular lattice, `per_sub_cell` x `per_sub_cell` in every 2.5 cm sub-cell,
    at `height(x, y)` (relative to the centre) plus +-noise_m in a balanced pattern: every sub-cell's and
    cell's mean is the surface's mean over it, and every spread is noise_m on level ground."""
    m = ElevationMap(center, half_size_m=1.5)
    step = 0.025 / per_sub_cell
    g = -1.5 + (np.arange(int(round(3.0 / step))) + 0.5) * step
    x, y = np.meshgrid(g, g)
    sign = np.where((np.arange(x.shape[0])[:, None] + np.arange(x.shape[1])[None, :]) % 2 == 0, 1.0, -1.0)
    z = height(x, y) + noise_m * sign
    m.add_points(np.column_stack([x.ravel() + center[0], y.ravel() + center[1], z.ravel()]))
    return m


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_spot_between_the_grid_points_is_found_by_the_local_refinement(footprint, seed):
    # Two 1 m walls leave a corridor 0.8 m wide whose axis lies half way between the 5 cm grid points:
    # every grid candidate has a wall inside its rotor ring, the points 1-2 cm off the grid do not.
    axis, half = 0.025, 0.40
    m = surface_map(lambda x, y: np.where(np.abs(x - axis) > half, 1.0, 0.0), noise_m=0.005, density=16000, seed=seed)
    grid_only = assess_site(m, (3.0, -2.0), footprint, AssessConfig(refine_step_m=0.0))
    assert not grid_only.landable and "rotors" in grid_only.reason
    a = assess_site(m, (3.0, -2.0), footprint)
    assert a.landable, a.reason
    dx = a.touchdown_xyz[0] - 3.0
    assert abs(dx - axis) <= 0.005 + 1e-9            # off the grid, on the corridor's axis
    assert half - abs(dx - axis) > footprint.rotor_radius_m  # the bare airframe is clear of both walls
    assert a.metrics["shift_m"] <= 0.2 + 1e-9


def test_a_cell_across_the_feet_ring_border_is_judged_on_its_returns_inside(footprint):
    # A 12 cm block fills the outer half of the cells at x 0.25-0.30 m: their outer sub-cells lie beyond
    # the margin-widened feet ring (0.282 m), under the rotors, where 12 cm is allowed; their inner
    # sub-cells are level. The whole cell's mean (6 cm) would read as a step under a foot.
    config = AssessConfig(shift_radius_m=0.0)
    outside = lattice_map(lambda x, y: np.where((x >= 0.275) & (x < 0.30) & (np.abs(y) < 0.05), 0.12, 0.0))
    a = assess_site(outside, (3.0, -2.0), footprint, config)
    assert footprint.feet_outer_radius_m == pytest.approx(0.282, abs=0.001)
    assert a.landable, a.reason
    assert a.metrics["max_step_m"] < 0.02 and a.metrics["max_rotor_height_m"] == pytest.approx(0.12 + 0.015, abs=0.01)
    # One sub-cell further in, the block is under the feet.
    inside = lattice_map(lambda x, y: np.where((x >= 0.25) & (x < 0.275) & (np.abs(y) < 0.05), 0.12, 0.0))
    b = assess_site(inside, (3.0, -2.0), footprint, config)
    assert not b.landable and "foot" in b.reason and b.metrics["max_step_m"] > 0.1


def test_a_sub_cell_standing_out_of_its_cell_is_a_step_under_a_foot(footprint):
    # A 7 cm knob fills one 2.5 cm sub-cell in the feet ring: its cell's mean reads 1.75 cm and even with
    # the cell's spread beyond the noise the cell stays under the 4 cm step limit; the sub-cell does not.
    knob = lattice_map(lambda x, y: np.where((x >= 0.20) & (x < 0.225) & (y >= 0.0) & (y < 0.025), 0.07, 0.0),
                       per_sub_cell=2, noise_m=0.002)
    iy, ix = int((-2.0 + 0.01 - knob.origin_xy[1]) // knob.cell_m), int((3.21 - knob.origin_xy[0]) // knob.cell_m)
    assert knob.mean[iy, ix] == pytest.approx(0.0175, abs=0.001)
    a = assess_site(knob, (3.0, -2.0), footprint, AssessConfig(shift_radius_m=0.0))
    assert not a.landable and "foot" in a.reason
    assert a.metrics["max_step_m"] > 0.06
    # Without it (a 3 cm knob, within the limit) the site is landable: the check is the knob's height.
    low = lattice_map(lambda x, y: np.where((x >= 0.20) & (x < 0.225) & (y >= 0.0) & (y < 0.025), 0.03, 0.0),
                      per_sub_cell=2, noise_m=0.002)
    assert assess_site(low, (3.0, -2.0), footprint, AssessConfig(shift_radius_m=0.0)).landable


def test_belly_heights_are_judged_a_few_standard_errors_on_the_unsafe_side(footprint):
    # A 7.5 cm block under the belly (limit 8 cm) seen with 4 returns per cell and 1 cm of noise: its
    # mean is 7.5 cm, 1.5 standard errors above that (0.75 cm) it breaks the limit.
    block = lattice_map(lambda x, y: np.where((np.abs(x) < 0.05) & (np.abs(y) < 0.05), 0.075, 0.0),
                        per_sub_cell=1, noise_m=0.01)
    a = assess_site(block, (3.0, -2.0), footprint, AssessConfig(shift_radius_m=0.0))
    assert not a.landable and "belly" in a.reason
    assert a.metrics["max_belly_height_m"] == pytest.approx(0.075 + 1.5 * 0.01 / 2, abs=0.002)
    # Its mean is under the limit: "not landable" is not decided either (swept again, then bad); a block
    # whose mean is a standard error over the limit is decided.
    assert a.undecidable and "within the measurement noise" in a.reason, a.reason
    taller = lattice_map(lambda x, y: np.where((np.abs(x) < 0.05) & (np.abs(y) < 0.05), 0.086, 0.0),
                         per_sub_cell=1, noise_m=0.01)
    b = assess_site(taller, (3.0, -2.0), footprint, AssessConfig(shift_radius_m=0.0))
    assert not b.landable and not b.undecidable and "belly" in b.reason, b.reason
    plain = assess_site(block, (3.0, -2.0), footprint, AssessConfig(shift_radius_m=0.0, margin_sigmas=0.0))
    assert plain.landable, plain.reason
    assert plain.metrics["max_belly_height_m"] == pytest.approx(0.075, abs=0.002)


def test_the_positional_margin_grows_with_the_reported_uncertainty_from_the_footprints(footprint):
    from perception.assess import positional_margin_m

    m = surface_map(lambda x, y: 0.0 * x, noise_m=0.01)
    assert positional_margin_m(m, footprint, AssessConfig()) == footprint.margin_m
    # Points fused without their sensor origin carry no range: only the position term counts.
    config = AssessConfig(attitude_sigma_rad=0.002, position_sigma_m=0.03)
    assert positional_margin_m(m, footprint, config) == pytest.approx(math.hypot(0.05, 1.5 * 0.03))
    ranged = ElevationMap((3.0, -2.0), half_size_m=1.5)
    ranged.add_points(np.array([[3.0 + dx, -2.0, 0.0] for dx in np.linspace(-1, 1, 50)]), origin_m=(3.0, -2.0, 6.0))
    assert ranged.mean_range_m == pytest.approx(np.mean(np.hypot(np.linspace(-1, 1, 50), 6.0)))
    assert positional_margin_m(ranged, footprint, config) == pytest.approx(
        math.hypot(0.05, 1.5 * math.hypot(0.002 * ranged.mean_range_m, 0.03)))
    a = assess_site(m, (3.0, -2.0), footprint, config)
    assert a.landable and a.metrics["margin_m"] == pytest.approx(math.hypot(0.05, 0.045))


def test_small_rubble_is_read_on_its_upper_envelope_not_its_cell_mean(footprint):
    """Issue 25: 6 cm rubble whose cell means read 3.4 cm against the 4 cm step limit was landed on.
    A ring of 6 cm ridges, each a wedge 5 cm wide under the feet: a cell mean reads about half of it; the
    cell's highest return, less what 1 cm of range noise alone puts above a surface, reads over 4 cm."""
    def ridges(x, y):
        r = np.hypot(x, y)
        ring = (r > 0.16) & (r < 0.30)
        u = np.mod(np.degrees(np.arctan2(y, x)), 20.0) / 20.0 * 2.0 * np.pi * r  # arc length within a sector
        return np.where(ring, np.maximum(0.0, 0.06 * (1.0 - np.abs(u - 0.05) / 0.025)), 0.0)

    m = surface_map(ridges, noise_m=0.01, density=4000)
    mean_only = np.nanmax(np.where(np.isfinite(m.mean), m.mean - 0.0, np.nan)[m.count >= 3])
    assert mean_only < 0.045  # what the cell means alone see
    a = assess_site(m, (3.0, -2.0), footprint, AssessConfig(shift_radius_m=0.0))
    assert not a.landable and "foot" in a.reason and a.metrics["max_step_m"] > 0.04, a.reason
    # The same map without the ridges is landable: the envelope is not the noise.
    assert assess_site(surface_map(lambda x, y: 0.0 * x, noise_m=0.01, density=4000), (3.0, -2.0), footprint,
                       AssessConfig(shift_radius_m=0.0)).landable


def test_a_pedestal_barely_larger_than_the_airframe_is_not_landable(footprint):
    """Issue 25: a 28 cm block whose flat top was a little larger than the feet ring was landed on: the
    footprint's rotors reached over its edge. A top wide enough for the whole footprint is landable."""
    for half_m, landable in ((0.30, False), (0.65, True)):
        m = surface_map(lambda x, y: np.where((np.abs(x) < half_m) & (np.abs(y) < half_m), 0.28, 0.0))
        a = assess_site(m, (3.0, -2.0), footprint, AssessConfig(shift_radius_m=0.0))
        assert a.landable == landable, (half_m, a.reason)
        if not landable:
            assert "drop under the footprint" in a.reason or "foot" in a.reason


def test_a_landable_spot_below_the_stated_confidence_is_undecidable_never_landable(footprint):
    """A 9 deg plane passes the 10 deg limit by 10 %, but a quarter of the footprint was not seen:
    confidence 0.75 x 0.6 = 0.45, under min_confidence; the site is undecidable (the mission sweeps again,
    then counts it bad). Stated lower, the same spot is landable; a gentler plane is landable as it is."""
    def unseen_quarter(x, y):
        return ~((x > 0.0) & (y > 0.0) & (np.hypot(x, y) < 0.6))

    m = surface_map(lambda x, y: math.tan(math.radians(9.0)) * x, noise_m=0.002, keep=unseen_quarter)
    config = AssessConfig(shift_radius_m=0.0)
    a = assess_site(m, (3.0, -2.0), footprint, config)
    assert not a.landable and a.undecidable and a.reason.startswith("confidence"), a.reason
    assert 0.7 <= a.metrics["coverage"] < 0.8 and a.confidence < config.min_confidence
    b = assess_site(m, (3.0, -2.0), footprint, dataclasses.replace(config, min_confidence=0.4))
    assert b.landable and not b.undecidable and b.confidence == pytest.approx(a.confidence)
    gentle = surface_map(lambda x, y: math.tan(math.radians(5.0)) * x, noise_m=0.002, keep=unseen_quarter)
    assert assess_site(gentle, (3.0, -2.0), footprint, config).landable


def test_the_touchdown_stays_inside_the_site_circle_whatever_the_reported_position_bias(footprint):
    """The estimate's position bias moves the map and the touchdown alike, not the site's circle: the spot is
    chosen inside the circle less the bias's margin_sigmas (on both axes), so it is inside the circle in the
    world (issue 25: seed 14's ledge, landed outside the circle it was asked about)."""
    m = surface_map(lambda x, y: box(x, y, 0.4, 0.0, 0.08, 0.3))  # the nearest spot is 9 cm off the centre
    config = AssessConfig()
    for sigma in (0.0, 0.02, 0.04, 0.05):  # circles of 0.2, 0.158, 0.115 and 0.094 m
        a = assess_site(m, (3.0, -2.0), footprint, dataclasses.replace(config, position_bias_sigma_m=sigma))
        assert a.landable and a.metrics["shift_m"] <= config.shift_radius_m - math.sqrt(2.0) * 1.5 * sigma
    # A circle of 0.073 m holds no spot; one of none is the nominal point alone.
    for sigma in (0.06, config.shift_radius_m / (math.sqrt(2.0) * 1.5)):
        assert not assess_site(m, (3.0, -2.0), footprint, dataclasses.replace(config, position_bias_sigma_m=sigma)).landable


def test_a_spot_that_misses_a_limit_by_less_than_the_stated_confidence_is_undecidable(footprint):
    """The mirror of the rule above: an 11 deg plane fails the 10 deg limit by 10 %, with a quarter of the
    footprint unseen: confidence 0.75 x 0.6 = 0.45, so "not landable" is not decided either (swept again,
    then counted bad). Seen whole, or steeper, it is decided not landable."""
    def unseen_quarter(x, y):
        return ~((x > 0.0) & (y > 0.0) & (np.hypot(x, y) < 0.6))

    config = AssessConfig(shift_radius_m=0.0)
    m = surface_map(lambda x, y: math.tan(math.radians(11.0)) * x, noise_m=0.002, keep=unseen_quarter)
    a = assess_site(m, (3.0, -2.0), footprint, config)
    assert not a.landable and a.undecidable and a.reason.startswith("slope"), a.reason
    assert 0.7 <= a.metrics["coverage"] < 0.8 and a.confidence < config.min_confidence
    whole = assess_site(surface_map(lambda x, y: math.tan(math.radians(11.0)) * x, noise_m=0.002), (3.0, -2.0),
                        footprint, config)
    assert not whole.landable and not whole.undecidable and whole.confidence >= config.min_confidence
    steep = surface_map(lambda x, y: math.tan(math.radians(14.0)) * x, noise_m=0.002, keep=unseen_quarter)
    b = assess_site(steep, (3.0, -2.0), footprint, config)
    assert not b.landable and not b.undecidable, b.reason


@pytest.mark.parametrize("seed", range(6))
def test_range_noise_alone_is_never_a_decided_step_or_dip(footprint, seed):
    """Level ground at 3 cm of range noise, 7 returns a cell (the suite's noisiest sites): the lowest of
    hundreds of sub-cell means read 4-5 cm dips under the feet, and steps read 1-6 mm over the 4 cm limit,
    one standard error of a cell's mean being 1.1 cm. Noise alone is never decided not landable: it is
    landable, or undecidable (swept again). A 10 cm ledge across the feet seen as noisily is decided."""
    level = surface_map(lambda x, y: 0.0 * x, noise_m=0.03, density=2800, seed=seed)
    a = assess_site(level, (3.0, -2.0), footprint, AssessConfig(shift_radius_m=0.0))
    assert a.landable or a.undecidable, a.reason
    assert a.metrics["max_drop_m"] < AssessConfig().max_foot_step_m, a.metrics["max_drop_m"]
    ledge = surface_map(lambda x, y: np.where(x > 0.18, -0.10, 0.0), noise_m=0.03, density=2800, seed=seed)
    b = assess_site(ledge, (3.0, -2.0), footprint, AssessConfig(shift_radius_m=0.0))
    assert not b.landable and not b.undecidable and ("foot" in b.reason or "drop" in b.reason), b.reason
