import math

import numpy as np
import pytest

from planner.paths import FlightSpace, PathConfig, PathError, SpaceIndex, clearance_m, plan_all_pairs

R = 1.0  # inflation in every world here


def grid_space(nx, ny, nz, floor=1.5, top=None, fill=None) -> FlightSpace:
    """1 m cells, cell i spanning [i, i + 1] m on every axis, so boxes given as cell ranges have their
    faces on cell faces and their geometry is exact; sky limit at the grid top unless `top` says."""
    occupied = np.zeros((nz, ny, nx), dtype=bool)
    if fill is not None:
        fill(occupied)
    floor_m = np.broadcast_to(np.asarray(floor, dtype=float), (ny, nx)).copy()
    return FlightSpace(occupied=occupied, origin_m=(0.5, 0.5, 0.5), cell_m=1.0, floor_m=floor_m,
                       top_m=nz - R if top is None else top, inflation_m=R)


def dense(path: np.ndarray, per_segment: int = 300) -> np.ndarray:
    t = np.linspace(0.0, 1.0, per_segment)[:, None]
    return np.concatenate([path[i] + t * (path[i + 1] - path[i]) for i in range(len(path) - 1)])


def assert_free(space: FlightSpace, path: np.ndarray) -> np.ndarray:
    samples = dense(path)
    assert clearance_m(space, samples).min() >= space.inflation_m - 0.01
    ix = np.clip(np.round(samples[:, 0] - space.origin_m[0]).astype(int), 0, space.floor_m.shape[1] - 1)
    iy = np.clip(np.round(samples[:, 1] - space.origin_m[1]).astype(int), 0, space.floor_m.shape[0] - 1)
    assert np.all(samples[:, 2] >= space.floor_m[iy, ix] - 0.01)
    assert np.all(samples[:, 2] <= space.top_m + 1e-9)
    return samples


