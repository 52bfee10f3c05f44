"""MAVLink telemetry logs (``.tlog``, docs/formats.md, "MAVLink tlog"): the IMU, magnetometer and
onboard attitude a ground station recorded → ImuLog, decoded here.

A tlog is a sequence of records ``[u64 big-endian µs since the Unix epoch (when the ground
station received it)][one MAVLink frame]``; a frame is

* v1: ``0xFE len seq sysid compid msgid payload[len] crc16``;
* v2: ``0xFD len incompat compat seq sysid compid msgid[3, little-endian] payload[len] crc16
  [signature, 13 bytes when incompat & 1]``; trailing zero bytes of a v2 payload are not sent
  (the receiver pads the payload with zeros to its full length).

The CRC is CRC-16/MCRF4XX (X.25: init 0xFFFF, reflected polynomial 0x8408) over the frame after
its start byte up to the end of the payload, then the message's CRC_EXTRA byte (a hash of its
definition, MESSAGES below: the public constants of the MAVLink XML definitions,
common.xml). A frame whose CRC does not match is counted ("bad CRC") and dropped.

Why not pymavlink: the reader needs eight fixed-layout messages, and numpy decodes them (and
checks their CRCs) by message type in a few array operations, where pymavlink parses and
builds a Python object per message (about 20 µs each) and brings its generated dialect modules
(several MB) into every start-up. Their layouts (fields in wire order: sorted by type size,
extensions last) and units follow common.xml.

Streams (instance N: ``imu_instance`` / ``mag_instance``):

* IMU: ``HIGHRES_IMU`` (rad/s, m/s², field ``id`` = N) first, else ``SCALED_IMU`` (N = 0),
  ``SCALED_IMU2`` (1), ``SCALED_IMU3`` (2): mrad/s, mG (×9.80665e-3 m/s²), else ``RAW_IMU``
  (``id`` = N): raw counts, read only with their scale (``raw_scale``: rad/s, m/s² and µT per
  count), refused otherwise. Accelerations are specific force (MAVLink's body frame is FRD:
  a level vehicle at rest reads −1 g on z).
* Magnetometer: the same message's x/y/zmag (SCALED: mgauss → µT ×0.1; HIGHRES: gauss ×100;
  RAW: raw_scale) where it carries a field (not all zero; HIGHRES_IMU: the rows whose
  ``fields_updated`` bits 6–8 say the field is new).
* Reference attitude: ``ATTITUDE_QUATERNION`` (q1..q4 = w x y z, body FRD → NED), else
  ``ATTITUDE`` (roll, pitch, yaw in rad, ZYX).

Only the messages of one system are read: the one that sent the IMU messages (the lowest
system id when several did; the others are counted). Time: the message's own time
(``time_usec``, or ``time_boot_ms`` × 1000), µs; a reference whose clock is another (one boot
time, one Unix time) is moved onto the IMU's by the median difference of the record times;
the UTC time of t = 0 from the records' time stamps. Records whose time jumps by more than a
day are taken as a session appended when the next record agrees with the new time.

Damage: a frame whose CRC fails is counted ("bad CRC"); a record that does not start with a
frame (a cut or corrupt length, bytes that are no record) makes the walk look for the next
position holding a plausible record (a time stamp within a day of the last one and a frame
start): "corrupt record" (each time) and "bytes skipped"; a file ending inside a record is a
"truncated file".
"""
from __future__ import annotations

import os
from array import array
from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import LogFormatError
from .flight_controller import GAUSS_TO_UT, FlightLog, Stream, assemble, ordered_streams

STX_V1, STX_V2 = 0xFE, 0xFD
G = 9.80665
#: Record time stamps attlog takes as plausible (2000-01-01 .. 2100-01-01, µs since the epoch).
T_MIN_US, T_MAX_US = 946_684_800_000_000, 4_102_444_800_000_000
#: A resynchronised record's time stamp within this of the last good one.
RESYNC_WINDOW_US = 86_400_000_000

_IMU9 = [("xacc", "<i2"), ("yacc", "<i2"), ("zacc", "<i2"), ("xgyro", "<i2"), ("ygyro", "<i2"), ("zgyro", "<i2"),
         ("xmag", "<i2"), ("ymag", "<i2"), ("zmag", "<i2")]
