"""The settled attitude in the one definition of landable: the tilt the feet square comes to rest at."""
import math

import numpy as np
import pytest

from perception.landable import Footprint, Limits, all_exceed, judge

FOOTPRINT = Footprint(feet_radius_m=0.212, foot_radius_m=0.02, belly_clearance_m=0.12, rotor_radius_m=0.4,
                      rotor_clearance_m=0.2, margin_m=0.0)
# The steps are allowed up to 6 cm here, so the settled attitude is what decides.
LIMITS = Limits(slope_deg=10.0, max_step_m=0.06, max_drop_m=0.08, max_belly_height_m=0.1,
                max_rotor_height_m=0.15, roughness_m=0.1)


def _raster(step_m: float = 0.01):
    k = math.ceil(FOOTPRINT.radius_m / step_m)
    s = np.arange(-k, k + 1) * step_m
    x, y = (a.ravel() for a in np.meshgrid(s, s))
    keep = np.hypot(x, y) <= FOOTPRINT.radius_m
    return x[keep], y[keep]


def _tilt(heights, x, y, gradient=(0.0, 0.0)) -> float:
    h = heights[None, :]
    return float(judge(x, y, h, h, h, np.asarray(gradient), FOOTPRINT, LIMITS).values["settled_tilt_deg"][0])


def test_on_a_plane_the_feet_settle_at_its_slope():
    x, y = _raster()
    assert _tilt(np.zeros_like(x), x, y) == pytest.approx(0.0, abs=1e-12)
    g = math.tan(math.radians(6.0)) * np.array([math.cos(1.0), math.sin(1.0)])
    assert _tilt(np.zeros_like(x), x, y, g) == pytest.approx(6.0, abs=1e-9)


def test_a_ledge_through_the_centre_tilts_the_vehicle_over_the_limit_its_step_and_slope_each_pass():
    # 4 cm up beyond an edge through the touchdown point: at a yaw that puts two feet on the edge line the
    # vehicle rests on them and tips to the low side, atan(h / feet radius) = 10.7 deg.
    x, y = _raster()
    h = np.where(x >= 0.0, 0.04, 0.0)
    verdict = judge(x, y, h[None], h[None], h[None], np.zeros(2), FOOTPRINT, LIMITS)
    assert verdict.values["max_step_m"][0] <= LIMITS.max_step_m
    assert verdict.values["slope_deg"][0] == 0.0
    assert verdict.values["settled_tilt_deg"][0] == pytest.approx(math.degrees(math.atan(0.04 / 0.212)), abs=0.05)
    assert not verdict.landable[0]
    # The same edge 2 cm high settles at 5.4 deg: landable.
    assert _tilt(np.where(x >= 0.0, 0.02, 0.0), x, y) == pytest.approx(math.degrees(math.atan(0.02 / 0.212)),
                                                                     abs=0.05)


def test_a_stone_under_one_foot_rocks_the_vehicle_onto_a_diagonal():
    # A 3 cm stone under the foot at yaw 0: the vehicle rests on it and the opposite foot and tips onto a
    # third, atan(h / (sqrt(2) R)); at yaws where no foot is on it, flat.
    x, y = _raster()
    h = np.where(np.hypot(x - 0.212, y) <= 0.01, 0.03, 0.0)
    assert _tilt(h, x, y) == pytest.approx(math.degrees(math.atan(0.03 / (math.sqrt(2.0) * 0.212))), abs=0.05)


def test_the_plane_and_the_steps_add_as_vectors():
    # Tipped off the 3 cm ledge the vehicle rises towards +x: on a plane rising that way too the two add (the
    # vector sum, 12.9 deg, over the limit though the slope is 5 deg and the step 3 cm); on one falling that
    # way they cancel and the vehicle resting on the ledge's top settles at the plane's 5 deg.
    x, y = _raster()
    h = np.where(x >= 0.0, 0.03, 0.0)
    step = math.atan(0.03 / 0.212)
    for sign in (1.0, -1.0):
        g = np.array([sign * math.tan(math.radians(5.0)), 0.0])
        tilt = _tilt(h, x, y, g)
        assert tilt <= math.degrees(math.atan(math.tan(step) + math.tan(math.radians(5.0)))) + 0.05
    assert _tilt(h, x, y, np.array([math.tan(math.radians(5.0)), 0.0])) > 10.0
    assert _tilt(h, x, y, np.array([-math.tan(math.radians(5.0)), 0.0])) == pytest.approx(5.0, abs=1e-9)


def test_all_exceed_agrees_with_judge_on_the_settled_attitude():
    x, y = _raster()
    rng = np.random.default_rng(3)
    rows = np.stack([np.where(x >= rng.uniform(-0.1, 0.1), rng.uniform(0.0, 0.05), 0.0) for _ in range(12)])
    worst = judge(x, y, rows, rows, rows, np.zeros(2), FOOTPRINT, LIMITS).worst_usage
    for threshold in (0.8, 1.0, 1.1):
        assert all_exceed(x, y, rows, rows, rows, np.zeros(2), FOOTPRINT, LIMITS, threshold, False) \
            == bool(np.all(worst >= threshold))


