"""Reader of attlog serial dumps (docs/serial-protocol.md): frames → RawImuLog → ImuLog.

A serial dump is the byte stream a board sends and a terminal program saves: it may start
mid-frame, lose bytes, flip bits, repeat frames (buffer overruns) and end mid-frame. The
reader

* finds frames anywhere: a compiled scanner (numba, CRC table generated from
  ``binascii.crc_hqx``) walks the bytes once; at a sync word whose frame is complete and whose
  CRC matches, the frame is accepted and its bytes consumed; otherwise the scan moves on by one
  byte (so garbage, damaged frames and false sync words never hide the next good frame);
* reads in chunks (default 8 MiB) with the partial frame at the end of a chunk carried over,
  so memory holds one chunk plus the decoded samples, never the whole file;
* takes the accepted frames in stream order, in the same compiled pass: duplicates (same
  type, sequence number and timestamp as the frame before or as a recent one: a repeated or
  re-sent buffer, told from a device reset even when its first copy was damaged) are dropped
  and counted; sequence gaps count lost frames (no sample is invented: the time step over a gap
  is the real one); the u32 µs device clock is unwrapped (monotonic, 64-bit) and time is
  given in seconds since the first frame; a clock that jumps back (device reset) is counted
  and bridged by one nominal IMU period. IMU and MAG counts go straight into the float64
  arrays of the RawImuLog; HEADER and EVENT frames (few) are parsed in Python.

Everything is counted in the ReadReport; nothing is printed. ``looks_like_serial(head)`` is
the content sniffer for format auto-detection.
"""
from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np

from ..calibration.device_profile import DeviceProfile, load_device_profile_info
from ..calibration.models import DeviceModel
from ..errors import LogFormatError
from ..types import ImuLog, LogMeta, RawImuLog, ReadReport
from .serial_protocol import (
    CRC_SIZE,
    CRC_TABLE,
    FRAME_HEADER,
    HEADER_SIZE,
    MAX_FRAME_SIZE,
    MIN_PAYLOAD,
    SYNC0,
    SYNC1,
    HeaderInfo,
    decode_event_payload,
    iter_frames,
)

__all__ = ["FORMAT_NAME", "SerialChunks", "frame_spans", "looks_like_serial", "read_serial", "read_serial_log",
           "read_serial_raw", "resolve_profile"]

#: LogMeta.format of logs read here.
FORMAT_NAME = "attlog-serial"

_MIN_FRAME = HEADER_SIZE + CRC_SIZE
_MAX_RESERVE = 2 << 30  # file bytes for which sample arrays are reserved up front


# ------------------------------------------------------------------ compiled scanner

# Layout of the kernel's int64 `state` vector (carried from chunk to chunk).
S_STARTED, S_PREV_TYPE, S_PREV_SEQ, S_PREV_TS, S_LAST_SEQ, S_LAST_TS, S_LAST_REL = 0, 1, 2, 3, 4, 5, 6
S_FIRST_TS, S_LAST_IMU, S_LAST_MAG, S_NOMINAL, S_NOMINAL_SET, S_RING_POS = 7, 8, 9, 10, 11, 12
#: The last RING accepted frames' (type, seq, t_us), from state[S_RING]: a frame whose clock goes
#: back and that is one of them, or fits among them, is a re-sent buffer (a duplicate), not a
#: device reset.
S_RING, RING = 13, 1024
#: A frame whose clock goes back and that the ring does not settle is judged by the frames in the
#: LOOK_BYTES bytes after it (at most LOOK_FRAMES of them): the scan carries it over to the next
#: chunk until those bytes are in, so the verdict does not depend on where chunks end.
LOOK_BYTES, LOOK_FRAMES = 4096, 32
N_STATE = S_RING + RING
# Layout of the int64 `counts` vector: totals (accumulated) then per-call outputs.
C_ROWS, C_CRC, C_SKIPPED, C_LOST, C_DUPS, C_TRUNC, C_UNKNOWN, C_MALFORMED, C_TIME = 0, 1, 2, 3, 4, 5, 6, 7, 8
C_IMU, C_MAG, C_WRAPS, C_RESETS = 9, 10, 11, 12
C_STOP, C_N_IMU, C_N_MAG, C_N_OTHER, C_N_SPANS = 13, 14, 15, 16, 17
N_COUNTS = 18