_SCALED = [("time_boot_ms", "<u4")] + _IMU9 + [("temperature", "<i2")]


@dataclass(frozen=True)
class Message:
    name: str
    crc_extra: int
    dtype: np.dtype  # every field, extensions included, in wire order
    base_len: int  # payload bytes without the extensions (what a v1 frame carries)


def _msg(name: str, crc_extra: int, fields: list, base_fields: int) -> Message:
    dt = np.dtype(fields)
    base = np.dtype(fields[:base_fields]).itemsize
    return Message(name, crc_extra, dt, base)


#: The messages read, by id: name, CRC_EXTRA (common.xml), fields in wire order.
MESSAGES: dict[int, Message] = {
    27: _msg("RAW_IMU", 144, [("time_usec", "<u8")] + _IMU9 + [("id", "u1"), ("temperature", "<i2")], 10),
    26: _msg("SCALED_IMU", 170, _SCALED, 10),
    116: _msg("SCALED_IMU2", 76, _SCALED, 10),
    129: _msg("SCALED_IMU3", 46, _SCALED, 10),
    105: _msg("HIGHRES_IMU", 93, [("time_usec", "<u8")] + [(n, "<f4") for n in (
        "xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro", "xmag", "ymag", "zmag", "abs_pressure",
        "diff_pressure", "pressure_alt", "temperature")] + [("fields_updated", "<u2"), ("id", "u1")], 15),
    30: _msg("ATTITUDE", 39, [("time_boot_ms", "<u4")] + [(n, "<f4") for n in (
        "roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed")], 7),
    31: _msg("ATTITUDE_QUATERNION", 246, [("time_boot_ms", "<u4")] + [(n, "<f4") for n in (
        "q1", "q2", "q3", "q4", "rollspeed", "pitchspeed", "yawspeed")] + [("repr_offset_q", "<f4", (4,))], 8),
}
NAMES = {m.name: i for i, m in MESSAGES.items()}
SCALED_BY_INSTANCE = ("SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3")


def crc_x25(rows: np.ndarray, crc: np.ndarray | None = None) -> np.ndarray:
    """CRC-16/MCRF4XX of each row of a (n, k) uint8 array (continuing `crc` when given)."""
    n = rows.shape[0]
    c = np.full(n, 0xFFFF, np.uint32) if crc is None else crc.astype(np.uint32)
    for j in range(rows.shape[1]):
        t = (rows[:, j].astype(np.uint32) ^ (c & 0xFF))
        t = (t ^ (t << 4)) & 0xFF
        c = ((c >> 8) ^ (t << 8) ^ (t << 3) ^ (t >> 4)) & 0xFFFF
    return c