def _numpy_feet_heights(dx, dy, upper, fx, fy, reach):
    """The foot heights as numpy computed them before `_feet_heights` was compiled (the reference)."""
    h = np.empty(upper.shape[:-1] + fx.shape)
    known = np.isfinite(upper)
    for y, k in np.ndindex(fx.shape):
        under = np.hypot(dx - fx[y, k], dy - fy[y, k]) <= reach
        if dx.ndim == 1:
            cols = np.flatnonzero(under)
            top = np.max(np.where(known[:, cols], upper[:, cols], -np.inf), axis=-1, initial=-np.inf)
        else:
            top = np.max(np.where(under & known, upper, -np.inf), axis=-1)
        h[..., y, k] = np.where(np.isfinite(top), top, 0.0)
    return h


@pytest.mark.parametrize("shared", [True, False])
def test_the_compiled_foot_heights_equal_numpy_bit_for_bit(shared):
    # Unknown and infinite heights, and offsets on the 1 cm raster with foot placements on it, so columns lie
    # exactly at the reach: the compiled form's early skip must not drop any of them.
    from perception.landable import _feet_heights

    rng = np.random.default_rng(7)
    yaw = np.radians(np.arange(0.0, 90.0, 10.0))
    angle = yaw[:, None] + 0.5 * np.pi * np.arange(4)[None, :]
    for trial in range(40):
        rows, cols = int(rng.integers(1, 25)), int(rng.integers(1, 500))
        dx = rng.uniform(-0.3, 0.3, cols if shared else (rows, cols))
        dy = rng.uniform(-0.3, 0.3, dx.shape)
        radius, reach = (0.2, 0.05) if trial % 2 else (FOOTPRINT.feet_radius_m, 0.02 + 0.06)
        fx, fy = radius * np.cos(angle), radius * np.sin(angle)
        if trial % 2:
            dx, dy = np.round(dx, 2), np.round(dy, 2)
            fx, fy = np.round(fx, 2), np.round(fy, 2)
        upper = rng.normal(0.0, 0.05, (rows, cols))
        for value, share in ((np.nan, 0.1), (np.inf, 0.02), (-np.inf, 0.02)):
            upper[rng.random(upper.shape) < share] = value
        got = _feet_heights(np.atleast_2d(dx), np.atleast_2d(dy), upper, fx.ravel(), fy.ravel(), reach, shared)
        want = _numpy_feet_heights(dx, dy, upper, fx, fy, reach)
        assert got.reshape(want.shape).tobytes() == want.tobytes()


def _raster_rows(rng, hole_share: float, bump_share: float):
    """Touchdowns on a random 1 cm raster as `RasterRows` (every other cell of its middle) and the same rows
    gathered as a matrix the way the truth label used to (np.take of the flat raster)."""
    from perception.landable import RasterRows

    k = math.ceil(FOOTPRINT.radius_m / 0.01)
    n = 2 * k + 1
    s = np.arange(-k, k + 1) * 0.01
    sx, sy = np.meshgrid(s, s)
    keep = np.hypot(sx, sy).ravel() <= FOOTPRINT.radius_m
    side = n + 12
    raster = np.where(rng.random((side, side)) < bump_share, rng.uniform(0.0, 0.12, (side, side)),
                      rng.normal(0.0, 0.004, (side, side)))
    for value in (np.nan, np.inf, -np.inf):
        raster[rng.random(raster.shape) < hole_share] = value
    r0, c0 = (a.ravel() for a in np.meshgrid(np.arange(0, 13, 2), np.arange(0, 13, 2), indexing="ij"))
    dr, dc = np.divmod(np.flatnonzero(keep), n)
    base, offsets = (r0 * side + c0).astype(np.int64), (dr * side + dc).astype(np.int64)
    flat = raster.ravel()
    return (RasterRows(flat, base, offsets), np.take(flat, base[:, None] + offsets[None, :]),
            sx.ravel()[keep], sy.ravel()[keep])


@pytest.mark.parametrize("hole_share", [0.0, 0.002])
def test_raster_rows_answer_as_the_gathered_matrix(hole_share):
    # The zone maxima read from the raster are the matrix's numbers bit for bit (with unknown and infinite
    # cells: the raster form must hand those rows to the matrix's own answer), and all_exceed's verdict the
    # same at every threshold.
    from perception.landable import _zone_max, _Zones

    rng = np.random.default_rng(11)
    verdicts = []
    for trial in range(15):
        rows, matrix, dx, dy = _raster_rows(rng, hole_share, (0.0, 0.0005, 0.002, 0.01, 0.05)[trial % 5])
        assert rows.gather().tobytes() == matrix.tobytes()
        zones = _Zones(np.hypot(dx, dy), FOOTPRINT)
        for mask in (zones.disc, zones.feet, zones.belly, zones.rotor):
            for negate in (False, True):
                assert _zone_max(rows, mask, negate).tobytes() == _zone_max(matrix, mask, negate).tobytes()
        gradient = rng.normal(0.0, 0.05, 2)
        for threshold in (0.5, 1.0, 1.1, 1.5):
            for strict in (False, True):
                verdict = all_exceed(dx, dy, matrix, matrix, matrix, gradient, FOOTPRINT, LIMITS, threshold, strict)
                assert all_exceed(dx, dy, rows, rows, rows, gradient, FOOTPRINT, LIMITS, threshold, strict) == verdict
                verdicts.append(verdict)
    assert 0 < sum(verdicts) < len(verdicts)  # both verdicts were asked for
