"""The compiled cost of the magnetometer-delay search (numba; calibration.timing)."""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def first_not_below(t: np.ndarray, x: float) -> int:
    """np.searchsorted(t, x) (side "left") for sorted t, by bisection: the first i with t[i] ≥ x
    in numpy's order (NaN after every number)."""
    lo = 0
    hi = t.shape[0]
    while lo < hi:
        mid = (lo + hi) >> 1
        if t[mid] < x or (x != x and t[mid] == t[mid]):
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True)
def residual_sums(t: np.ndarray, theta: np.ndarray, a: np.ndarray, b: np.ndarray, dm: np.ndarray, m: np.ndarray,
                  grid: np.ndarray, out: np.ndarray) -> None:
    """out[g] = Σ_j ‖dm_j + ω̄_j(d_g) × m_j‖², ω̄_j(d) = (Θ(b_j − d) − Θ(a_j − d)) / (b_j − a_j), Θ the
    gyro angle (n, 3) at times t, linear between them and held beyond the ends; a, b and grid
    sorted ascending. One pass over t: for each pair the times a_j − d of the grid lie within
    the grid's span, found from the pair's first (largest d) by stepping forward."""
    n = t.shape[0]
    ng = grid.shape[0]
    for g in range(ng):
        out[g] = 0.0
    if a.shape[0] == 0 or ng == 0:
        return
    d_hi = grid[ng - 1]
    pa = min(max(first_not_below(t, a[0] - d_hi), 1), n - 1)
    pb = min(max(first_not_below(t, b[0] - d_hi), 1), n - 1)
    for j in range(a.shape[0]):
        while pa < n - 1 and t[pa] < a[j] - d_hi:
            pa += 1
        while pb < n - 1 and t[pb] < b[j] - d_hi:
            pb += 1
        ia = pa
        ib = pb
        inv = 1.0 / (b[j] - a[j])
        for g in range(ng - 1, -1, -1):  # d falling: a_j − d rising
            ta = a[j] - grid[g]
            tb = b[j] - grid[g]
            while ia < n - 1 and t[ia] < ta:
                ia += 1
            while ib < n - 1 and t[ib] < tb:
                ib += 1
            wa = min(max((ta - t[ia - 1]) / (t[ia] - t[ia - 1]), 0.0), 1.0)
            wb = min(max((tb - t[ib - 1]) / (t[ib] - t[ib - 1]), 0.0), 1.0)
            w0 = ((theta[ib - 1, 0] * (1.0 - wb) + theta[ib, 0] * wb)
                  - (theta[ia - 1, 0] * (1.0 - wa) + theta[ia, 0] * wa)) * inv
            w1 = ((theta[ib - 1, 1] * (1.0 - wb) + theta[ib, 1] * wb)
                  - (theta[ia - 1, 1] * (1.0 - wa) + theta[ia, 1] * wa)) * inv
            w2 = ((theta[ib - 1, 2] * (1.0 - wb) + theta[ib, 2] * wb)
                  - (theta[ia - 1, 2] * (1.0 - wa) + theta[ia, 2] * wa)) * inv
            rx = dm[j, 0] + w1 * m[j, 2] - w2 * m[j, 1]
            ry = dm[j, 1] + w2 * m[j, 0] - w0 * m[j, 2]
            rz = dm[j, 2] + w0 * m[j, 1] - w1 * m[j, 0]
            out[g] += rx * rx + ry * ry + rz * rz