def polyline_length(path: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


# A 1 m thick wall x in [20, 21], y in [0, 18], through the whole height: the way is around its end.
def _wall(occ):
    occ[:, 0:18, 20] = True


def test_straight_line_without_obstacles_is_euclidean():
    space = grid_space(30, 30, 12)
    a, b = np.array([2.0, 3.0, 2.0]), np.array([27.0, 21.0, 9.5])
    paths = plan_all_pairs(space, [a, b])
    assert paths.lengths_m[0, 1] == pytest.approx(np.linalg.norm(b - a), rel=1e-9)
    np.testing.assert_allclose(paths.path(0, 1), [a, b])


def test_wall_within_two_percent_of_the_tangent_and_arc_length():
    space = grid_space(34, 26, 8, fill=_wall)
    a, b = np.array([12.0, 12.0, 3.0]), np.array([29.0, 12.0, 3.0])
    paths = plan_all_pairs(space, [a, b])
    # By hand: the inflated wall end is a 1 m wide flat top with quarter circles of radius R centred
    # on its corners (20, 18) and (21, 18). From a (8 m left, 6 m below the corner) the tangent has
    # length sqrt(10^2 - R^2) and leaves at atan2(6, 8) + asin(R / 10) above horizontal, which is also
    # the arc it wraps before running along the top; b is the mirror image.
    d, h = 8.0, 6.0
    tangent = math.sqrt(d * d + h * h - R * R)
    arc = math.atan2(h, d) + math.asin(R / math.hypot(d, h))
    exact = 2.0 * (tangent + R * arc) + 1.0
    assert paths.lengths_m[0, 1] == pytest.approx(exact, rel=0.02)
    assert paths.lengths_m[0, 1] >= exact - 0.01  # never shorter than the true shortest path
    samples = assert_free(space, paths.path(0, 1))
    assert samples[:, 1].max() > 18.0 + R - 0.05  # it did go round the end
    assert paths.stats["grid_lengths_m"][0, 1] > paths.lengths_m[0, 1]


@pytest.mark.parametrize("height, over", [(2, True), (9, False)])
def test_box_is_overflown_when_low_and_gone_around_when_tall(height, over):
    def box(occ):
        occ[0:height, 8:22, 14:20] = True  # x in [14, 20], y in [8, 22], z in [0, height]

    space = grid_space(34, 30, 12, fill=box)
    a, b = np.array([4.0, 15.0, 1.5]), np.array([30.0, 15.0, 1.5])
    paths = plan_all_pairs(space, [a, b])
    samples = assert_free(space, paths.path(0, 1))
    above_box = (samples[:, 0] > 14) & (samples[:, 0] < 20) & (samples[:, 1] > 8) & (samples[:, 1] < 22)
    if over:
        # over: the 2 m box costs a climb of 1.5 m; around it is 7 m to a side and back
        assert above_box.any() and samples[above_box, 2].min() >= height + R - 0.01
        exact_over = 2 * math.sqrt(10.0 ** 2 + (height + R - 1.5) ** 2) + 6.0  # two straight climbs, flat top
        assert paths.lengths_m[0, 1] == pytest.approx(exact_over, rel=0.02)
    else:
        assert not above_box.any() and samples[:, 2].max() < height


def test_floor_is_followed_over_a_hill():
    ny, nx = 16, 40
    x = np.arange(nx) + 0.5
    ridge = 1.5 + 5.0 * np.exp(-((x - 20.0) / 5.0) ** 2)  # a ridge across the whole map: over it or nothing
    space = grid_space(nx, ny, 12, floor=np.broadcast_to(ridge, (ny, nx)))
    a, b = np.array([3.0, 8.0, 1.5]), np.array([37.0, 8.0, 1.5])
    paths = plan_all_pairs(space, [a, b])
    samples = assert_free(space, paths.path(0, 1))
    assert samples[:, 2].max() >= ridge.max() - 1e-9


def test_ceiling_is_respected_and_a_too_low_one_blocks():
    def fence(occ):
        occ[0:5, :, 15] = True  # 5 m high across the whole map: the only way is over it, at z >= 6

    space = grid_space(30, 12, 12, fill=fence, top=6.5)
    a, b = np.array([3.0, 6.0, 1.5]), np.array([27.0, 6.0, 1.5])
    paths = plan_all_pairs(space, [a, b])
    samples = assert_free(space, paths.path(0, 1))
    assert samples[:, 2].max() <= 6.5 + 1e-9
    assert samples[:, 2].max() >= 6.0 - 0.01
    low = grid_space(30, 12, 12, fill=fence, top=5.5)
    with pytest.raises(PathError, match="no free path between 'west' .* and 'east'"):
        plan_all_pairs(low, [a, b], names=["west", "east"])


def _scene(occ):
    occ[0:6, 4:12, 10:16] = True
    occ[:, 14:16, 4:22] = True


def test_lengths_symmetric_and_reverse_paths_and_determinism():
    space = grid_space(30, 30, 10, fill=_scene)
    pts = [[3.0, 3.0, 2.0], [25.0, 8.0, 2.5], [12.0, 25.0, 3.0], [27.0, 27.0, 7.0]]
    paths = plan_all_pairs(space, pts)
    again = plan_all_pairs(space, pts)
    np.testing.assert_array_equal(paths.lengths_m, paths.lengths_m.T)
    assert np.all(np.diag(paths.lengths_m) == 0.0)
    np.testing.assert_array_equal(paths.lengths_m, again.lengths_m)
    for a in range(4):
        for b in range(4):
            if a == b:
                continue
            path = paths.path(a, b)
            np.testing.assert_array_equal(path, paths.path(b, a)[::-1])
            np.testing.assert_array_equal(path, again.path(a, b))
            np.testing.assert_allclose(path[[0, -1]], [pts[a], pts[b]])
            assert polyline_length(path) == pytest.approx(paths.lengths_m[a, b])
            assert paths.lengths_m[a, b] >= np.linalg.norm(np.subtract(pts[b], pts[a])) - 1e-9
            assert_free(space, path)
    # triangle inequality up to the tolerance of taut polylines
    lengths = paths.lengths_m
    assert np.all(lengths[:, :, None] <= lengths[:, None, :] + lengths.T[None, :, :] + 0.05)


def test_point_inside_obstacle_is_named():
    space = grid_space(30, 30, 10, fill=_scene)
    with pytest.raises(PathError, match="'roof' .*from an obstacle"):
        plan_all_pairs(space, [[3.0, 3.0, 2.0], [13.0, 8.0, 3.0]], names=["base", "roof"])
    with pytest.raises(PathError, match="point 1 .*above top_m"):
        plan_all_pairs(space, [[3.0, 3.0, 2.0], [3.0, 5.0, 9.5]])
    with pytest.raises(PathError, match="below the floor"):
        plan_all_pairs(space, [[3.0, 3.0, 1.0], [3.0, 5.0, 2.0]])


def test_point_just_below_the_floor_is_lifted():
    space = grid_space(20, 20, 8)
    a, b = np.array([3.0, 3.0, 1.47]), np.array([15.0, 15.0, 1.5])
    path = plan_all_pairs(space, [a, b]).path(0, 1)
    np.testing.assert_allclose(path[[0, -1]], [a, b])
    assert np.all(path[1:, 2] >= 1.5)


def test_closed_ring_wall_is_unreachable_and_named():
    def ring(occ):
        occ[:, 8:22, 8] = occ[:, 8:22, 21] = True
        occ[:, 8, 8:22] = occ[:, 21, 8:22] = True

    space = grid_space(30, 30, 8, fill=ring)
    with pytest.raises(PathError, match="no free path between 'outside' \\(point 0\\) and 'inside' \\(point 1\\)"):
        plan_all_pairs(space, [[3.0, 3.0, 3.0], [15.0, 15.0, 3.0]], names=["outside", "inside"])


def test_passage_narrower_than_the_search_lattice_falls_back_to_the_fine_grid():
    def slotted_wall(occ):
        occ[:, :, 15] = True
        occ[:, 10:13, 15] = False  # y in [10, 13]: 1 m of free width once inflated, between 2 m lattice nodes

    space = grid_space(30, 24, 8, fill=slotted_wall)
    paths = plan_all_pairs(space, [[5.0, 4.0, 3.0], [25.0, 20.0, 3.0]], config=PathConfig(search_cell_m=2.0))
    assert paths.stats["fine_fallback_pairs"] == [(0, 1)]
    samples = assert_free(space, paths.path(0, 1))
    crossing = samples[np.argmin(np.abs(samples[:, 0] - 15.5))]
    assert 11.0 - 0.01 <= crossing[1] <= 12.0 + 0.01


def test_clearance_is_exact_near_a_box():
    def box(occ):
        occ[2:6, 10:16, 8:12] = True  # x in [8, 12], y in [10, 16], z in [2, 6]

    space = grid_space(24, 26, 14, fill=box, top=12.0)
    index = SpaceIndex(space)
    rng = np.random.default_rng(3)
    pts = rng.uniform([2.0, 4.0, 0.5], [18.0, 22.0, 10.0], size=(400, 3))
    lo, hi = np.array([8.0, 10.0, 2.0]), np.array([12.0, 16.0, 6.0])
    to_box = np.linalg.norm(np.maximum(np.maximum(lo - pts, pts - hi), 0.0), axis=1)
    to_ceiling = 12.0 + R - pts[:, 2]
    expected = np.minimum(to_box, to_ceiling)
    got = clearance_m(index, pts)
    assert np.max(np.abs(got - expected)) < 0.03
    np.testing.assert_allclose(clearance_m(space, pts[:5]), got[:5])
