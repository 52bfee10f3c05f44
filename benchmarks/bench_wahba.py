"""Accuracy and speed of the Wahba solvers for the accelerometer + magnetometer case.

Simulates N random attitudes (uniform on SO(3)), makes the specific force a resting board
would read (gravity direction noise from 2.5 mg per axis, about 0.15°) and the magnetometer
direction (dip 60°, direction noise per axis from a few cases), solves with each method of
attlog.estimation.wahba.accel_mag_quaternion and prints, per case and solver, the RMS total
attitude error, RMS tilt error, RMS heading error (degrees) and the speed (quaternions/s).

Tilt error: angle between the true and the estimated body "down" direction (the swing part of
the NED-frame error rotation). Heading error: the twist part of the same rotation about NED z.

Run:  /work/venv/bin/python benchmarks/bench_wahba.py [--n 100000] [--seed 0]
"""
from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from attlog.conventions import STANDARD_GRAVITY, magnetic_reference_ned
from attlog.geometry.quaternion import quat_angle, quat_conj, quat_multiply, quat_normalize, quat_rotate
from attlog.estimation.wahba import (
    ACCEL_MAG_METHODS,
    SIGMA_GRAVITY_RAD,
    SIGMA_MAG_RAD,
    accel_mag_quaternion,
    triad,
)

ACCEL_NOISE_G = 2.5e-3  # 350 µg/√Hz over 50 Hz, per axis
DIP_DEG = 60.0
G_DIR_N = np.array([0.0, 0.0, 1.0])  # NED down
CASES = [  # (label, magnetometer direction noise per axis, degrees)
    ("mag 0.5°", 0.5),
    ("mag 1°", 1.0),
    ("mag 3°", 3.0),
]


def random_quaternions(rng: np.random.Generator, n: int) -> np.ndarray:
    """Uniform random unit quaternions (normalised 4-D Gaussians), w ≥ 0."""
    q = quat_normalize(rng.standard_normal((n, 4)))
    return np.where(q[:, :1] < 0, -q, q)


def simulate(rng: np.random.Generator, q_nb: np.ndarray, mag_sigma_deg: float, m_ref_n: np.ndarray):
    """Specific force (m/s²) and magnetometer direction (unit field + noise) in the body."""
    n = q_nb.shape[0]
    q_bn = quat_conj(q_nb)
    g = STANDARD_GRAVITY
    f_b = quat_rotate(q_bn, np.array([0.0, 0.0, -g])) + ACCEL_NOISE_G * g * rng.standard_normal((n, 3))
    m_b = quat_rotate(q_bn, m_ref_n) + np.radians(mag_sigma_deg) * rng.standard_normal((n, 3))
    return f_b, m_b


def errors_deg(q_est: np.ndarray, q_true: np.ndarray) -> tuple[float, float, float]:
    """RMS total, tilt and heading errors (degrees) of estimated vs true q_nb."""
    total = quat_angle(q_est, q_true)
    e = quat_multiply(q_est, quat_conj(q_true))  # NED-frame error rotation
    e = np.where(e[:, :1] < 0, -e, e)
    # swing-twist about NED z: twist angle = heading error, swing angle = tilt error
    heading = 2.0 * np.arctan2(e[:, 3], e[:, 0])
    heading = (heading + np.pi) % (2.0 * np.pi) - np.pi
    tilt = 2.0 * np.arctan2(np.hypot(e[:, 1], e[:, 2]), np.hypot(e[:, 0], e[:, 3]))

    def rms(a: np.ndarray) -> float:
        return float(np.degrees(np.sqrt(np.mean(a * a))))

    return rms(total), rms(tilt), rms(heading)


def speed(f_b: np.ndarray, m_b: np.ndarray, m_ref_n: np.ndarray, method: str, repeats: int = 3, **kw) -> float:
    """Quaternions per second (best of `repeats` batch calls)."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        accel_mag_quaternion(f_b, m_b, m_ref_n, method=method, **kw)
        best = min(best, time.perf_counter() - t0)
    return f_b.shape[0] / best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    rng = np.random.default_rng(args.seed)
    m_ref_n = magnetic_reference_ned(DIP_DEG)
    q_true = random_quaternions(rng, args.n)
    print(
        f"N = {args.n}, seed {args.seed}, dip {DIP_DEG:g}°, accel noise {ACCEL_NOISE_G * 1e3:g} mg/axis "
        f"(≈{np.degrees(ACCEL_NOISE_G):.3f}°); solver defaults σ_g = {np.degrees(SIGMA_GRAVITY_RAD):g}°, "
        f"σ_m = {np.degrees(SIGMA_MAG_RAD):g}°"
    )
    print(f"Python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}")
    print()
    print("| case | solver | RMS total (°) | RMS tilt (°) | RMS heading (°) | valid | speed (q/s) |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: |")
    for label, mag_sigma in CASES:
        f_b, m_b = simulate(rng, q_true, mag_sigma, m_ref_n)
        runs = [(method, method, {}) for method in ACCEL_MAG_METHODS]
        # the improved TRIAD told the true magnetometer noise (its best case)
        runs.append((f"improved, σ_m = {mag_sigma:g}°", "improved", {"sigma_m": np.radians(mag_sigma)}))
        # TRIAD with the roles swapped (magnetometer as the exact anchor): what not to do
        runs.append(("triad, mag anchored", "triad-mag", {}))
        for name, method, kw in runs:
            if method == "triad-mag":
                q_est, valid = triad(m_b, -f_b, m_ref_n, G_DIR_N)
                rate = np.nan
            else:
                q_est, valid = accel_mag_quaternion(f_b, m_b, m_ref_n, method=method, **kw)
                rate = speed(f_b, m_b, m_ref_n, method, **kw)
            tot, tilt, head = errors_deg(q_est[valid], q_true[valid])
            print(
                f"| {label} | {name} | {tot:.4f} | {tilt:.4f} | {head:.4f} | "
                f"{valid.mean() * 100:.1f}% | {'—' if np.isnan(rate) else f'{rate:,.0f}'} |"
            )


if __name__ == "__main__":
    main()
