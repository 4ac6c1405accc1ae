import numpy as np
import pytest

from perception import ElevationMap


def test_count_mean_spread_per_cell_and_unknown_cells():
    m = ElevationMap((10.0, -5.0), half_size_m=0.5, cell_m=0.1)
    assert m.cells == 10
    pts = np.array([[10.01, -4.99, 2.0], [10.02, -4.98, 4.0], [10.35, -5.25, 1.0], [12.0, 0.0, 9.0]])
    assert m.add_points(pts) == 3  # the last point is outside the map
    iy, ix = 5, 5  # cell [10.0, 10.1) x [-5.0, -4.9)
    assert m.count[iy, ix] == 2
    assert m.mean[iy, ix] == pytest.approx(3.0)
    assert m.spread[iy, ix] == pytest.approx(1.0)
    assert m.count.sum() == 3
    assert np.isnan(m.mean[0, 0]) and np.isnan(m.spread[0, 0])


def test_fusing_scans_does_not_depend_on_their_order():
    rng = np.random.default_rng(0)
    batches = [np.column_stack([rng.uniform(-1, 1, (500, 2)), rng.normal(100.0, 0.02, 500)]) for _ in range(3)]
    a, b = ElevationMap((0, 0), 1.0), ElevationMap((0, 0), 1.0)
    for p in batches:
        a.add_points(p)
    for p in reversed(batches):
        b.add_points(p)
    np.testing.assert_array_equal(a.count, b.count)
    np.testing.assert_allclose(a.mean, b.mean, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.spread, b.spread, rtol=0, atol=1e-9)


def test_cell_centres_and_extent():
    m = ElevationMap((1.0, 2.0), half_size_m=0.2, cell_m=0.1)
    x, y = m.cell_centers()
    assert x[0, 0] == pytest.approx(0.85) and y[-1, 0] == pytest.approx(2.15)
    assert m.extent() == pytest.approx((0.8, 1.2, 1.8, 2.2))


def test_sub_cells_nest_in_their_cells_and_say_where_the_returns_are():
    from perception.elevation import SUB

    rng = np.random.default_rng(1)
    m = ElevationMap((0.0, 0.0), half_size_m=0.5, cell_m=0.1)
    pts = np.column_stack([rng.uniform(-0.5, 0.5, (2000, 2)), rng.normal(3.0, 0.1, 2000)])
    pts[:10, :2] = 0.0  # on cell and sub-cell borders
    m.add_points(pts)
    count, total, squares = m.sub_stats()
    assert SUB == 2 and count.shape == (2 * m.cells, 2 * m.cells)
    n = m.cells
    # Every cell's sums are its sub-cells' sums, border points included.
    np.testing.assert_array_equal(count.reshape(n, SUB, n, SUB).sum(axis=(1, 3)), m.count)
    with np.errstate(invalid="ignore"):
        mean = total.reshape(n, SUB, n, SUB).sum(axis=(1, 3)) / m.count + m.z_ref
    np.testing.assert_allclose(mean, m.mean, rtol=0, atol=1e-9)
    assert squares.shape == count.shape
    # A return lands in the sub-cell holding it: [0.05, 0.1) x [-0.05, 0) is sub-cell (iy 9, ix 11).
    one = ElevationMap((0.0, 0.0), half_size_m=0.5, cell_m=0.1)
    one.add_points(np.array([[0.07, -0.02, 1.5]]))
    c, s, _ = one.sub_stats()
    assert c[9, 11] == 1 and c.sum() == 1 and s[9, 11] + one.z_ref == pytest.approx(1.5)


def numpy_fusion(m, points, origin=None):
    """The vectorised `add_points` that `elevation._fuse` replaced: the cells' and sub-cells' sums by
    `np.bincount` per batch, and the ranges' sum; the same numbers to the bit."""
    from perception.elevation import SUB

    z = points[:, 2]
    with np.errstate(invalid="ignore"):
        ij = np.floor((points[:, :2] - m.origin_xy) / m.cell_m).astype(np.int64)
        inside = np.all((ij >= 0) & (ij < m.cells), axis=1) & np.isfinite(z) & (z <= m.max_z_m)
    z_ref = float(z[inside][0])
    dz = z[inside] - z_ref
    n = SUB * m.cells
    parent = ij[inside] * SUB
    sub_ij = np.clip(np.floor((points[inside, :2] - m.origin_xy) / (m.cell_m / SUB)).astype(np.int64),
                     parent, parent + SUB - 1)
    out = []
    for flat, size in ((ij[inside, 1] * m.cells + ij[inside, 0], m.cells ** 2),
                       (sub_ij[:, 1] * n + sub_ij[:, 0], n * n)):
        out += [np.bincount(flat, minlength=size), np.bincount(flat, dz, size), np.bincount(flat, dz * dz, size)]
    ranges = np.linalg.norm(points[inside] - np.asarray(origin, float), axis=1).sum() if origin is not None else 0.0
    return out, z_ref, ranges, int(inside.sum())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fusion_is_the_numpy_one_to_the_bit(seed):
    rng = np.random.default_rng(seed)
    k = 3000
    points = np.column_stack([rng.uniform(-1.3, 1.3, (k, 2)) + (2.0, -1.0), rng.normal(40.0, 0.3, k)])
    points[::97, 2] = np.nan   # no height
    points[::89, 2] = 41.5      # above max_z_m
    points[::83, 0] = np.inf    # no position
    points[::7, :2] = np.round(points[::7, :2] * 40.0) / 40.0  # on cell and sub-cell borders
    m = ElevationMap((2.0, -1.0), half_size_m=1.0, cell_m=0.05, max_z_m=41.0)
    origin = (2.1, -0.9, 45.0)
    (count, total, total_sq, sub_count, sub_total, sub_total_sq), z_ref, ranges, points_inside = numpy_fusion(
        m, points, origin)
    assert m.add_points(points, origin_m=origin) == points_inside
    sub_n, sub_s, sub_q = m.sub_stats()
    assert m.z_ref == z_ref and m.points_added == points_inside
    assert np.array_equal(m.count.ravel(), count) and np.array_equal(sub_n.ravel(), sub_count)
    for got, ref in ((m._sum, total), (m._sumsq, total_sq), (sub_s, sub_total), (sub_q, sub_total_sq)):
        assert np.array_equal(got.ravel().view(np.int64), ref.view(np.int64))
    assert m.mean_range_m == ranges / points_inside
