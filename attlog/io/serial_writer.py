"""Write a raw log as an attlog serial dump (docs/serial-protocol.md), as the board would send it.

Frames go out in time order: a HEADER first and again every `header_every_s` seconds, IMU
and MAG frames by timestamp (IMU before MAG at equal times), EVENT frames at their times. One
sequence counter numbers every frame. The device clock starts at `clock_start_us` (drawn
from `seed` when not given, so that a long dump usually crosses a u32 wrap, like a board that
has been powered for a while) and the sequence counter at `seq_start` (likewise).
Encoding is vectorised (one numpy call per frame type) and the file is written atomically.
SerialEncoder encodes a log piece by piece (time span after time span) into the same bytes, for
dumps too long to hold (attlog simulate).
"""
from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from ..types import RawImuLog
from ..atomic import atomic_output
from ..errors import ConfigError
from .serial_protocol import (
    HeaderInfo,
    encode_event_frame,
    encode_header_frame,
    encode_imu_frames,
    encode_mag_frames,
)

__all__ = ["SerialEncoder", "encode_serial_dump", "write_dump_bytes", "write_serial_dump"]

_PRIO_HEADER, _PRIO_IMU, _PRIO_MAG, _PRIO_EVENT = 0, 1, 2, 3


def _us(name: str, t: np.ndarray) -> np.ndarray:
    us = np.rint(np.asarray(t, dtype=np.float64) * 1e6).astype(np.int64)
    if us.shape[0] > 1 and not np.all(np.diff(us) > 0):
        raise ConfigError(f"{name}: times closer than 1 µs cannot be told apart on the device clock")
    return us


class SerialEncoder:
    """encode_serial_dump in pieces: encode(raw) of consecutive time spans of one log returns,
    piece after piece, the bytes of one encode_serial_dump of the whole log (the device clock,
    the sequence counter and the header times carry on). Every sample of a piece must come at
    least 1 µs after every sample of the piece before. Arguments as encode_serial_dump's."""

    def __init__(self, header: dict[str, Any] | HeaderInfo, *, seed: int = 0, header_every_s: float = 10.0,
                 clock_start_us: int | None = None, seq_start: int | None = None) -> None:
        self.info = header if isinstance(header, HeaderInfo) else HeaderInfo.from_dict(dict(header))
        rng = np.random.default_rng(seed)
        self.clock0 = int(rng.integers(0, 1 << 32)) if clock_start_us is None else int(clock_start_us)
        self.seq0 = int(rng.integers(0, 1 << 16)) if seq_start is None else int(seq_start)
        if not 0 <= self.clock0 < 1 << 32 or not 0 <= self.seq0 < 1 << 16:
            raise ValueError("clock_start_us must be a u32 and seq_start a u16")
        if not header_every_s > 0:
            raise ValueError("header_every_s must be > 0")
        self.every = int(round(header_every_s * 1e6))
        self.t0: int | None = None  # µs of the first sample: the device clock's and the headers' origin
        self.t_end: int | None = None  # µs of the last sample encoded so far
        self.headers = 0  # headers sent so far
        self.frames = 0  # frames sent so far

    def encode(self, raw: RawImuLog, events: tuple[tuple[float, int, str], ...] | None = None) -> bytes:
        """The frames of the next piece (events default to raw.events), in transmission order."""
        events = tuple(raw.events) if events is None else tuple(events)
        imu_us = _us("imu_t", raw.imu_t)
        mag_us = _us("mag_t", raw.mag_t)
        ev_us = np.array([int(round(e[0] * 1e6)) for e in events], dtype=np.int64)
        all_t = np.concatenate([imu_us, mag_us, ev_us])
        if not all_t.shape[0]:
            return b""
        lo, hi = int(all_t.min()), int(all_t.max())
        if self.t_end is not None and lo <= self.t_end:
            raise ValueError("a piece of the dump starts before the previous one ended (by 1 µs at least)")
        t0 = self.t0 = lo if self.t0 is None else self.t0
        self.t_end = hi
        last = (hi - t0) // self.every
        hdr_us = t0 + self.every * np.arange(self.headers, last + 1, dtype=np.int64)
        self.headers = max(self.headers, last + 1)

        times = np.concatenate([hdr_us, imu_us, mag_us, ev_us])
        prio = np.concatenate([np.full(hdr_us.shape[0], _PRIO_HEADER), np.full(imu_us.shape[0], _PRIO_IMU),
                               np.full(mag_us.shape[0], _PRIO_MAG), np.full(ev_us.shape[0], _PRIO_EVENT)])
        n_total = times.shape[0]
        order = np.lexsort((np.arange(n_total), prio, times))  # stable: time, then type, then input order
        pos = np.empty(n_total, dtype=np.int64)
        pos[order] = np.arange(n_total)
        seq = (self.seq0 + self.frames + pos) & 0xFFFF
        self.frames += n_total
        dev_t = (self.clock0 + (times - t0)) & 0xFFFFFFFF

        sl_h = slice(0, hdr_us.shape[0])
        sl_i = slice(sl_h.stop, sl_h.stop + imu_us.shape[0])
        sl_m = slice(sl_i.stop, sl_i.stop + mag_us.shape[0])
        sl_e = slice(sl_m.stop, n_total)

        blocks: list[tuple[slice, np.ndarray]] = [
            (sl_h, encode_header_frame(seq[sl_h], dev_t[sl_h], self.info)),
            (sl_i, encode_imu_frames(seq[sl_i], dev_t[sl_i], raw.gyro, raw.accel)),
            (sl_m, encode_mag_frames(seq[sl_m], dev_t[sl_m], raw.mag)),
        ]
        ev_frames = [encode_event_frame(int(seq[sl_e][i]), int(dev_t[sl_e][i]), int(code), str(text))
                     for i, (_, code, text) in enumerate(events)]
        sizes = np.empty(n_total, dtype=np.int64)
        for sl, frames in blocks:
            sizes[sl] = frames.shape[1] if frames.shape[0] else 0
        sizes[sl_e] = [len(f) for f in ev_frames]
        off_sorted = np.cumsum(sizes[order]) - sizes[order]
        offsets = off_sorted[pos]
        out = np.empty(int(sizes.sum()), dtype=np.uint8)
        for sl, frames in blocks:
            if frames.shape[0]:
                out[offsets[sl][:, None] + np.arange(frames.shape[1])] = frames
        for off, frame in zip(offsets[sl_e], ev_frames):
            out[off:off + len(frame)] = np.frombuffer(frame, dtype=np.uint8)
        return out.tobytes()


