"""Still-period detection from gyro and accelerometer windows (used for the initial gyro biases)."""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StillPeriod:
    """A span of IMU samples [start, stop) during which the device did not move."""

    start: int
    stop: int
    t_start: float
    t_end: float

    @property
    def n(self) -> int:
        return self.stop - self.start

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start


def _window_stats(a: np.ndarray, w: int, nwin: int) -> tuple[np.ndarray, np.ndarray]:
    blocks = a[: nwin * w].reshape(nwin, w, a.shape[1])
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN windows: not still
        return np.nanmean(blocks, axis=1), np.nanstd(blocks, axis=1)


def detect_still_start(
    t: np.ndarray,
    omega_b: np.ndarray,
    f_b: np.ndarray,
    *,
    window_s: float = 0.5,
    gyro_tol: float = np.radians(0.5),
    accel_tol: float = 0.1,
    gyro_std_max: float = np.radians(5.0),
    accel_std_max: float = 1.0,
    min_duration_s: float = 1.0,
) -> StillPeriod | None:
    """Longest still prefix of the log, or None when shorter than `min_duration_s`.

    The log is cut into windows of `window_s`; a window is still when its mean gyro rate
    (rad/s) and mean specific force (m/s²) stay within `gyro_tol` / `accel_tol` per axis of the
    mean of the still windows before it, and its spread stays below `gyro_std_max` /
    `accel_std_max` (rejects vibration). Comparing window means rather than raw samples makes
    the test independent of the sample rate and of the sensor's white noise.
    """
    n = t.shape[0]
    scanner = StillScanner(n, float(np.median(np.diff(t))) if n >= 2 else 1.0, window_s=window_s, gyro_tol=gyro_tol,
                           accel_tol=accel_tol, gyro_std_max=gyro_std_max, accel_std_max=accel_std_max,
                           min_duration_s=min_duration_s)
    scanner.feed(t, omega_b, f_b)
    return scanner.still()


