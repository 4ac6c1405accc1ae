"""The compiled assessment kernels against the numpy expressions they replace, to the bit."""
import contextlib
import dataclasses
import math
import warnings

import numpy as np
import pytest

from perception import ElevationMap, assess
from perception import assess_kernels as kernels


def same_bits(a, b) -> bool:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a.shape == b.shape and np.array_equal(a.view(np.int64), b.view(np.int64))


@pytest.mark.parametrize("n", [0, 1, 7, 8, 9, 15, 16, 17, 127, 128, 129, 200, 255, 256, 257, 1000, 4099, 100003])
def test_row_sum_is_numpys_sum(n):
    rng = np.random.default_rng(n)
    # Magnitudes far apart make every change of summation order visible.
    a = rng.normal(size=n) * 10.0 ** rng.integers(-8, 9, n)
    stack = kernels.sum_stack()
    assert same_bits(kernels.row_sum(a, stack), a.sum())
    assert same_bits(kernels.row_sum(-np.zeros(n), stack), (-np.zeros(n)).sum())  # 0.0, not -0.0


def tukey_reference(plane, x, y, z, centers, k, used, c):
    """The numpy expressions `tukey_normal_equations` replaces (assess._tukey_refine before it)."""
    cx, cy = np.repeat(centers[:, 0], k), np.repeat(centers[:, 1], k)
    dx, dy = x[None, :] - cx[:, None], y[None, :] - cy[:, None]
    rows_used = np.repeat(used, k, axis=0)
    u = (z[None, :] - (plane[:, :1] * dx + plane[:, 1:2] * dy + plane[:, 2:])) / c
    w = np.where(rows_used & (np.abs(u) < 1.0), (1.0 - u * u) ** 2, 0.0)
    wx, wy = w * dx, w * dy
    sxx, sxy, syy = (wx * dx).sum(1), (wx * dy).sum(1), (wy * dy).sum(1)
    sx, sy, s1 = wx.sum(1), wy.sum(1), w.sum(1)
    lhs = np.stack([np.stack([sxx, sxy, sx], 1), np.stack([sxy, syy, sy], 1),
                    np.stack([sx, sy, s1], 1)], 1) + 1e-9 * np.eye(3)
    rhs = np.stack([(wx * z).sum(1), (wy * z).sum(1), (w * z).sum(1)], 1)
    r = z[None, :] - (plane[:, :1] * dx + plane[:, 1:2] * dy + plane[:, 2:])
    loss = np.where(rows_used, np.minimum(r * r, (0.5 * c) ** 2), 0.0).sum(1)
    return lhs, rhs, loss


def random_fit(seed, cells):
    rng = np.random.default_rng(seed)
    n, k = 7, 3
    x, y = rng.uniform(-0.6, 0.6, cells), rng.uniform(-0.6, 0.6, cells)
    z = 0.05 * x - 0.02 * y + rng.normal(0.0, 0.02, cells) + np.where(x > 0.2, 0.1, 0.0)
    centers = rng.uniform(-0.1, 0.1, (n, 2))
    used = rng.random((n, cells)) < 0.8
    plane = np.column_stack([rng.normal(0.0, 0.1, n * k), rng.normal(0.0, 0.1, n * k), rng.normal(0.0, 0.02, n * k)])
    plane[1] = np.nan  # a NaN plane gives no weight anywhere and a NaN loss
    return plane, x, y, z, centers, k, used


@pytest.mark.parametrize("seed,cells", [(0, 5), (1, 64), (2, 177), (3, 300)])
def test_tukey_normal_equations_and_truncated_losses_are_the_numpy_ones(seed, cells):
    plane, x, y, z, centers, k, used = random_fit(seed, cells)
    c = 0.02
    lhs, rhs, loss = tukey_reference(plane, x, y, z, centers, k, used, c)
    got_lhs, got_rhs = np.empty((len(plane), 3, 3)), np.empty((len(plane), 3))
    kernels.tukey_normal_equations(plane, x, y, z, centers, k, used, c, got_lhs, got_rhs, np.empty((9, cells)))
    assert same_bits(got_lhs, lhs) and same_bits(got_rhs, rhs)
    got_loss = np.empty(len(plane))
    kernels.truncated_losses(plane, x, y, z, centers, k, used, 0.5 * c, got_loss, np.empty(cells))
    assert same_bits(got_loss, loss)