def _decode_py(buf, n, final, table, state, counts, imu_t, gyro, accel, mag_t, mag,
               other_start, other_rel, spans):  # pragma: no cover - compiled by numba
    """One pass over buf[:n]: find CRC-valid frames and interpret them in stream order.

    At each position: not a sync word → skip one byte; a sync word whose frame is incomplete
    → stop here (carry-over) unless `final`, when it marks a truncated frame and the scan goes
    on; CRC mismatch → count, skip one byte; CRC match → the frame is accepted and its bytes
    consumed. Accepted frames: a repeat of the previous one (type, seq, t_us) is a duplicate,
    and so is a frame whose clock goes back and that is re-sent: one of the last RING frames,
    one whose seq and time fit among theirs (its first copy lost), or one followed, within
    LOOK_BYTES, by such a copy or by a frame that carries on after the last one (seq and time
    both ahead; a frame whose seq was taken with another time, or ahead with its time behind,
    says reset instead, as does no verdict); otherwise the clock is unwrapped (steps taken modulo 2**32; a step ≥ 2**31 is the clock
    going back, bridged by one nominal period), sequence gaps counted as lost frames, and IMU
    / MAG payloads written out with their time (µs since the first frame) when that time is
    after the stream's previous one (imu_t / mag_t in s, counts as float64 into gyro, accel,
    mag, from index 0 of the arrays given). HEADER and EVENT frames are listed for Python.
    `spans` (k, 5), if it has rows, receives start/type/length/seq/t_us of every accepted frame."""
    p = 0
    skipped = 0
    crc_fail = 0
    pending = 0
    n_imu = 0
    n_mag = 0
    n_other = 0
    n_spans = 0
    record = spans.shape[0] > 0
    while p + 1 < n:
        if buf[p] != SYNC0 or buf[p + 1] != SYNC1:
            p += 1
            skipped += 1
            continue
        if p + _MIN_FRAME > n:
            if not final:
                break
            pending = 1
            p += 1
            skipped += 1
            continue
        length = np.int64(buf[p + 3])
        end = p + _MIN_FRAME + length
        if end > n:
            if not final:
                break
            pending = 1
            p += 1
            skipped += 1
            continue
        crc = np.int64(0xFFFF)
        for j in range(p + 2, end - 2):
            crc = ((crc << 8) & 0xFFFF) ^ np.int64(table[((crc >> 8) ^ np.int64(buf[j])) & 0xFF])
        if crc != (np.int64(buf[end - 2]) | (np.int64(buf[end - 1]) << 8)):
            crc_fail += 1
            p += 1
            skipped += 1
            continue
        # ---- an accepted frame
        ftype = np.int64(buf[p + 2])
        seq = np.int64(buf[p + 4]) | (np.int64(buf[p + 5]) << 8)
        ts = (np.int64(buf[p + 6]) | (np.int64(buf[p + 7]) << 8) | (np.int64(buf[p + 8]) << 16)
              | (np.int64(buf[p + 9]) << 24))
        key = (ftype << 48) | (seq << 32) | ts
        dup = False
        if state[S_STARTED] == 1 and ftype == state[S_PREV_TYPE] and seq == state[S_PREV_SEQ] \
                and ts == state[S_PREV_TS]:
            dup = True
        elif state[S_STARTED] == 1 and ((ts - state[S_LAST_TS]) & 0xFFFFFFFF) >= 0x80000000:
            # The clock went back: a re-sent frame (a duplicate) or a device reset? A re-sent
            # frame is one of the last RING frames, or (its first copy lost to damage) fits
            # among them: its seq and time both between those of frames already taken.
            last_seq = state[S_LAST_SEQ]
            last_ts = state[S_LAST_TS]
            db = (last_seq - seq) & 0xFFFF
            older = False
            fits = 0 < db < 0x8000
            for i in range(RING):
                e = state[S_RING + i]
                if e == key:
                    dup = True
                    break
                if e < 0 or not fits:
                    continue
                es = (e >> 32) & 0xFFFF
                et = e & 0xFFFFFFFF
                d = (last_seq - es) & 0xFFFF
                if d >= 0x8000 or ((last_ts - et) & 0xFFFFFFFF) >= 0x80000000:
                    continue  # not on the timeline that ends at the last frame (before a reset)
                if d == db:
                    fits = False  # its seq was taken with another time: not a copy
                elif d > db:
                    older = True
                    if ((ts - et) & 0xFFFFFFFF) >= 0x80000000:
                        fits = False
                elif ((et - ts) & 0xFFFFFFFF) >= 0x80000000:
                    fits = False
            if not dup and fits and older:
                dup = True
            if not dup:
                # Look ahead, over the frames in the next LOOK_BYTES bytes (up to LOOK_FRAMES):
                # a copy of a frame taken, or one that carries on after the last frame (seq and
                # time both ahead), makes this one a re-sent frame; a frame whose seq was taken
                # with another time, or whose seq is ahead while its time is behind (or the
                # reverse), makes it a reset, as does no decision.
                limit = end + LOOK_BYTES
                if limit > n:
                    if not final:
                        break  # decided when the next bytes are in: carried over from here
                    limit = n
                q = end
                seen = 0
                verdict = 0
                while verdict == 0 and seen < LOOK_FRAMES and q + _MIN_FRAME <= limit:
                    if buf[q] != SYNC0 or buf[q + 1] != SYNC1:
                        q += 1
                        continue
                    fend = q + _MIN_FRAME + np.int64(buf[q + 3])
                    if fend > limit:
                        q += 1
                        continue
                    fcrc = np.int64(0xFFFF)
                    for j in range(q + 2, fend - 2):
                        fcrc = ((fcrc << 8) & 0xFFFF) ^ np.int64(table[((fcrc >> 8) ^ np.int64(buf[j])) & 0xFF])
                    if fcrc != (np.int64(buf[fend - 2]) | (np.int64(buf[fend - 1]) << 8)):
                        q += 1
                        continue
                    fseq = np.int64(buf[q + 4]) | (np.int64(buf[q + 5]) << 8)
                    fts = (np.int64(buf[q + 6]) | (np.int64(buf[q + 7]) << 8) | (np.int64(buf[q + 8]) << 16)
                           | (np.int64(buf[q + 9]) << 24))
                    fkey = (np.int64(buf[q + 2]) << 48) | (fseq << 32) | fts
                    for i in range(RING):
                        e = state[S_RING + i]
                        if e == fkey:
                            verdict = 1
                            break
                        if e >= 0 and ((e >> 32) & 0xFFFF) == fseq \
                                and ((last_seq - fseq) & 0xFFFF) < 0x8000 \
                                and ((last_ts - (e & 0xFFFFFFFF)) & 0xFFFFFFFF) < 0x80000000:
                            verdict = 2
                            break
                    if verdict == 0:
                        seq_ahead = 0 < ((fseq - last_seq) & 0xFFFF) < 0x8000
                        ts_ahead = ((fts - last_ts) & 0xFFFFFFFF) < 0x80000000
                        if seq_ahead and ts_ahead:
                            verdict = 1
                        elif seq_ahead or ts_ahead:
                            verdict = 2
                    q = fend
                    seen += 1
                dup = verdict == 1
        pending = 0
        start = p
        p = end
        counts[C_ROWS] += 1
        if record:
            spans[n_spans, 0] = start
            spans[n_spans, 1] = ftype
            spans[n_spans, 2] = length
            spans[n_spans, 3] = seq
            spans[n_spans, 4] = ts
            n_spans += 1
        if dup:
            counts[C_DUPS] += 1
            continue
        state[S_RING + state[S_RING_POS]] = key
        state[S_RING_POS] = (state[S_RING_POS] + 1) % RING
        state[S_PREV_TYPE] = ftype
        state[S_PREV_SEQ] = seq
        state[S_PREV_TS] = ts
        if state[S_STARTED] == 0:
            state[S_STARTED] = 1
            state[S_FIRST_TS] = ts
            state[S_LAST_TS] = ts
            state[S_LAST_SEQ] = (seq - 1) & 0xFFFF
            state[S_LAST_REL] = 0
        dts = (ts - state[S_LAST_TS]) & 0xFFFFFFFF
        if dts >= 0x80000000:
            counts[C_RESETS] += 1
            dts = state[S_NOMINAL]
        else:
            if ts < state[S_LAST_TS]:
                counts[C_WRAPS] += 1
            gap = (seq - state[S_LAST_SEQ]) & 0xFFFF
            if gap > 0:
                counts[C_LOST] += gap - 1
        rel = state[S_LAST_REL] + dts
        state[S_LAST_REL] = rel
        state[S_LAST_TS] = ts
        state[S_LAST_SEQ] = seq
        a = start + 10
        if ftype == 2:  # IMU
            if length < 12:
                counts[C_MALFORMED] += 1
            elif rel <= state[S_LAST_IMU]:
                counts[C_TIME] += 1
            else:
                imu_t[n_imu] = rel * 1e-6
                for c in range(3):
                    gyro[n_imu, c] = np.int64(buf[a + 2 * c]) | (np.int64(buf[a + 2 * c + 1]) << 8)
                    accel[n_imu, c] = np.int64(buf[a + 6 + 2 * c]) | (np.int64(buf[a + 7 + 2 * c]) << 8)
                n_imu += 1
                state[S_LAST_IMU] = rel
        elif ftype == 3:  # MAG
            if length < 6:
                counts[C_MALFORMED] += 1
            elif rel <= state[S_LAST_MAG]:
                counts[C_TIME] += 1
            else:
                mag_t[n_mag] = rel * 1e-6
                for c in range(3):
                    v = np.int64(buf[a + 2 * c]) | (np.int64(buf[a + 2 * c + 1]) << 8)
                    if v >= 0x8000:
                        v -= 0x10000
                    mag[n_mag, c] = v
                n_mag += 1
                state[S_LAST_MAG] = rel
        elif ftype == 1 or ftype == 4:  # HEADER, EVENT: parsed in Python
            if length < (26 if ftype == 1 else 2):
                counts[C_MALFORMED] += 1
            else:
                other_start[n_other] = start
                other_rel[n_other] = rel
                n_other += 1
                if ftype == 1 and state[S_NOMINAL_SET] == 0:
                    rate_mhz = (np.int64(buf[a + 8]) | (np.int64(buf[a + 9]) << 8)
                                | (np.int64(buf[a + 10]) << 16) | (np.int64(buf[a + 11]) << 24))
                    if rate_mhz > 0:
                        state[S_NOMINAL] = max(1, (1000000000 + rate_mhz // 2) // rate_mhz)
                        state[S_NOMINAL_SET] = 1
        else:
            counts[C_UNKNOWN] += 1
    if final:
        skipped += n - p
        p = n
        counts[C_TRUNC] = pending
    counts[C_SKIPPED] += skipped
    counts[C_CRC] += crc_fail
    counts[C_STOP] = p
    counts[C_N_IMU] = n_imu
    counts[C_N_MAG] = n_mag
    counts[C_N_OTHER] = n_other
    counts[C_N_SPANS] = n_spans


_KERNEL: Callable[..., None] | None = None


def _kernel() -> Callable[..., None]:
    """The compiled scanner (numba imported and the function compiled, or loaded from the
    on-disk cache, on first use so that importing this module stays cheap)."""
    global _KERNEL
    if _KERNEL is None:
        from numba import njit

        _KERNEL = njit(cache=True, nogil=True)(_decode_py)
    return _KERNEL


def _scan_view(buf: np.ndarray) -> np.ndarray:
    """The bytes as the scanner is compiled for them: contiguous uint8, read-only (it only reads
    them; a file's buffer and bytes from memory then share one compiled version)."""
    view = np.ascontiguousarray(buf, dtype=np.uint8).view()
    view.flags.writeable = False
    return view


def _new_state() -> np.ndarray:
    state = np.zeros(N_STATE, dtype=np.int64)
    state[S_PREV_TYPE] = state[S_PREV_SEQ] = state[S_PREV_TS] = -1
    state[S_RING:] = -1
    state[S_LAST_IMU] = state[S_LAST_MAG] = -(1 << 62)
    state[S_NOMINAL] = 10_000  # µs; replaced by the first HEADER's IMU period
    return state


def frame_spans(data: bytes | bytearray | memoryview | np.ndarray) -> dict[str, np.ndarray]:
    """Every CRC-valid frame of an in-memory dump, found with the compiled scanner:
    arrays "start" (byte offset), "size" (bytes), "type", "seq", "t_us" (raw device time),
    duplicates included."""
    buf = data.astype(np.uint8, copy=False) if isinstance(data, np.ndarray) else np.frombuffer(data, dtype=np.uint8)
    n = buf.shape[0]
    cap = n // _MIN_FRAME + 1
    spans = np.empty((cap, 5), dtype=np.int64)
    dec = _Decoder()
    dec.run(buf, n, True, spans)
    k = int(dec.counts[C_N_SPANS])
    sp = spans[:k]
    return {"start": sp[:, 0].copy(), "size": sp[:, 2] + _MIN_FRAME, "type": sp[:, 1].copy(),
            "seq": sp[:, 3].copy(), "t_us": sp[:, 4].copy()}


# ------------------------------------------------------------------ sniffing

def looks_like_serial(head: bytes) -> bool:
    """True if `head` (the first bytes of a file, e.g. 64 KiB) holds at least one CRC-valid
    attlog frame of a known type. Pure Python, no numba: cheap enough for format detection.
    A random or text file passes with probability ~ len(head) · 2⁻³², i.e. never in practice."""
    for fr in iter_frames(head):
        if fr.type in MIN_PAYLOAD and len(fr.payload) >= MIN_PAYLOAD[fr.type]:
            return True
    return False


# ------------------------------------------------------------------ decoder state

class _Decoder:
    """Runs the kernel over consecutive chunks; keeps the state and the decoded samples.

    Samples are written by the kernel straight into float64 arrays (the dtype RawImuLog
    holds), so nothing is copied afterwards. Their capacity is reserved from the file size
    when it is known (untouched pages cost no memory) and grows by doubling otherwise."""

    def __init__(self, size_hint: int = 0) -> None:
        self.state = _new_state()
        self.counts = np.zeros(N_COUNTS, dtype=np.int64)
        self.n_imu = 0
        self.n_mag = 0
        self.imu_t = np.empty(0)
        self.gyro = np.empty((0, 3))
        self.accel = np.empty((0, 3))
        self.mag_t = np.empty(0)
        self.mag = np.empty((0, 3))
        if size_hint > 0:
            size_hint = min(size_hint, _MAX_RESERVE)
            self._grow_imu(size_hint // 24 + 1)
            self._grow_mag(size_hint // 18 + 1)
        self.events: list[tuple[float, int, str]] = []
        self.headers: list[tuple[float, HeaderInfo]] = []
        self.n_headers = 0
        self.header_changes = 0
        self.bytes_total = 0
        self._cap = -1
        self._other: tuple[np.ndarray, np.ndarray] = (np.empty(0, np.int64), np.empty(0, np.int64))
        self._no_spans = np.empty((0, 5), dtype=np.int64)

    @staticmethod
    def _grown(a: np.ndarray, used: int, cap: int) -> np.ndarray:
        new = np.empty((cap,) + a.shape[1:], dtype=a.dtype)
        new[:used] = a[:used]
        return new

    def _grow_imu(self, cap: int) -> None:
        arrays = (self.imu_t, self.gyro, self.accel)
        self.imu_t, self.gyro, self.accel = (self._grown(a, self.n_imu, cap) for a in arrays)

    def _grow_mag(self, cap: int) -> None:
        self.mag_t, self.mag = (self._grown(a, self.n_mag, cap) for a in (self.mag_t, self.mag))

    def run(self, buf: np.ndarray, n: int, final: bool, spans: np.ndarray | None = None) -> int:
        """Decode the frames of buf[:n]; returns where the undecoded tail (carry-over) starts."""
        need_imu, need_mag = self.n_imu + n // 24 + 1, self.n_mag + n // 18 + 1
        if need_imu > self.imu_t.shape[0]:
            self._grow_imu(max(need_imu, 2 * self.imu_t.shape[0]))
        if need_mag > self.mag_t.shape[0]:
            self._grow_mag(max(need_mag, 2 * self.mag_t.shape[0]))
        if n > self._cap:
            self._cap = n
            self._other = (np.empty(n // _MIN_FRAME + 1, np.int64), np.empty(n // _MIN_FRAME + 1, np.int64))
        o_start, o_rel = self._other
        i, m = self.n_imu, self.n_mag
        _kernel()(_scan_view(buf), int(n), bool(final), CRC_TABLE, self.state, self.counts, self.imu_t[i:],
                  self.gyro[i:], self.accel[i:], self.mag_t[m:], self.mag[m:], o_start, o_rel,
                  self._no_spans if spans is None else spans)
        c = self.counts
        k_imu, k_mag, k_other = int(c[C_N_IMU]), int(c[C_N_MAG]), int(c[C_N_OTHER])
        c[C_IMU] += k_imu
        c[C_MAG] += k_mag
        self.n_imu += k_imu
        self.n_mag += k_mag
        for j in range(k_other):  # HEADER and EVENT frames: few, parsed here
            a = int(o_start[j])
            ftype, length = int(buf[a + 2]), int(buf[a + 3])
            payload = buf[a + HEADER_SIZE:a + HEADER_SIZE + length].tobytes()
            t = float(o_rel[j]) * 1e-6
            if ftype == FRAME_HEADER:
                self._header(t, HeaderInfo.unpack(payload))
            else:
                self.events.append((t, *decode_event_payload(payload)))
        return int(c[C_STOP])

    def take(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The samples decoded since the last take (copies), the arrays then reused: a reader
        that passes each chunk on holds one chunk's samples, not the whole log's."""
        i, m = self.n_imu, self.n_mag
        out = (self.imu_t[:i].copy(), self.gyro[:i].copy(), self.accel[:i].copy(), self.mag_t[:m].copy(),
               self.mag[:m].copy())
        self.n_imu = self.n_mag = 0
        return out

    def _header(self, t: float, info: HeaderInfo) -> None:
        self.n_headers += 1
        if self.headers and info != self.headers[-1][1]:
            self.header_changes += 1
        if (not self.headers or info != self.headers[-1][1]) and len(self.headers) < 16:
            self.headers.append((t, info))


# ------------------------------------------------------------------ sources

def _label(source: Any) -> str:
    if isinstance(source, (str, os.PathLike)):
        return "<stdin>" if str(source) == "-" else str(source)
    return getattr(source, "name", None) or "<stream>"


def _open(source: Any, label: str) -> tuple[IO[bytes], bool]:
    """A binary stream for `source` and whether we must close it."""
    if isinstance(source, (str, os.PathLike)):
        if str(source) == "-":
            return getattr(sys.stdin, "buffer", sys.stdin), False
        p = Path(source)
        if p.is_dir():
            raise LogFormatError(f"{label}: is a directory, not a serial dump")
        try:
            return open(p, "rb"), True
        except FileNotFoundError:
            raise LogFormatError(f"{label}: no such file") from None
        except OSError as exc:
            raise LogFormatError(f"{label}: cannot read: {exc.strerror or exc}") from None
    if hasattr(source, "readinto") or hasattr(source, "read"):
        return source, False
    raise TypeError(f"source must be a path, '-' or a binary stream, not {type(source).__name__}")


def _read_into(fh: IO[bytes], view: memoryview) -> int:
    if hasattr(fh, "readinto"):
        got = fh.readinto(view)
        return int(got or 0)
    data = fh.read(len(view))
    if isinstance(data, str):
        raise TypeError("the serial reader needs a binary stream")
    view[:len(data)] = data
    return len(data)


def read_serial_raw(
    source: str | os.PathLike[str] | IO[bytes], *, chunk_size: int = 8 << 20, label: str | None = None
) -> RawImuLog:
    """Decode an attlog serial dump into raw counts.

    `source`: a path, "-" for standard input (sys.stdin.buffer), or a binary stream. Returns a
    RawImuLog: imu_t (s since the first frame), gyro/accel ADC counts, mag_t and mag counts,
    events (t, code, text); meta.extra holds the HEADER contents, the device time of the first
    frame and the clock-wrap count; report as described in docs/serial-protocol.md.
    Raises LogFormatError (one line naming the source) when no valid frame is found or fewer
    than two IMU frames are. `label` names the source in messages and meta.source (default:
    the path, "<stdin>" for "-", or the stream's .name)."""
    if chunk_size < 1:
        raise ValueError("chunk_size must be positive")
    label = label or _label(source)
    fh, close = _open(source, label)
    try:
        size_hint = os.fstat(fh.fileno()).st_size if close else 0
    except (OSError, AttributeError, ValueError):
        size_hint = 0
    dec = _Decoder(size_hint)
    try:
        for _ in _decode_stream(fh, dec, chunk_size, label):
            pass
    finally:
        if close:
            fh.close()
    return _finish(dec, label)


def _decode_stream(fh: IO[bytes], dec: _Decoder, chunk_size: int, label: str) -> Iterator[None]:
    """Run `dec` over the stream's bytes, `chunk_size` at a time (the partial frame at the end of
    a chunk carried over); yields after each chunk is decoded."""
    buf = np.empty(chunk_size + MAX_FRAME_SIZE + LOOK_BYTES, dtype=np.uint8)
    view = memoryview(buf)
    have = 0
    while True:
        try:
            got = _read_into(fh, view[have:have + chunk_size])
        except OSError as exc:
            raise LogFormatError(f"{label}: cannot read: {exc.strerror or exc}") from None
        dec.bytes_total += got
        n = have + got
        final = got == 0
        stop = dec.run(buf, n, final)
        yield
        if final:
            break
        tail = n - stop
        buf[:tail] = buf[stop:n]
        have = tail


class SerialChunks:
    """An attlog serial dump decoded chunk by chunk: iterating yields, per `chunk_size` bytes,
    the samples decoded from them as raw counts (imu_t, gyro, accel, mag_t, mag); afterwards
    `report` and `meta` are those read_serial_raw gives (LogFormatError where it raises). Memory
    holds one chunk of bytes and its samples. Iterable once."""

    def __init__(self, source: str | os.PathLike[str] | IO[bytes], *, chunk_size: int = 8 << 20,
                 label: str | None = None) -> None:
        if chunk_size < 1:
            raise ValueError("chunk_size must be positive")
        self.source, self.chunk_size = source, chunk_size
        self.label = label or _label(source)
        self.report: ReadReport | None = None
        self.meta: LogMeta | None = None

    def __iter__(self) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
        fh, close = _open(self.source, self.label)
        dec = _Decoder()
        try:
            for _ in _decode_stream(fh, dec, self.chunk_size, self.label):
                yield dec.take()
        finally:
            if close:
                fh.close()
        self.report, self.meta = _report_and_meta(dec, self.label)


def _finish(dec: _Decoder, label: str) -> RawImuLog:
    report, meta = _report_and_meta(dec, label)
    return RawImuLog(
        imu_t=dec.imu_t[:dec.n_imu], gyro=dec.gyro[:dec.n_imu], accel=dec.accel[:dec.n_imu],
        mag_t=dec.mag_t[:dec.n_mag], mag=dec.mag[:dec.n_mag],
        meta=meta, report=report, events=tuple(dec.events),
    )


def _report_and_meta(dec: _Decoder, label: str) -> tuple[ReadReport, LogMeta]:
    """What a finished decode read and skipped, and the dump's metadata; LogFormatError (one
    line naming the source) when no valid frame or fewer than two IMU frames were found."""
    v = dec.counts
    c = {
        "rows": int(v[C_ROWS]), "crc failures": int(v[C_CRC]), "bytes skipped": int(v[C_SKIPPED]),
        "lost frames": int(v[C_LOST]), "duplicates": int(v[C_DUPS]), "truncated frame": int(v[C_TRUNC]),
        "unknown frame types": int(v[C_UNKNOWN]), "malformed frames": int(v[C_MALFORMED]),
        "time not increasing": int(v[C_TIME]), "frames IMU": int(v[C_IMU]), "frames MAG": int(v[C_MAG]),
        "frames HEADER": dec.n_headers, "frames EVENT": len(dec.events), "clock wraps": int(v[C_WRAPS]),
        "clock resets": int(v[C_RESETS]),
    }
    if c["rows"] == 0:
        what = "empty input" if dec.bytes_total == 0 else f"no valid frame in {dec.bytes_total} bytes"
        raise LogFormatError(f"{label}: not an attlog serial dump ({what})")
    if c["frames IMU"] < 2:
        raise LogFormatError(f"{label}: {c['frames IMU']} IMU frame(s) in {dec.bytes_total} bytes "
                             f"({c['rows']} valid frames); at least 2 are needed")

    skipped = {k: c[k] for k in ("crc failures", "bytes skipped", "lost frames", "duplicates",
                                 "truncated frame", "unknown frame types")}
    # a clock that went back (a device reset, or a gap of 36 min or more folded by the u32 µs
    # clock) loses the time across it: lost input, for the warning and --strict
    skipped |= {k: c[k] for k in ("malformed frames", "time not increasing", "clock resets") if c[k]}
    counts = {k: c[k] for k in ("frames IMU", "frames MAG", "frames HEADER", "frames EVENT", "clock wraps")}
    report = ReadReport(rows=c["rows"], skipped=skipped, counts=counts)
    header = dec.headers[0][1] if dec.headers else None
    extra: dict[str, Any] = {
        "protocol": "attlog serial",
        "bytes": dec.bytes_total,
        "clock_wraps": c["clock wraps"],
        "t0_device_us": int(dec.state[S_FIRST_TS]),
        "header": header.to_dict() if header else None,
        "headers": [{"t": t, **h.to_dict()} for t, h in dec.headers],
        "header_changes": dec.header_changes,
        "device_id": header.device_id if header else None,
        "protocol_version": header.version if header else None,
        "events": [list(e) for e in dec.events],
    }
    return report, LogMeta(source=label, format=FORMAT_NAME, extra=extra)


# ------------------------------------------------------------------ counts → SI

def resolve_profile(profile: Any, header: dict[str, Any] | None) -> tuple[Any, str, list[str]]:
    """(DeviceModel, description, notes) for `profile` (DeviceModel, DeviceProfile, path or None)
    and the dump's first HEADER (meta.extra["header"]): the model does not depend on the header,
    only the notes do."""

    notes: list[str] = []
    if isinstance(profile, DeviceModel):
        return profile, profile.name or "given device model", notes
    if isinstance(profile, DeviceProfile):
        info = profile
    elif profile is not None:
        info = load_device_profile_info(profile)
    else:
        info = load_device_profile_info(None)
        if header is None:
            notes.append(f"no HEADER frame: nominal profile {info.name!r} used")
        elif header["device_id"] != info.device_id:
            notes.append(f"device id 0x{header['device_id']:08X} has no profile: "
                         f"nominal profile {info.name!r} (0x{info.device_id:08X}) used")
    if header is not None:
        if header["adc_bits"] != info.adc_bits or abs(header["adc_ref_mv"] - info.adc_reference_mv) > 0.5:
            notes.append(f"HEADER says a {header['adc_bits']}-bit ADC at {header['adc_ref_mv']} mV, "
                         f"profile {info.name!r} a {info.adc_bits}-bit ADC at {info.adc_reference_mv:g} mV")
    return info.model, info.name, notes


def read_serial(
    source: str | os.PathLike[str] | IO[bytes], profile: Any = None, *, chunk_size: int = 8 << 20,
    label: str | None = None,
) -> tuple[RawImuLog, ImuLog]:
    """Both the raw counts and the SI log of a dump (see read_serial_raw / read_serial_log)."""
    raw = read_serial_raw(source, chunk_size=chunk_size, label=label)
    model, name, notes = resolve_profile(profile, raw.meta.extra.get("header"))
    extra = dict(raw.meta.extra) | {"profile": name, "profile_notes": notes}
    meta = LogMeta(source=raw.meta.source, format=raw.meta.format, t0_utc_ns=raw.meta.t0_utc_ns,
                   body_frame=raw.meta.body_frame, world_frame=raw.meta.world_frame, extra=extra)
    raw = RawImuLog(raw.imu_t, raw.gyro, raw.accel, raw.mag_t, raw.mag, meta, raw.report, raw.events)
    return raw, model.to_imu_log(raw)


def read_serial_log(
    source: str | os.PathLike[str] | IO[bytes], profile: Any = None, *, chunk_size: int = 8 << 20,
    label: str | None = None,
) -> ImuLog:
    """Read a dump and convert counts to SI through a device profile.

    `profile`: a DeviceModel, a DeviceProfile, a profile TOML path, or None — then the shipped
    paper profile, which is the right one when the HEADER's device id is its id; otherwise it is
    used as a nominal fallback and meta.extra["profile_notes"] says so."""
    return read_serial(source, profile, chunk_size=chunk_size, label=label)[1]
