"""BROAD development trials (../shared/data/broad-dev) and the benchmark's metric, for scripts."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from attlog.conventions import Q_ENU_NED
from attlog.geometry.quaternion import quat_multiply
from attlog.metrics import attitude_errors_deg, rmse

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "broad-dev"


@dataclass(frozen=True)
class TrialScore:
    name: str
    total: float
    heading: float
    inclination: float


def trial_paths(data: Path = DATA) -> list[Path]:
    return sorted(data.glob("*.csv.gz"))


def movement_mask(path: Path, n: int) -> np.ndarray:
    """Rows of the 'movement' phases (0-based data rows, inclusive), as BROAD scores them."""
    import csv

    mask = np.zeros(n, bool)
    with open(str(path).replace(".csv.gz", ".phases.csv")) as fh:
        for row in csv.DictReader(fh):
            if row["phase"] == "movement":
                mask[int(row["first_row"]) : int(row["last_row"]) + 1] = True
    return mask


def reference_on_rows(t: np.ndarray, log) -> np.ndarray:
    """The file's ENU reference quaternion on the IMU rows at times t (NaN where it has none)."""
    ref = log.reference
    q_ref = np.full((t.shape[0], 4), np.nan)
    idx = np.searchsorted(t, ref.t)
    ok = idx < t.shape[0]
    same = np.zeros_like(ok)
    same[ok] = np.abs(t[idx[ok]] - ref.t[ok]) < 1e-9
    q_ref[idx[same]] = ref.q_nb[same]
    return q_ref


def score_trial(path: Path, q_nb_ned: np.ndarray, t: np.ndarray, log) -> TrialScore:
    """BROAD errors of a body→NED estimate on the IMU rows against the file's ENU reference."""
    total, head, incl = attitude_errors_deg(quat_multiply(Q_ENU_NED, q_nb_ned), reference_on_rows(t, log))
    mv = movement_mask(path, t.shape[0])
    name = path.name.replace(".csv.gz", "")
    return TrialScore(name, rmse(total, mv), rmse(head, mv), rmse(incl, mv))