def test_within_mask_is_numpys_hypot_test_on_and_near_the_circle():
    rng = np.random.default_rng(4)
    a = rng.uniform(-1.0, 1.0, (40, 2))
    angle = rng.uniform(0.0, 2.0 * np.pi, 3000)
    # Points on the circle to rounding, and a spread around it: every branch of the exact test.
    b = a[rng.integers(0, 40, 3000)] + 0.3 * np.column_stack([np.cos(angle), np.sin(angle)]) * (
        1.0 + np.where(rng.random(3000) < 0.5, rng.normal(0.0, 1e-15, 3000), rng.normal(0.0, 0.2, 3000)))[:, None]
    b[:5] = a[:5]  # distance 0
    got = np.empty((40, 3000), bool)
    kernels.within_mask(a[:, 0].copy(), a[:, 1].copy(), b[:, 0].copy(), b[:, 1].copy(), 0.3, got)
    ref = np.hypot(b[None, :, 0] - a[:, :1], b[None, :, 1] - a[:, 1:]) <= 0.3
    assert np.array_equal(got, ref)
    assert 0 < np.count_nonzero(np.abs(np.hypot(b[None, :, 0] - a[:, :1], b[None, :, 1] - a[:, 1:]) - 0.3) < 1e-15)


def test_hypothesis_pairs_and_scores_are_the_numpy_ones(seed=5):
    rng = np.random.default_rng(seed)
    cells, h, n = 150, 64, 9
    x, y = rng.uniform(-0.6, 0.6, cells), rng.uniform(-0.6, 0.6, cells)
    x[-1], y[-1] = 5.0, 5.0  # isolated: its triples take points outside the radius
    z = np.where(x > 0.1, 0.05, 0.0) + rng.normal(0.0, 0.01, cells)
    known = rng.random(cells) < 0.85
    idx = np.flatnonzero(known)
    first = rng.choice(idx, h)
    first[0] = idx[-1]
    keys = rng.random((h, len(idx)))
    near = np.hypot(x[idx][None, :] - x[first][:, None], y[idx][None, :] - y[first][:, None]) <= 0.3
    pick = np.empty((h, 2), np.int64)
    kernels.hypothesis_pairs(x[idx], y[idx], np.searchsorted(idx, first), 0.3, keys, pick)
    assert np.array_equal(pick, np.argsort(keys + ~near, axis=1)[:, :2])

    ga, gb, g0 = rng.normal(0.0, 0.1, h), rng.normal(0.0, 0.1, h), rng.normal(0.0, 0.03, h)
    valid = rng.random(h) < 0.9
    used = (rng.random((n, cells)) < 0.6) & known
    loss = np.where(known[:, None], np.minimum((z[:, None] - (ga * x[:, None] + gb * y[:, None] + g0)) ** 2, 1e-4),
                    0.0)
    loss[:, ~valid] = 1e9
    score = np.empty((n, h))
    kernels.hypothesis_scores(x, y, z, known, ga, gb, g0, valid, 0.01, used, np.empty((cells, h)), score)
    assert same_bits(score, np.einsum("nc,ch->nh", used.astype(float), loss))


def site_and_planes(seed, shift_radius_m=0.2):
    """A noisy site with a step, holes and a rock, its cells, candidates and their planes (as assess_site)."""
    from sim.world.contents import vehicle_footprint
    from tests.unit.perception.worlds import MODELS
    import mujoco

    rng = np.random.default_rng(seed)
    footprint = vehicle_footprint(mujoco.MjModel.from_xml_path(str(MODELS / "quadrotor.xml")))
    config = assess.AssessConfig(shift_radius_m=shift_radius_m)
    m = ElevationMap((3.0, -2.0), half_size_m=1.5)
    xy = rng.uniform(-1.5, 1.5, (60000, 2))
    xy = xy[np.hypot(xy[:, 0] - 0.3, xy[:, 1] + 0.2) > 0.12]  # a hole (shadow)
    z = (0.05 * xy[:, 0] + np.where(xy[:, 1] > 0.25, 0.06, 0.0) + rng.normal(0.0, 0.01, len(xy))
         + np.where(np.hypot(xy[:, 0] + 0.2, xy[:, 1]) < 0.04, 0.05, 0.0))
    m.add_points(np.column_stack([xy + (3.0, -2.0), z]))
    nominal = np.array([3.0, -2.0])
    fp = dataclasses.replace(footprint, margin_m=assess.positional_margin_m(m, footprint, config))
    fit_radius = config.plane_radius_factor * fp.radius_m
    reach = max(fit_radius, fp.radius_m) + config.shift_radius_m
    site = assess._site_cells(m, nominal, reach, fp.radius_m + config.shift_radius_m, config)
    centers = assess._candidate_centers(nominal, config)
    plane = assess._planes(site, centers, fit_radius, fp, config)
    plane[3] = np.nan  # an undecidable candidate
    plane[5, :2] += rng.normal(0.0, 0.05, 2)  # a tilted one
    return site, centers, plane, fp, config


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("sub_cells", [True, False])
def test_evaluate_is_the_numpy_one_to_the_bit(seed, sub_cells):
    site, centers, plane, fp, config = site_and_planes(seed)
    assert len(site["distinct_cell"]) and np.isfinite(site["hole_low"]).any()
    got = assess._evaluate(site, centers, plane, fp, config, sub_cells=sub_cells)
    ref = ref_evaluate(site, centers, plane, fp, config, sub_cells=sub_cells)
    for key in ("used", "in_footprint", "decidable", "landable"):
        assert np.array_equal(got[key], ref[key]), key
    for key in ("coverage", "worst_usage"):
        assert same_bits(got[key], ref[key]), key
    for group in ("m", "usage"):
        for key in ref[group]:
            assert same_bits(got[group][key], ref[group][key]), (group, key)


