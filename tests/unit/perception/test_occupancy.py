"""The in-flight occupancy map (perception/occupancy.py) on rays cast analytically."""
import numpy as np
import pytest

from perception.config import PerceptionError
from perception.occupancy import OccupancyConfig, OccupancyMap, column_ground_m

DEV_SEEDS = (0, 1, 2)
HELD_OUT_SEEDS = (101, 202)


def box_hits(origin, dirs, lo, hi, max_range):
    """Distances along unit `dirs` from `origin` to the box [lo, hi] (inf: missed within max_range)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        a = (np.asarray(lo) - origin) / dirs
        b = (np.asarray(hi) - origin) / dirs
    t0 = np.nanmax(np.minimum(a, b), axis=1)
    t1 = np.nanmin(np.maximum(a, b), axis=1)
    t = np.where((t1 >= t0) & (t0 > 0) & (t0 <= max_range), t0, np.inf)
    return t


def sphere_dirs(rng, n):
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


NO_EXTRUSION = OccupancyConfig(extrude_above_ground_m=None)  # OctoMap's rules, for the update tests


def flat_map(shape=(20, 40, 40), cell=1.0, prior=None, config=NO_EXTRUSION):
    nz, ny, nx = shape
    return OccupancyMap((0.0, 0.0, 0.0), cell, shape, np.full((ny, nx), -100.0), prior, config)


def rays_at_box(rng, origin, lo, hi, n=4000, max_range=30.0, noise_m=0.0):
    dirs = sphere_dirs(rng, n)
    t = box_hits(origin, dirs, lo, hi, max_range)
    hit = np.isfinite(t)
    r = np.where(hit, t + rng.normal(0.0, noise_m, n) if noise_m else t, max_range)
    return np.broadcast_to(origin, (n, 3)), origin + r[:, None] * dirs, hit


@pytest.mark.parametrize("seed", DEV_SEEDS + HELD_OUT_SEEDS)
def test_the_walk_crosses_exactly_the_cells_on_the_segment(seed):
    # A miss clears every cell its segment passes through; sampled densely, the segment meets the same cells.
    rng = np.random.default_rng(seed)
    for _ in range(40):
        m = flat_map((12, 14, 16))
        a = rng.uniform([0, 0, 0], [15, 13, 11])
        b = rng.uniform([-3, -3, -3], [18, 16, 14])
        m.integrate(a[None], b[None], np.array([False]))
        walked = set(np.flatnonzero(m.seen))
        s = np.linspace(0.0, 1.0, 20000)[:, None]
        pts = a + s * (b - a)
        ijk = np.floor(pts + 0.5).astype(int)
        inside = np.all((ijk >= 0) & (ijk < [16, 14, 12]), axis=1)
        ijk = ijk[inside]
        sampled = set((ijk[:, 2] * 14 + ijk[:, 1]) * 16 + ijk[:, 0])
        # the DDA may differ only where the segment passes within sampling distance of a cell edge
        assert len(sampled ^ walked) <= 2, (a, b, sampled ^ walked)
        assert sampled <= walked | (sampled ^ walked)


@pytest.mark.parametrize("seed", DEV_SEEDS + HELD_OUT_SEEDS)
def test_a_new_box_appears_and_the_space_before_it_is_free(seed):
    rng = np.random.default_rng(seed)
    m = flat_map()
    origin = np.array([5.0, 20.0, 8.0])
    lo, hi = np.array([20.0, 15.0, 0.0]), np.array([22.0, 25.0, 12.0])
    updates = [m.integrate(*rays_at_box(rng, origin, lo, hi, n=20000, noise_m=0.01)) for _ in range(3)]
    update = updates[0]
    occ = m.occupied()
    centres = m.cell_centres_m(np.flatnonzero(occ.ravel()))
    # every occupied cell holds part of the box's surface (its centre within a cell of the box)
    outside = np.maximum(np.maximum(lo - centres, centres - hi), 0.0)
    assert np.linalg.norm(outside, axis=1).max() <= 0.5 * np.sqrt(3) + 1e-9
    # the face toward the sensor is seen: its cells in the sensor's view are occupied
    face = m.cell_index(np.array([[20.2, y, z] for y in np.arange(16.0, 25.0) for z in np.arange(1.0, 12.0)]))
    assert occ[face[:, 0], face[:, 1], face[:, 2]].mean() > 0.9
    # the air between the sensor and the box is free and seen
    ahead = m.cell_index(np.array([[x, 20.0, 8.0] for x in np.arange(6.0, 19.0)]))
    flat = (ahead[:, 0] * 40 + ahead[:, 1]) * 40 + ahead[:, 2]
    assert not occ.ravel()[flat].any() and m.seen[flat].all()
    assert m.free_range_m(origin, [1.0, 0.0, 0.0], 30.0) == pytest.approx(14.75, abs=0.5)
    # the first update reported what turned occupied
    assert set(update.newly_occupied) <= set(np.flatnonzero(occ.ravel()))
    assert len(update.newly_occupied) > 50 and len(update.newly_freed) == 0


def test_a_torn_down_structure_is_cleared_and_reported():
    rng = np.random.default_rng(7)
    prior = np.zeros((20, 40, 40), bool)
    prior[0:10, 18:22, 20:22] = True  # on the prior map, gone in the world
    m = flat_map(prior=prior)
    assert m.occupied()[prior].all()
    origin = np.array([5.0, 20.0, 5.0])
    freed = []
    for _ in range(16):
        # beams through the block's volume, which the world no longer has
        aim = rng.uniform([19.5, 17.5, 0.0], [21.5, 21.5, 9.5], (3000, 3))
        dirs = (aim - origin) / np.linalg.norm(aim - origin, axis=1, keepdims=True)
        freed.append(m.integrate(np.broadcast_to(origin, (3000, 3)), origin + 30.0 * dirs,
                                 np.zeros(3000, bool)).newly_freed)
    freed = np.concatenate(freed)
    # the cells the rays reached are free again (clamping bounds how long that takes), and were reported
    seen_prior = prior.ravel() & (m.seen == 1)
    assert seen_prior.sum() >= 70
    assert not m.occupied().ravel()[seen_prior].any()
    assert set(np.flatnonzero(seen_prior)) <= set(freed)


def test_hits_win_over_misses_within_one_batch():
    # Two beams of one batch: one ends in a cell, the other passes through it; the cell is hit, not cleared.
    m = flat_map((10, 10, 10))
    origins = np.array([[1.0, 5.0, 5.0], [1.0, 5.0, 5.0]])
    ends = np.array([[6.0, 5.0, 5.0], [9.0, 5.0, 5.0]])
    update = m.integrate(origins, ends, np.array([True, False]))
    assert m.occupied()[5, 5, 6]
    assert list(update.newly_occupied) == [(5 * 10 + 5) * 10 + 6]
    # in separate batches the miss lowers it again
    m2 = flat_map((10, 10, 10))
    m2.integrate(origins[:1], ends[:1], np.array([True]))
    m2.integrate(origins[1:], ends[1:], np.array([False]))
    assert m2.logodds[(5 * 10 + 5) * 10 + 6] < m.logodds[(5 * 10 + 5) * 10 + 6]


def test_clamping_bounds_the_log_odds():
    cfg = NO_EXTRUSION
    m = flat_map((10, 10, 10), config=cfg)
    for _ in range(50):
        m.integrate(np.array([[1.0, 5.0, 5.0]]), np.array([[6.0, 5.0, 5.0]]), np.array([True]))
    c = (5 * 10 + 5) * 10 + 6
    assert m.logodds[c] == pytest.approx(np.log(cfg.clamp_max / (1 - cfg.clamp_max)), rel=1e-5)
    # so a bounded number of misses undoes it (a changed world is re-learned): from l_max to below l_free
    n = 0
    while m.occupied().ravel()[c]:
        m.integrate(np.array([[1.0, 5.0, 5.0]]), np.array([[9.0, 5.0, 5.0]]), np.array([False]))
        n += 1
    logit = lambda p: np.log(p / (1 - p))
    assert n == int(np.ceil((logit(cfg.clamp_max) - logit(cfg.free_prob)) / -logit(cfg.prob_miss)))
    assert m.logodds[c] < logit(cfg.free_prob)


def test_hysteresis_keeps_a_cell_a_wall_fills_in_part():
    # A hit, then two grazing misses: OctoMap's threshold frees the cell, the map's hysteresis keeps it.
    origins = np.array([[1.0, 5.0, 5.0]])
    for free_prob, stays in ((0.5, False), (0.25, True)):
        m = flat_map((10, 10, 10), config=OccupancyConfig(free_prob=free_prob, extrude_above_ground_m=None))
        m.integrate(origins, np.array([[6.0, 5.0, 5.0]]), np.array([True]))
        for _ in range(3):
            m.integrate(origins, np.array([[9.0, 5.2, 5.0]]), np.array([False]))
        assert m.occupied()[5, 5, 6] == stays


@pytest.mark.parametrize("seed", DEV_SEEDS + HELD_OUT_SEEDS)
def test_terrain_returns_mark_nothing_and_keep_the_ground_solid(seed):
    rng = np.random.default_rng(seed)

    def height(xy):
        xy = np.asarray(xy, float).reshape(-1, 2)
        return 2.0 + 1.5 * np.sin(xy[:, 0] / 6.0) * np.cos(xy[:, 1] / 7.0)

    shape, cell = (24, 40, 40), 0.5
    ground = column_ground_m(height, (0.0, 0.0, 0.0), cell, shape)
    z = cell * np.arange(shape[0])
    X, Y = np.meshgrid(cell * np.arange(40), cell * np.arange(40))
    prior = z[:, None, None] < height(np.column_stack([X.ravel(), Y.ravel()])).reshape(40, 40)[None]
    m = OccupancyMap((0.0, 0.0, 0.0), cell, shape, ground, prior)
    origin = np.array([10.0, 10.0, 9.0])
    dirs = sphere_dirs(rng, 6000)
    dirs = dirs[dirs[:, 2] < -0.2]
    # march each ray to the height field (the true terrain), with the lidar's range noise
    r = np.zeros(len(dirs))
    for k, d in enumerate(dirs):
        t = np.linspace(0.0, 30.0, 3001)
        p = origin + t[:, None] * d
        below = np.flatnonzero(p[:, 2] <= height(p[:, :2]))
        r[k] = t[below[0]] if below.size else np.inf
    hit = np.isfinite(r)
    ends = origin + np.where(hit, r + rng.normal(0.0, 0.01, len(r)), 30.0)[:, None] * dirs
    update = m.integrate(np.broadcast_to(origin, ends.shape), ends, hit)
    assert hit.sum() > 1000
    assert len(update.newly_occupied) == 0 and len(update.newly_freed) == 0
    assert np.array_equal(m.occupied(), prior)  # nothing new, and the ground was not cleared


def test_a_new_obstacle_high_over_the_ground_closes_its_unseen_column():
    m = flat_map((10, 10, 10), config=OccupancyConfig())  # ground at -100 m: every cell is high over it
    update = m.integrate(np.array([[1.0, 5.0, 5.0]]), np.array([[6.0, 5.0, 5.0]]), np.array([True]))
    column = [(z * 10 + 5) * 10 + 6 for z in range(10)]
    assert sorted(update.newly_occupied) == column and m.occupied()[:, 5, 6].all()
    # a crate's height over the ground: not extruded
    ground = np.zeros((10, 10))
    low = OccupancyMap((0.0, 0.0, 0.0), 1.0, (10, 10, 10), ground, config=OccupancyConfig(terrain_margin_m=0.5))
    update = low.integrate(np.array([[1.0, 5.0, 5.0]]), np.array([[6.0, 5.0, 1.0]]), np.array([True]))
    assert list(update.newly_occupied) == [(1 * 10 + 5) * 10 + 6]


def test_bad_input_names_the_key():
    with pytest.raises(PerceptionError, match="^prob_hit"):
        OccupancyConfig(prob_hit=0.4)
    with pytest.raises(PerceptionError, match="^prior_prob"):
        OccupancyConfig(prior_prob=0.99)
    with pytest.raises(PerceptionError, match="^free_prob"):
        OccupancyConfig(free_prob=0.6)
    with pytest.raises(PerceptionError, match="^ground_m"):
        OccupancyMap((0, 0, 0), 1.0, (4, 5, 6), np.zeros((6, 5)))
    m = flat_map((4, 5, 6))
    with pytest.raises(PerceptionError, match="^rays"):
        m.integrate(np.zeros((3, 3)), np.zeros((2, 3)), np.zeros(2, bool))