def crc_bytes(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/MCRF4XX of bytes (one frame; the tests' writer and detection)."""
    for b in data:
        t = b ^ (crc & 0xFF)
        t = (t ^ (t << 4)) & 0xFF
        crc = ((crc >> 8) ^ (t << 8) ^ (t << 3) ^ (t >> 4)) & 0xFFFF
    return crc


def _frame_length(data: bytes, at: int) -> int:
    """Bytes of the frame starting at `at` (its header read), or -1 when no frame starts there
    or its header is cut."""
    n = len(data)
    if at >= n:
        return -1
    stx = data[at]
    if stx == STX_V1:
        return 8 + data[at + 1] if at + 1 < n else -1
    if stx == STX_V2:
        if at + 2 >= n:
            return -1
        return 12 + data[at + 1] + (13 if data[at + 2] & 0x01 else 0)
    return -1


def _crc_ok(data: bytes, at: int) -> bool:
    """Whether the frame at `at` is one of MESSAGES with a matching CRC (a frame followed by no
    record is kept when it is)."""
    v2 = data[at] == STX_V2
    length = data[at + 1]
    h = 10 if v2 else 6
    mid = int.from_bytes(data[at + 7:at + 10], "little") if v2 else data[at + 5]
    m = MESSAGES.get(mid)
    if m is None or at + h + length + 2 > len(data):
        return False
    crc = crc_bytes(bytes([m.crc_extra]), crc_bytes(data[at + 1:at + h + length]))
    return crc == int.from_bytes(data[at + h + length:at + h + length + 2], "little")


def _ts(data: bytes, at: int) -> int:
    return int.from_bytes(data[at:at + 8], "big")


def looks_like_tlog(head: bytes) -> bool:
    """Detection: the head is whole records, the first ones at least (up to 4, or as many as
    the head holds, at least 2 unless the head is one record), each time stamp plausible and
    not going back by more than a day."""
    pos, seen, last = 0, 0, None
    while seen < 4:
        if pos + 9 > len(head):
            break
        t = _ts(head, pos)
        if not T_MIN_US <= t <= T_MAX_US or (last is not None and not last - RESYNC_WINDOW_US <= t):
            return False
        k = _frame_length(head, pos + 8)
        if k < 0:
            return False
        if pos + 8 + k > len(head):
            break
        seen += 1
        last = t
        pos += 8 + k
    return seen >= 2 or (seen == 1 and pos == len(head))


@dataclass
class Walk:
    """Every whole frame of the file: where it starts, its version, and what the walk met."""

    starts: np.ndarray  # frame offsets
    times_us: np.ndarray  # record time stamps
    skipped: Counter
    size: int


def _links(data: bytes) -> tuple[np.ndarray, np.ndarray, list[int], list[int], list[bool]]:
    """The positions that may start a record (a frame start byte 8 bytes on), and as lists (for
    the walk's quick loop): each one's time stamp, whether it is plausible, and the index of the
    candidate its frame length leads to (-1: none there); the time stamps as an array too."""
    a = np.frombuffer(data, np.uint8)
    n = a.size
    if n < 9:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), [], [], []
    c = np.flatnonzero((a[8:] == STX_V1) | (a[8:] == STX_V2)).astype(np.int64)  # record starts
    stx = a[c + 8]
    ln = a[np.minimum(c + 9, n - 1)].astype(np.int64)
    flags = a[np.minimum(c + 10, n - 1)].astype(np.int64)
    k = np.where(stx == STX_V1, 8 + ln, 12 + ln + 13 * (flags & 1))
    ts = _gather(a, c, 8).view(">u8").reshape(-1).astype(np.int64)
    nxt = c + 8 + k
    at = np.minimum(np.searchsorted(c, nxt), max(c.size - 1, 0))
    linked = (c + 10 < n) & (c[at] == nxt) if c.size else np.zeros(0, bool)
    t_ok = (ts >= T_MIN_US) & (ts <= T_MAX_US)
    return c, ts, ts.tolist(), np.where(linked, at, -1).tolist(), t_ok.tolist()


def walk_tlog(data: bytes) -> Walk:
    """Every whole record of a tlog (module docstring, "Damage"). After a record taken, the records
    each followed by the next where its frame length says, with a time stamp within a day of the
    one before (the usual case), are taken in a quick loop over precomputed links (_links); the
    walk checks one record at a time only where that fails."""
    n = len(data)
    starts = array("q")  # 8 bytes a record, not a Python int's 36
    times = array("q")
    pieces: list[tuple[np.ndarray, np.ndarray]] = []
    skipped: Counter[str] = Counter()
    pos = 0
    last = None
    runs, ts_arr, runs_ts, link, t_ok = _links(data)

    def plausible(at: int) -> bool:
        if at + 9 > n:
            return False
        t = _ts(data, at)
        if not T_MIN_US <= t <= T_MAX_US:
            return False
        if last is not None and abs(t - last) > RESYNC_WINDOW_US:
            return False
        k = _frame_length(data, at + 8)
        if k < 0:
            return False
        end = at + 8 + k
        return end >= n - 8 or (end + 9 <= n and data[end + 8] in (STX_V1, STX_V2))

    while pos < n:
        if pos + 9 > n:
            skipped["truncated file"] += 1
            break
        k = _frame_length(data, pos + 8)
        t = _ts(data, pos)
        ok = k >= 0 and T_MIN_US <= t <= T_MAX_US
        if ok and last is not None and abs(t - last) > RESYNC_WINDOW_US:
            # a jump of more than a day: another recording session appended (the next record
            # agrees with the new time, or the frame's CRC matches), else damage
            end = pos + 8 + k
            nxt = _ts(data, end) if end + 9 <= n else None
            ok = (nxt is not None and abs(nxt - t) <= RESYNC_WINDOW_US and _frame_length(data, end + 8) >= 0) \
                or (end <= n and _crc_ok(data, pos + 8))
        if ok and pos + 8 + k > n:
            skipped["truncated file"] += 1
            break
        if ok:
            end = pos + 8 + k
            if end + 9 <= n and data[end + 8] not in (STX_V1, STX_V2) and not _crc_ok(data, pos + 8):
                ok = False  # the next record is no record: this one's length is not what it says
        if not ok:
            skipped["corrupt record"] += 1
            q = pos + 1
            while q + 9 <= n:
                f1, f2 = data.find(b"\xfe", q + 8), data.find(b"\xfd", q + 8)
                cand = min(x for x in (f1, f2, n) if x >= 0) - 8
                if cand + 9 > n:
                    q = n
                    break
                if plausible(cand):
                    q = cand
                    break
                q = cand + 1
            skipped["bytes skipped"] += min(q, n) - pos
            pos = q
            continue
        starts.append(pos + 8)
        times.append(t)
        last = t
        pos += 8 + k
        i = int(np.searchsorted(runs, pos - 8 - k))
        if i < runs.size and runs[i] == pos - 8 - k and link[i] >= 0:
            path: list[int] = []
            j, prev = link[i], t
            while j >= 0 and t_ok[j] and abs(runs_ts[j] - prev) <= RESYNC_WINDOW_US:
                path.append(j)
                prev = runs_ts[j]
                j = link[j]
            if j < 0 and path:  # the chain's last record: looked at alone (the end of the file, a cut)
                j = path.pop()
            if path:
                idx = np.asarray(path, np.int64)
                pieces.append((np.frombuffer(starts, np.int64).copy(), np.frombuffer(times, np.int64).copy()))
                starts, times = array("q"), array("q")
                pieces.append((runs[idx] + 8, ts_arr[idx]))
                last = runs_ts[path[-1]]
                pos = int(runs[j])
    pieces.append((np.frombuffer(starts, np.int64), np.frombuffer(times, np.int64)))
    return Walk(np.concatenate([p[0] for p in pieces]), np.concatenate([p[1] for p in pieces]), skipped, n)


def _gather(arr: np.ndarray, at: np.ndarray, size: int) -> np.ndarray:
    """(n, size) uint8: the `size` bytes at each offset of `at` (opaque items at every byte, copied
    whole: no (n, size) index array)."""
    if size == 0 or at.size == 0:
        return np.zeros((at.size, size), np.uint8)
    view = np.ndarray((arr.size - size + 1,), dtype=np.dtype(f"V{size}"), buffer=arr, offset=0, strides=(1,))
    return view[at].view(np.uint8).reshape(at.size, size)


@dataclass
class Frames:
    """The decoded frames of one message id, CRC checked: records (padded payloads), header fields."""

    rec: np.ndarray
    sysid: np.ndarray
    compid: np.ndarray
    t_log_us: np.ndarray


def decode(data: bytes, walk: Walk, counts: Counter) -> tuple[dict[int, Frames], Counter]:
    """The frames of the MESSAGES ids, their CRCs checked ("bad CRC" counted, dropped), payloads
    zero-padded to their full length (v2 truncation; a v1 frame carries no extensions)."""
    arr = np.frombuffer(data, np.uint8)
    s = walk.starts
    bad: Counter[str] = Counter()
    out: dict[int, Frames] = {}
    if s.size == 0:
        return out, bad
    v2 = arr[s] == STX_V2
    ln = arr[s + 1].astype(np.int64)
    hdr = np.where(v2, 10, 6)
    msgid = np.where(v2, arr[np.minimum(s + 7, arr.size - 1)].astype(np.int64)
                     | (arr[np.minimum(s + 8, arr.size - 1)].astype(np.int64) << 8)
                     | (arr[np.minimum(s + 9, arr.size - 1)].astype(np.int64) << 16),
                     arr[np.minimum(s + 5, arr.size - 1)].astype(np.int64))
    ids, per = np.unique(msgid, return_counts=True)
    for i, k in zip(ids.tolist(), per.tolist()):
        counts[MESSAGES[i].name if i in MESSAGES else f"msgid {i}"] += k
    for mid, m in MESSAGES.items():
        sel = np.flatnonzero(msgid == mid)
        if sel.size == 0:
            continue
        full = m.dtype.itemsize
        rec = np.zeros(sel.size, m.dtype)
        raw = rec.view(np.uint8).reshape(sel.size, full)
        keep = np.zeros(sel.size, bool)
        sys_, comp = np.zeros(sel.size, np.int64), np.zeros(sel.size, np.int64)
        for ver in (False, True):
            for length in np.unique(ln[sel][v2[sel] == ver]).tolist():
                g = np.flatnonzero((v2[sel] == ver) & (ln[sel] == length))
                st = s[sel[g]]
                h = 10 if ver else 6
                if (not ver and length < m.base_len) or length > full:
                    # a v1 frame carries at least the base fields; no payload is longer than all its fields
                    bad["wrong payload length"] += g.size
                    continue
                body = _gather(arr, st + 1, h - 1 + length)  # after the start byte, to the payload's end
                crc = crc_x25(np.concatenate([body, np.full((g.size, 1), m.crc_extra, np.uint8)], axis=1))
                got = arr[st + h + length].astype(np.uint32) | (arr[st + h + length + 1].astype(np.uint32) << 8)
                good = crc == got
                bad["bad CRC"] += int(np.count_nonzero(~good))
                gg = g[good]
                if gg.size:
                    raw[gg, :length] = body[good][:, h - 1:]
                    keep[gg] = True
                    sys_[gg] = arr[st[good] + (5 if ver else 3)]
                    comp[gg] = arr[st[good] + (6 if ver else 4)]
        if keep.any():
            out[mid] = Frames(rec[keep], sys_[keep], comp[keep], walk.times_us[sel[keep]])
    return out, Counter({k: v for k, v in bad.items() if v})


def _xyz(rec: np.ndarray, kind: str) -> np.ndarray:
    return np.column_stack([rec[f"{a}{kind}"].astype(np.float64) for a in "xyz"])


def _time_us(f: Frames) -> np.ndarray:
    if "time_usec" in f.rec.dtype.names:
        return f.rec["time_usec"].astype(np.int64)
    return f.rec["time_boot_ms"].astype(np.int64) * 1000


def _sub(f: Frames, keep: np.ndarray) -> Frames:
    return Frames(f.rec[keep], f.sysid[keep], f.compid[keep], f.t_log_us[keep])


@dataclass
class Source:
    """One IMU source: its frames, name, and the scale to SI of gyro, accel and mag."""

    frames: Frames
    name: str
    scale: tuple[float, float, float]  # rad/s, m/s², µT per unit of the message


def _imu_source(msgs: dict[int, Frames], instance: int, raw_scale: Any, label: str) -> Source | None:
    hr = msgs.get(NAMES["HIGHRES_IMU"])
    if hr is not None:
        keep = hr.rec["id"].astype(np.int64) == instance
        if keep.any():
            return Source(_sub(hr, keep), f"HIGHRES_IMU[{instance}]", (1.0, 1.0, GAUSS_TO_UT))
    if instance < len(SCALED_BY_INSTANCE):
        name = SCALED_BY_INSTANCE[instance]
        sc = msgs.get(NAMES[name])
        if sc is not None:
            return Source(sc, name, (1e-3, G * 1e-3, 0.1))
    raw = msgs.get(NAMES["RAW_IMU"])
    if raw is not None:
        keep = raw.rec["id"].astype(np.int64) == instance
        if keep.any():
            if raw_scale is None:
                raise LogFormatError(
                    f"{label}: the IMU of instance {instance} is RAW_IMU, raw sensor counts whose scale the log does "
                    "not give: pass --raw-scale GYRO,ACCEL,MAG (rad/s, m/s² and µT per count)")
            return Source(_sub(raw, keep), f"RAW_IMU[{instance}]", tuple(float(v) for v in raw_scale))
    return None


def parse_raw_scale(spec: Any) -> tuple[float, float, float] | None:
    """(gyro, accel, mag) per count from "G,A,M" or a 3-sequence; LogFormatError otherwise."""
    if spec is None:
        return None
    parts = spec.split(",") if isinstance(spec, str) else list(spec)
    try:
        vals = tuple(float(v) for v in parts)
    except (TypeError, ValueError):
        vals = ()
    if len(vals) != 3 or not all(np.isfinite(v) and v > 0 for v in vals):
        raise LogFormatError(f"raw scale {spec!r}: give three positive numbers GYRO,ACCEL,MAG "
                             "(rad/s, m/s² and µT per count)")
    return vals  # type: ignore[return-value]


def _instances(msgs: dict[int, Frames]) -> list[int]:
    found: set[int] = set()
    for name in ("HIGHRES_IMU", "RAW_IMU"):
        f = msgs.get(NAMES[name])
        if f is not None:
            found |= set(np.unique(f.rec["id"]).tolist())
    found |= {k for k, name in enumerate(SCALED_BY_INSTANCE) if NAMES[name] in msgs}
    return sorted(found)


def _system(msgs: dict[int, Frames], counts: Counter) -> int | None:
    """The system whose IMU messages are read: the lowest id among those that sent any."""
    imu_ids = [NAMES[n] for n in ("HIGHRES_IMU", "RAW_IMU") + SCALED_BY_INSTANCE]
    systems = sorted({int(v) for i in imu_ids if i in msgs for v in np.unique(msgs[i].sysid)})
    if not systems:
        return None
    chosen = systems[0]
    for mid, f in list(msgs.items()):
        other = f.sysid != chosen
        if other.any():
            counts[f"{MESSAGES[mid].name} messages of other systems (not read)"] += int(np.count_nonzero(other))
            msgs[mid] = _sub(f, ~other)
            if msgs[mid].rec.size == 0:
                del msgs[mid]
    return chosen


def _reference(msgs: dict[int, Frames]) -> tuple[Stream, Frames] | None:
    aq = msgs.get(NAMES["ATTITUDE_QUATERNION"])
    if aq is not None:
        q = np.column_stack([aq.rec[k].astype(np.float64) for k in ("q1", "q2", "q3", "q4")])
        norm = np.linalg.norm(q, axis=1)
        ok = np.isfinite(norm) & (norm > 0.5) & (norm < 1.5)
        if ok.any():
            return Stream(_time_us(aq)[ok], q[ok], "ATTITUDE_QUATERNION (q1..q4)"), _sub(aq, ok)
    at = msgs.get(NAMES["ATTITUDE"])
    if at is not None:
        from ..geometry.euler import euler_to_quat

        e = np.column_stack([at.rec[k].astype(np.float64) for k in ("roll", "pitch", "yaw")])
        ok = np.all(np.isfinite(e), axis=1)
        if ok.any():
            return Stream(_time_us(at)[ok], euler_to_quat(e[ok]), "ATTITUDE (roll, pitch, yaw)"), _sub(at, ok)
    return None


def _read_bytes(source: Any, label: str) -> bytes:
    if isinstance(source, (str, os.PathLike)):
        try:
            with open(source, "rb") as fh:
                return fh.read()
        except FileNotFoundError:
            raise LogFormatError(f"{label}: no such file") from None
    return bytes(source)


def read_tlog_log(source: Any, label: str, *, imu_instance: int | None = None, mag_instance: int | None = None,
                  raw_scale: Any = None) -> Any:
    """Read a MAVLink tlog (a path or its bytes) into an ImuLog (module docstring)."""
    data = _read_bytes(source, label)
    scale = parse_raw_scale(raw_scale)
    walk = walk_tlog(data)
    if walk.starts.size == 0:
        raise LogFormatError(f"{label}: not a MAVLink tlog (no record of a time stamp and a MAVLink frame)")
    counts: Counter[str] = Counter()
    msg_counts: Counter[str] = Counter()
    msgs, bad = decode(data, walk, msg_counts)
    skipped = walk.skipped + bad
    system = _system(msgs, counts)
    n_imu = 0 if imu_instance is None else int(imu_instance)
    src = _imu_source(msgs, n_imu, scale, label)
    if src is None:
        seen = ", ".join(f"{k}: {v}" for k, v in sorted(msg_counts.items()) if k in NAMES) or "none of those read"
        inst = ", ".join(map(str, _instances(msgs))) or "none"
        raise LogFormatError(f"{label}: no IMU instance {n_imu} (HIGHRES_IMU, SCALED_IMU/2/3 or RAW_IMU; IMU instances: "
                             f"{inst}; messages: {seen}; {walk.starts.size} frames)")
    f = src.frames
    g_s, a_s, m_s = src.scale
    t_imu = _time_us(f)
    vals = np.column_stack([_xyz(f.rec, "gyro") * g_s, _xyz(f.rec, "acc") * a_s])
    imu_rows = np.ones(f.rec.size, bool)
    upd = f.rec["fields_updated"].astype(np.int64) if "fields_updated" in f.rec.dtype.names else None
    if upd is not None and upd.any():
        imu_rows = (upd & 0x3F) == 0x3F
    imu = Stream(t_imu[imu_rows], vals[imu_rows], src.name)
    mag = None
    n_mag = n_imu if mag_instance is None else int(mag_instance)
    msrc = src if n_mag == n_imu else _imu_source(msgs, n_mag, scale, label)
    if msrc is not None:
        mf = msrc.frames
        m = _xyz(mf.rec, "mag") * msrc.scale[2]
        rows = np.any(m != 0, axis=1) & np.all(np.isfinite(m), axis=1)
        mu = mf.rec["fields_updated"].astype(np.int64) if "fields_updated" in mf.rec.dtype.names else None
        if mu is not None and mu.any():
            rows &= (mu & 0x1C0) == 0x1C0
        if rows.any():
            mag = Stream(_time_us(mf)[rows], m[rows], msrc.name)
    if mag is None and mag_instance is not None:
        raise LogFormatError(f"{label}: no magnetometer instance {n_mag} (IMU instances with a field: "
                             f"{', '.join(map(str, _instances(msgs))) or 'none'})")
    ref = None
    got = _reference(msgs)
    warnings: list[str] = []
    if got is not None:
        ref, rf = got
        # the clock of each stream against the records' (receive) time: the same clock unless they differ by far
        off_imu = float(np.median(f.t_log_us - t_imu))
        off_ref = float(np.median(rf.t_log_us - ref.t_us))
        if abs(off_ref - off_imu) > 10e6:
            shift = int(round(off_ref - off_imu))
            ref = Stream(ref.t_us + shift, ref.values, ref.source)
            warnings.append(f"{ref.source} is stamped on another clock than {src.name}: moved onto it by "
                            f"{shift * 1e-6:.3f} s (the median difference of the records' receive times)")
    imu, mag, ref, rows_n = ordered_streams(imu, mag, ref, skipped, label)
    streams = [s for s in (imu, mag, ref) if s is not None and len(s)]
    t0 = min(int(s.t_us[0]) for s in streams)
    # UTC of t = 0: the IMU's clock against the records' time stamps (their median difference)
    d = np.sort(f.t_log_us - t_imu)
    t0_utc_ns = (t0 + int(d[(d.size - 1) // 2])) * 1000  # integers: exact to the ns
    extra: dict[str, Any] = {
        "system_id": system,
        "messages": dict(sorted(msg_counts.items())),
        "raw_scale": list(scale) if scale is not None and src.name.startswith("RAW_IMU") else None,
        "warnings": warnings,
    }
    fl = FlightLog("tlog", str(label), imu, mag, ref, None, t0_utc_ns, extra)
    return assemble(fl, rows=rows_n, skipped=skipped, counts=counts)


def tlog_info(path: str) -> dict[str, Any]:
    """What `attlog info` tells of a tlog: frames, message counts by name (or id), the systems
    and components that sent them, the IMU instances, the damage met."""
    data = _read_bytes(path, str(path))
    walk = walk_tlog(data)
    msg_counts: Counter[str] = Counter()
    msgs, bad = decode(data, walk, msg_counts)
    arr = np.frombuffer(data, np.uint8)
    s = walk.starts
    v2 = arr[s] == STX_V2 if s.size else np.zeros(0, bool)
    sysid = np.where(v2, arr[np.minimum(s + 5, max(arr.size - 1, 0))], arr[np.minimum(s + 3, max(arr.size - 1, 0))]) \
        if s.size else np.zeros(0, np.uint8)
    span = float(walk.times_us[-1] - walk.times_us[0]) * 1e-6 if walk.times_us.size > 1 else 0.0
    return {
        "path": str(path),
        "format": "tlog",
        "size_bytes": walk.size,
        "frames": int(s.size),
        "mavlink_v2_frames": int(np.count_nonzero(v2)),
        "duration_s": span,
        "systems": sorted(int(v) for v in np.unique(sysid)),
        "messages": dict(sorted(msg_counts.items(), key=lambda kv: -kv[1])),
        "imu_instances": ", ".join(map(str, _instances(msgs))) or "none",
        "damage": {k: int(v) for k, v in (walk.skipped + bad).items() if v},
    }