def _sequential_sum(running: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """running + Σ rows, summed in sample order (a cumulative sum): the same bits whatever the
    chunks the rows arrive in."""
    if rows.shape[0] == 0:
        return running
    return np.cumsum(np.vstack([running[None], rows]), axis=0)[-1]


class StillScanner:
    """detect_still_start, gyro_bias_from_still and the mean specific force and field over the
    still period, fed the log chunk by chunk (the same windows and decisions: windows of
    round(window_s / dt_median) samples from the first; a window is still when its mean stays
    within the tolerances of the mean of the still windows before it). Only the current partial
    window is held; sums over the still samples are carried in sample order, so that any
    chunking gives the same bits (tests/test_streaming.py).

    feed(t, omega, f, mag_t, mag) each chunk in order (mag: the magnetometer samples up to the
    chunk's last IMU time) until it returns True; then result()."""

    def __init__(self, n_total: int, dt_median: float, *, window_s: float = 0.5, gyro_tol: float = np.radians(0.5),
                 accel_tol: float = 0.1, gyro_std_max: float = np.radians(5.0), accel_std_max: float = 1.0,
                 min_duration_s: float = 1.0) -> None:
        self.w = max(2, int(round(window_s / dt_median))) if n_total >= 4 else 2
        self.nwin = n_total // self.w if n_total >= 4 else 0
        self.tols = (gyro_tol, accel_tol, gyro_std_max, accel_std_max)
        self.min_duration_s = min_duration_s
        self.done = self.nwin < 1
        self.count = 0
        self.g_sum = np.zeros(3)
        self.a_sum = np.zeros(3)
        self.t0: float | None = None
        self.t_end = -np.inf
        self._carry: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        # sums over the still samples: gyro rows all finite (shifted by the first), specific force per column
        self.n_good = 0
        self.shift: np.ndarray | None = None
        self.d_sum = np.zeros(3)
        self.d2_sum = np.zeros(3)
        self.f_sum = np.zeros(3)
        self.f_n = np.zeros(3)
        self.m_sum = np.zeros(3)
        self.m_n = 0
        self._mag_t = np.zeros(0)
        self._mag = np.zeros((0, 3))

    def feed(self, t: np.ndarray, omega: np.ndarray, f: np.ndarray, mag_t: np.ndarray | None = None,
             mag: np.ndarray | None = None) -> bool:
        if self.t0 is None and t.shape[0]:
            self.t0 = float(t[0])
        if self.done:
            return True
        if mag_t is not None and mag_t.shape[0]:
            self._mag_t = np.concatenate([self._mag_t, mag_t])
            self._mag = np.concatenate([self._mag, mag])
        if self._carry is not None:
            t, omega, f = (np.concatenate([c, x]) for c, x in zip(self._carry, (t, omega, f)))
        w = self.w
        k = min(t.shape[0] // w, self.nwin)  # complete windows here
        if k:
            g_mean, g_std = _window_stats(omega, w, k)
            a_mean, a_std = _window_stats(f, w, k)
            gyro_tol, accel_tol, gyro_std_max, accel_std_max = self.tols
            ok = (np.all(np.isfinite(g_mean), axis=1) & np.all(np.isfinite(a_mean), axis=1)
                  & np.all(g_std < gyro_std_max, axis=1) & np.all(a_std < accel_std_max, axis=1))
            passed = 0
            for i in range(k):
                if not ok[i]:
                    self.done = True
                    break
                if self.count and (np.any(np.abs(g_mean[i] - self.g_sum / self.count) > gyro_tol)
                                   or np.any(np.abs(a_mean[i] - self.a_sum / self.count) > accel_tol)):
                    self.done = True
                    break
                self.g_sum += g_mean[i]
                self.a_sum += a_mean[i]
                self.count += 1
                passed += 1
            self.nwin -= k if not self.done else 0
            if passed:
                self._add_still(omega[: passed * w], f[: passed * w])
                self.t_end = float(t[passed * w - 1])
            if not self.done and self.nwin == 0:
                self.done = True
        rest = k * w
        self._carry = None if self.done else (t[rest:], omega[rest:], f[rest:])
        self._add_mag()
        if self.done:
            self._mag_t, self._mag = np.zeros(0), np.zeros((0, 3))
        return self.done

    def _add_still(self, omega: np.ndarray, f: np.ndarray) -> None:
        good = omega[np.all(np.isfinite(omega), axis=1)]
        if good.shape[0]:
            if self.shift is None:
                self.shift = good[0].copy()
            d = good - self.shift
            self.n_good += good.shape[0]
            self.d_sum = _sequential_sum(self.d_sum, d)
            self.d2_sum = _sequential_sum(self.d2_sum, d * d)
        fin = np.isfinite(f)
        self.f_sum = _sequential_sum(self.f_sum, np.where(fin, f, 0.0))
        self.f_n += np.count_nonzero(fin, axis=0)

    def _add_mag(self) -> None:
        """Add the pending magnetometer samples up to the still period's current end."""
        if not self._mag_t.shape[0]:
            return
        upto = int(np.searchsorted(self._mag_t, self.t_end, side="right"))
        m = self._mag[:upto]
        m = m[np.all(np.isfinite(m), axis=1)]
        self.m_sum = _sequential_sum(self.m_sum, m)
        self.m_n += m.shape[0]
        self._mag_t, self._mag = self._mag_t[upto:], self._mag[upto:]

    def still(self) -> StillPeriod | None:
        """The still start-up period (as detect_still_start), once done."""
        stop = self.count * self.w
        if stop == 0 or self.t0 is None or self.t_end - self.t0 < self.min_duration_s:
            return None
        return StillPeriod(0, stop, self.t0, self.t_end)

    def gyro_bias(self) -> tuple[np.ndarray, np.ndarray]:
        """Mean gyro rate over the still period and its 1σ (as gyro_bias_from_still)."""
        n = self.n_good
        if n < 2 or self.shift is None:
            return np.zeros(3), np.full(3, np.inf)
        mean = self.shift + self.d_sum / n
        var = np.maximum(self.d2_sum - self.d_sum * self.d_sum / n, 0.0) / (n - 1)
        return mean, np.sqrt(var) / np.sqrt(n)

    def mean_specific_force(self) -> np.ndarray:
        """Per axis, the mean of the finite specific-force readings over the still period."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return self.f_sum / self.f_n

    def mean_field(self) -> np.ndarray | None:
        """Mean of the finite magnetometer samples up to the still period's end, None if none."""
        return self.m_sum / self.m_n if self.m_n else None


class StartScanner:
    """Without a still period: the first finite specific-force sample, the mean of the finite
    magnetometer samples up to its time and (if there are none) the first finite magnetometer
    sample, and the norms of the first START_NORMS finite specific-force samples, fed chunk by
    chunk like StillScanner."""

    #: specific-force norms kept for the start-up gravity norm (median)
    START_NORMS = 2000

    def __init__(self, need_mag: bool) -> None:
        self.norms: list[np.ndarray] = []
        self.n_norms = 0
        self.f0: np.ndarray | None = None
        self.t_f0 = np.inf
        self.m_sum = np.zeros(3)
        self.m_n = 0
        self.m_first: np.ndarray | None = None
        self.need_mag = need_mag
        self.t_first: float | None = None

    @property
    def done(self) -> bool:
        return (self.f0 is not None and self.n_norms >= self.START_NORMS
                and (not self.need_mag or self.m_n > 0 or self.m_first is not None))

    def feed(self, t: np.ndarray, f: np.ndarray, mag_t: np.ndarray | None = None, mag: np.ndarray | None = None) -> bool:
        if self.t_first is None and t.shape[0]:
            self.t_first = float(t[0])
        if self.n_norms < self.START_NORMS:
            n = np.linalg.norm(f[np.all(np.isfinite(f), axis=1)], axis=1)[: self.START_NORMS - self.n_norms]
            self.norms.append(n)
            self.n_norms += n.shape[0]
        if self.f0 is None:
            good = np.flatnonzero(np.all(np.isfinite(f), axis=1))
            if good.size:
                self.f0 = f[good[0]].copy()
                self.t_f0 = float(t[good[0]])
        if mag_t is not None and mag_t.shape[0] and self.need_mag:
            fin = np.all(np.isfinite(mag), axis=1)
            # the mean takes the samples up to t_f0 (inf until it is found: every sample so far is earlier)
            sel = fin & (mag_t <= self.t_f0)
            self.m_sum = _sequential_sum(self.m_sum, mag[sel])
            self.m_n += int(np.count_nonzero(sel))
            if self.m_first is None and np.any(fin):
                self.m_first = mag[np.argmax(fin)].copy()
        return self.done

    def gravity_norm(self) -> float | None:
        """Median ‖f‖ of the first START_NORMS finite samples (None if there are none)."""
        return float(np.median(np.concatenate(self.norms))) if self.n_norms else None

    def vectors(self) -> tuple[np.ndarray, float, np.ndarray | None]:
        """(f0, its time, m0) as the start vectors of initialise without a still period."""
        f0 = self.f0 if self.f0 is not None else np.array([0.0, 0.0, -1.0])
        t_end = self.t_f0 if self.f0 is not None else (self.t_first or 0.0)
        m0 = self.m_sum / self.m_n if self.m_n else self.m_first
        return f0, t_end, m0
