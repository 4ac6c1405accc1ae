"""The compiled assessment kernels against the numpy expressions they replace, to the bit."""
import numpy as np
import pytest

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