def encode_serial_dump(
    raw: RawImuLog,
    header: dict[str, Any] | HeaderInfo,
    *,
    seed: int = 0,
    header_every_s: float = 10.0,
    events: tuple[tuple[float, int, str], ...] | None = None,
    clock_start_us: int | None = None,
    seq_start: int | None = None,
) -> bytes:
    """The bytes of a serial dump of `raw` (counts must be whole numbers: gyro/accel 0..65535,
    mag −32768..32767). `header`: HeaderInfo or a mapping of its fields. `events` default to
    raw.events. Returns the frames concatenated in transmission order (SerialEncoder, one piece)."""
    enc = SerialEncoder(header, seed=seed, header_every_s=header_every_s, clock_start_us=clock_start_us,
                        seq_start=seq_start)
    data = enc.encode(raw, events)
    if not data:
        raise ValueError("nothing to write: the log has no samples")
    return data


def write_serial_dump(
    path: str | os.PathLike[str],
    raw: RawImuLog,
    header: dict[str, Any] | HeaderInfo,
    *,
    seed: int = 0,
    header_every_s: float = 10.0,
    events: tuple[tuple[float, int, str], ...] | None = None,
    clock_start_us: int | None = None,
    seq_start: int | None = None,
) -> Path | None:
    """Encode `raw` (see encode_serial_dump) and write it atomically to `path` ("-": stdout).
    Returns the path written (None for stdout)."""
    data = encode_serial_dump(raw, header, seed=seed, header_every_s=header_every_s, events=events,
                              clock_start_us=clock_start_us, seq_start=seq_start)
    return write_dump_bytes(path, data)


def write_dump_bytes(path: str | os.PathLike[str], data: bytes) -> Path | None:
    """Write the bytes of a dump (e.g. after attlog.simulation.faults.inject_faults) atomically
    to `path`, or to stdout for "-". Returns the path written (None for stdout)."""
    if str(path) == "-":
        out = getattr(sys.stdout, "buffer", None)
        if out is None:
            raise ValueError("stdout is not a binary stream")
        out.write(data)
        out.flush()
        return None
    with atomic_output(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
    return Path(path)
