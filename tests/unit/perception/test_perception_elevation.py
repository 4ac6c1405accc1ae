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