# ---- the numpy `assess._evaluate` that `evaluate_cells` replaced, verbatim but for the names


def ref_zone(r: np.ndarray, footprint) -> np.ndarray:
    """Zone of a distance from the touchdown point: 0 belly, 1 feet, 2 rotors, 3 outside the footprint."""
    return ((r >= footprint.belly_radius_m).astype(np.int8) + (r > footprint.feet_outer_radius_m)
            + (r > footprint.radius_m))



def ref_evaluate(site, centers, plane, footprint, config, sub_cells=True):
    """Metrics, limit usage and verdict of every candidate touchdown point (rows of `centers`) on its plane.

    A cell belongs to the zone its centre lies in. With `sub_cells`, a cell across a zone border is judged,
    for each zone its sub-cells reach, on the returns of those sub-cells alone (when they hold at least
    `min_points_per_cell`; else the whole cell, in its centre's zone only), and every distinct sub-cell
    (`_site_cells`) is judged on its own as well, less margin_sigmas of its noise.
    """
    x, y, z, known = site["x"], site["y"], site["z"], site["known"]
    dx = x[None, :] - centers[:, :1]
    dy = y[None, :] - centers[:, 1:]
    r = np.hypot(dx, dy)
    zone = ref_zone(r, footprint)
    in_footprint = zone < 3
    used = in_footprint & known[None, :]
    coverage = used.sum(1) / np.maximum(in_footprint.sum(1), 1)
    level = plane[:, :1] * dx + plane[:, 1:2] * dy + plane[:, 2:]
    residual = np.where(used, z[None, :] - level, np.nan)
    # A lidar shadow hides what lies below the line of sight past its occluder, so an
    # unknown cell may hide a drop down to the lowest known height around its hole (the
    # ground behind a ledge), never something taller than the visible occluder. Feet are
    # checked against that drop; unknown cells never count as coverage.
    hidden_drop = np.where(in_footprint & ~known[None, :], site["hole_low"][None, :] - level, np.nan)
    # Value margins: belly and rotor heights are judged margin_sigmas standard errors of their cell's
    # mean on the unsafe side (feet cells are not: see docs/perception.md, "Value margins").
    sigma = site["floor"] / np.sqrt(np.maximum(site["count"], 1))
    values = [residual + config.margin_sigmas * sigma[None, :],
              np.fmax(np.abs(residual) + config.peak_spread_k * site["peak_excess"][None, :], np.abs(hidden_drop)),
              residual + config.margin_sigmas * sigma[None, :]]
    if sub_cells:
        border = np.zeros_like(in_footprint)
        for edge in (footprint.belly_radius_m, footprint.feet_outer_radius_m, footprint.radius_m):
            border |= np.abs(r - edge) < site["sub_reach"]
        zone = np.where(border, 4, zone)  # judged below, sub-cell by sub-cell
    with ref_quiet_nan_warnings():
        worst = [ref_nanmax(np.where(zone == k, v, np.nan)) for k, v in enumerate(values)]
    if sub_cells:
        worst = [np.fmax(w, b) for w, b in zip(worst, ref_border_cells(site, centers, plane, border, footprint,
                                                                     config, values, hidden_drop))]
        worst = [np.fmax(w, d) for w, d in zip(worst, ref_distinct_subcells(site, centers, plane, footprint))]
    support = r <= footprint.feet_outer_radius_m
    with ref_quiet_nan_warnings():
        m = {
            "coverage": coverage,
            "slope_deg": np.degrees(np.arctan(np.hypot(plane[:, 0], plane[:, 1]))),
            "roughness_m": np.sqrt(np.nanmean(np.where(support, residual, np.nan) ** 2, axis=1)),
            "max_step_m": np.where(np.isfinite(worst[1]), worst[1], 0.0),
            "max_belly_height_m": np.where(np.isfinite(worst[0]), worst[0], 0.0),
            "max_rotor_height_m": np.where(np.isfinite(worst[2]), worst[2], 0.0),
        }
    m = assess.with_landable_checks(site, centers, plane, footprint, config, m)  # numpy on both sides
    limits = assess._limits(footprint, config)
    # The whole map tilts with the estimate's attitude error, so the slope is judged on its unsafe side.
    judged = dict(m, slope_deg=m["slope_deg"] + math.degrees(config.margin_sigmas * config.attitude_sigma_rad))
    usage = {k: judged[k] / v if v > 0 else np.where(judged[k] > 0, np.inf, 0.0) for k, v in limits.items()}
    worst_usage = np.max(np.stack(list(usage.values())), axis=0)
    decidable = coverage >= config.min_coverage
    return {"plane": plane, "used": used, "in_footprint": in_footprint, "coverage": coverage, "m": m,
            "usage": usage, "worst_usage": worst_usage, "decidable": decidable,
            "landable": decidable & (worst_usage <= 1.0)}



def ref_border_cells(site: dict, centers: np.ndarray, plane: np.ndarray, border: np.ndarray, footprint,
                  config, values: list, hidden_drop: np.ndarray) -> list:
    """Per candidate and zone, the worst value of the cells across a zone border (`border`), each judged
    in every zone its sub-cells lie in on those sub-cells' returns (whole-cell values where too few)."""
    k, i = np.nonzero(border)
    out = [np.full(len(centers), np.nan) for _ in range(3)]
    if not len(k):
        return out
    sx = site["x"][i][:, None] + site["sub_dx"] - centers[k, :1]
    sy = site["y"][i][:, None] + site["sub_dy"] - centers[k, 1:]
    sub_zone = ref_zone(np.hypot(sx, sy), footprint)
    cdx, cdy = site["x"][i] - centers[k, 0], site["y"][i] - centers[k, 1]
    centre_zone = ref_zone(np.hypot(cdx, cdy), footprint)
    level = plane[k, 0] * cdx + plane[k, 1] * cdy + plane[k, 2]
    n_all, s_all, q_all = site["sub_n"][i], site["sub_sum"][i], site["sub_sumsq"][i]
    for zone in range(3):
        inside = sub_zone == zone
        n = np.where(inside, n_all, 0.0).sum(1)
        enough = n >= config.min_points_per_cell
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.where(inside, s_all, 0.0).sum(1) / n
            spread = np.sqrt(np.maximum(np.where(inside, q_all, 0.0).sum(1) / n - mean * mean, 0.0))
        res = mean + site["z_ref"] - level
        if zone == 1:
            v = np.abs(res) + config.peak_spread_k * assess._peak_excess(spread, n, site["floor"])
        else:
            v = res + config.margin_sigmas * site["floor"] / np.sqrt(np.maximum(n, 1))
        # Too few returns inside: the whole cell's value, in the zone of its centre only.
        v = np.where(enough, v, np.where(centre_zone == zone, values[zone][k, i], np.nan))
        if zone == 1:  # a shadow's hidden drop stays with the cell's centre
            v = np.fmax(v, np.where(centre_zone == zone, np.abs(hidden_drop[k, i]), np.nan))
        ok = np.isfinite(v)
        np.fmax.at(out[zone], k[ok], v[ok])
    return out



def ref_distinct_subcells(site: dict, centers: np.ndarray, plane: np.ndarray, footprint) -> list:
    """Per candidate and zone, the worst distinct sub-cell (`_site_cells`), less margin_sigmas of its noise."""
    i = site["distinct_cell"]
    out = [np.full(len(centers), np.nan) for _ in range(3)]
    if not len(i):
        return out
    sx = site["x"][i][None, :] + site["distinct_dx"][None, :] - centers[:, :1]
    sy = site["y"][i][None, :] + site["distinct_dy"][None, :] - centers[:, 1:]
    zone = ref_zone(np.hypot(sx, sy), footprint)
    res = site["distinct_mean"][None, :] - (plane[:, :1] * sx + plane[:, 1:2] * sy + plane[:, 2:])
    noise = site["distinct_noise"][None, :]
    with ref_quiet_nan_warnings():
        for k, v in ((0, res - noise), (1, np.abs(res) - noise), (2, res - noise)):
            out[k] = np.nanmax(np.where(zone == k, v, np.nan), axis=1)
    return out



@contextlib.contextmanager
def ref_quiet_nan_warnings():
    """All-NaN rows (candidates with no known cell) are expected; silence numpy about them."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", category=RuntimeWarning)
        yield


def ref_nanmax(a: np.ndarray) -> np.ndarray:
    """Row maxima ignoring NaN; 0 for rows with nothing in that zone (nothing can touch)."""
    return np.where(np.all(np.isnan(a), axis=1), 0.0, np.nanmax(np.where(np.isnan(a), -np.inf, a), axis=1))


