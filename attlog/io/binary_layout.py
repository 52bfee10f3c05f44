"""Custom binary dumps: fixed frames described by a ``[binary]`` layout (docs/layouts.md).

:func:`read_binary_layout` finds frames anywhere in a byte stream, resynchronises after
garbage, verifies each frame's checksum and decodes the accepted frames with one numpy
structured dtype per frame kind; :func:`write_binary_layout` writes a log in a layout (for
tests and examples).

How frames are found (all vectorised except the CRC calls and the rare overlap cases):
1. every occurrence of every sync pattern is a *candidate*; a frame kind matches a
   candidate when its ``type`` field (if any) holds the kind's value;
2. a candidate is *good* when it fits in the stream, its ``length`` field (if any) holds
   the declared value and its checksum verifies;
3. good candidates are accepted in stream order, skipping any that starts inside an
   already accepted frame (a sync pattern inside a payload);
4. the other candidates that do not start inside an accepted frame are counted, once per
   frame (not again for a sync pattern inside them): "truncated frame" when the frame runs
   past the end of the stream or into the next accepted frame (bytes were lost), else
   "bad length" or "checksum failures";
5. "bytes skipped" = stream length − bytes of accepted frames.
"""
from __future__ import annotations

import binascii
import gzip
import os
import sys
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from attlog.errors import ConfigError
from attlog.atomic import atomic_output, check_not_input
from attlog.io.layout import (
    ACCEL,
    GYRO,
    MAG,
    BinaryFrame,
    BinaryLayout,
    build_log,
    read_source_bytes,
    resolve_layout,
)
from attlog.io.text_dump import _streams_for_write
from attlog.types import ImuLog, RawImuLog

__all__ = ["REASONS", "read_binary_layout", "write_binary_layout", "looks_like_binary_layout", "frame_checksums"]

#: Reasons counted in ReadReport.skipped ("bytes skipped" counts bytes; the others frames).
REASONS = (
    "checksum failures",
    "bad length",
    "truncated frame",
    "bytes skipped",
    "time not increasing",
    "duplicate time",
    "truncated file",
)

_CHUNK = 1 << 16


def _find(buf: np.ndarray, sync: bytes) -> np.ndarray:
    """Start offsets of every occurrence of ``sync`` in ``buf`` (overlapping ones too)."""
    k = len(sync)
    if buf.size < k:
        return np.zeros(0, np.int64)
    pos = np.flatnonzero(buf[: buf.size - k + 1] == sync[0])
    for j in range(1, k):
        pos = pos[buf[pos + j] == sync[j]]
    return pos.astype(np.int64)


def _rows(buf: np.ndarray, pos: np.ndarray, size: int) -> np.ndarray:
    """(m, size) uint8 copy of the frames starting at ``pos`` (each must fit in ``buf``)."""
    out = np.empty((pos.size, size), np.uint8)
    ar = np.arange(size)
    for a in range(0, pos.size, _CHUNK):
        p = pos[a : a + _CHUNK]
        out[a : a + p.size] = buf[p[:, None] + ar]
    return out


def _const_ok(buf: np.ndarray, pos: np.ndarray, off: int, field: Any) -> tuple[np.ndarray, np.ndarray]:
    """(available, equal): whether the field's bytes lie in ``buf``, and hold ``field.value``."""
    want = np.array([field.value], dtype=field.dtype).view(np.uint8)
    avail = pos + off + want.size <= buf.size
    eq = avail.copy()
    idx = np.flatnonzero(avail)
    for j, b in enumerate(want):
        eq[idx] &= buf[pos[idx] + off + j] == b
    return avail, eq


def frame_checksums(rows: np.ndarray, frame: BinaryFrame) -> np.ndarray:
    """Checksum of each frame row (m, size) over [checksum_start, checksum_end), as int64.

    xor8 / sum8 are numpy reductions; crc16-ccitt is ``binascii.crc_hqx(data, crc_init)``
    (CRC-16/CCITT-FALSE with the default init 0xFFFF, XMODEM with 0) and crc32 is
    ``zlib.crc32(data, crc_init)`` (the zlib/PNG/Ethernet CRC-32), called once per frame."""
    seg = rows[:, frame.checksum_start : frame.checksum_end]
    kind = frame.checksum
    if kind == "xor8":
        return np.bitwise_xor.reduce(seg, axis=1).astype(np.int64)
    if kind == "sum8":
        return (seg.sum(axis=1, dtype=np.int64) & 0xFF).astype(np.int64)
    n = seg.shape[1]
    mv = memoryview(np.ascontiguousarray(seg).tobytes())
    init = frame.crc_init
    if kind == "crc16-ccitt":
        return np.fromiter((binascii.crc_hqx(mv[i : i + n], init) for i in range(0, len(mv), n)), np.int64, seg.shape[0])
    if kind == "crc32":
        return np.fromiter((zlib.crc32(mv[i : i + n], init) for i in range(0, len(mv), n)), np.int64, seg.shape[0])
    raise ConfigError(f"unknown checksum kind {kind!r}")


def _stored_checksum(rows: np.ndarray, frame: BinaryFrame) -> np.ndarray:
    field, off = frame.field("checksum")  # type: ignore[misc]
    return np.ascontiguousarray(rows[:, off : off + field.size]).view(field.dtype)[:, 0].astype(np.int64)


def _candidates(buf: np.ndarray, layout: BinaryLayout) -> dict[str, np.ndarray]:
    """pos, end, kind index, status (0 good, 1 checksum, 2 length, 3 truncated) of all candidates."""
    n = buf.size
    out: dict[str, list[np.ndarray]] = {"pos": [], "end": [], "kind": [], "status": []}
    syncs: dict[bytes, np.ndarray] = {}
    for k, fr in enumerate(layout.frames):
        if fr.sync not in syncs:
            syncs[fr.sync] = _find(buf, fr.sync)
        pos = syncs[fr.sync]
        tf = fr.field("type")
        if tf is not None:
            _, eq = _const_ok(buf, pos, tf[1], tf[0])
            pos = pos[eq]
        fits = pos + fr.size <= n
        trunc = pos[~fits]
        pos = pos[fits]
        status = np.zeros(pos.size, np.int8)
        if pos.size:
            rows = _rows(buf, pos, fr.size)
            if fr.checksum != "none":
                status[frame_checksums(rows, fr) != _stored_checksum(rows, fr)] = 1
            lf = fr.field("length")
            if lf is not None:
                _, eq = _const_ok(buf, pos, lf[1], lf[0])
                status[~eq] = 2
        for key, arr in (("pos", pos), ("end", pos + fr.size), ("kind", np.full(pos.size, k)), ("status", status)):
            out[key].append(arr)
        for key, arr in (("pos", trunc), ("end", np.full(trunc.size, n)), ("kind", np.full(trunc.size, k)), ("status", np.full(trunc.size, 3, np.int8))):
            out[key].append(arr)
    # a sync whose type byte is cut off by the end of the stream: a truncated frame of unknown kind
    for sync, pos in syncs.items():
        typed = [fr.field("type") for fr in layout.frames if fr.sync == sync]
        if all(t is not None for t in typed):
            avail = np.logical_or.reduce([pos + t[1] + t[0].size <= n for t in typed])  # type: ignore[index]
            cut = pos[~avail]
            for key, arr in (("pos", cut), ("end", np.full(cut.size, n)), ("kind", np.full(cut.size, -1)), ("status", np.full(cut.size, 3, np.int8))):
                out[key].append(arr)
    res = {k: np.concatenate(v) if v else np.zeros(0, np.int64) for k, v in out.items()}
    order = np.lexsort((res["kind"], res["pos"]))
    return {k: v[order] for k, v in res.items()}


def _accept(pos: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Indices of non-overlapping intervals taken greedily in order of position."""
    if pos.size < 2 or np.all(pos[1:] >= end[:-1]):
        return np.arange(pos.size)
    keep, limit = [], -1
    for i, (p, e) in enumerate(zip(pos.tolist(), end.tolist())):
        if p >= limit:
            keep.append(i)
            limit = e
    return np.asarray(keep, np.int64)


def _accepted(buf: np.ndarray, lay: BinaryLayout) -> tuple[dict[str, np.ndarray], np.ndarray]:
    c = _candidates(buf, lay)
    good = np.flatnonzero(c["status"] == 0)
    return c, good[_accept(c["pos"][good], c["end"][good])]


def looks_like_binary_layout(head: bytes, layout: Any) -> bool:
    """True if ``head`` (the first bytes of a file, gzip looked through) holds at least 2
    good frames of ``layout`` and they make up at least half of its bytes. There is no
    default binary layout: this answers "is it this board's dump?" for a given layout."""
    lay, _ = resolve_layout(layout, "binary")
    if head[:2] == b"\x1f\x8b":
        try:
            head = zlib.decompressobj(16 + zlib.MAX_WBITS).decompress(head, 1 << 16)
        except zlib.error:
            return False
    buf = np.frombuffer(head, np.uint8)
    if buf.size == 0:
        return False
    c, acc = _accepted(buf, lay)
    covered = int((c["end"][acc] - c["pos"][acc]).sum())
    return acc.size >= 2 and 2 * covered >= buf.size - max(f.size for f in lay.frames)


def read_binary_layout(source: Any, layout: Any) -> ImuLog | RawImuLog:
    """Read a binary dump of fixed frames described by ``layout`` (a Layout with a
    ``[binary]`` table, a BinaryLayout, a TOML path or a parsed dict).

    ``source``: a path (gzip by content), ``"-"`` for stdin, or bytes. Returns an ImuLog
    (``values = "si"``) or a RawImuLog (``"counts"``). Decoded value = raw × scale + offset,
    then the unit factor; times in s relative to the first kept sample, a wrapping counter
    unwrapped. Report: ``rows`` = frames accepted + frames counted as damaged; ``skipped``
    by :data:`REASONS`; ``counts`` "frames <name>" per kind, "imu samples", "mag samples",
    "clock wraps", "non-finite values". Raises LogFormatError when fewer than two IMU
    samples are found (e.g. a file that is not in this layout)."""
    lay, lname = resolve_layout(layout, "binary")
    data, label, was_gzip, truncated = read_source_bytes(source)
    buf = np.frombuffer(data, np.uint8)
    c, acc = _accepted(buf, lay)
    a_pos, a_end = c["pos"][acc], c["end"][acc]
    # damaged frames: candidates not starting inside an accepted frame, counted once each
    bad = np.flatnonzero(c["status"] != 0)
    j = np.searchsorted(a_pos, c["pos"][bad], side="right") - 1
    inside = (j >= 0) & (c["pos"][bad] < a_end[np.maximum(j, 0)])
    bad = bad[~inside]
    nxt = np.searchsorted(a_pos, c["pos"][bad], side="right")
    if a_pos.size:
        next_start = np.where(nxt < a_pos.size, a_pos[np.minimum(nxt, a_pos.size - 1)], buf.size)
    else:
        next_start = np.full(bad.size, buf.size)
    into_next = c["end"][bad] > next_start
    b_end = np.minimum(c["end"][bad], next_start)
    status = np.where(into_next, 3, c["status"][bad])
    taken = _accept(c["pos"][bad], b_end)
    status = status[taken]
    skipped = {
        "checksum failures": int(np.count_nonzero(status == 1)),
        "bad length": int(np.count_nonzero(status == 2)),
        "truncated frame": int(np.count_nonzero(status == 3)),
        "bytes skipped": int(buf.size - int((a_end - a_pos).sum())),
        "truncated file": int(truncated),
    }
    counts: dict[str, int] = {}
    decoded: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for k, fr in enumerate(lay.frames):
        pos = a_pos[c["kind"][acc] == k]
        counts[f"frames {fr.name}"] = int(pos.size)
        decoded[fr.name] = (pos, _rows(buf, pos, fr.size).view(fr.dtype)[:, 0])

    def values(fr: BinaryFrame, names: tuple[str, ...]) -> np.ndarray:
        rec = decoded[fr.name][1]
        cols = []
        for name in names:
            f, _ = fr.field(name)  # type: ignore[misc]
            v = rec[name].astype(np.float64)
            cols.append(v * f.scale + f.offset if (f.scale != 1.0 or f.offset != 0.0) else v)
        return np.column_stack(cols) if len(cols) > 1 else cols[0]

    imu_fr = lay.frame_for("imu")
    if imu_fr is None:  # BinaryLayout.from_dict refuses such layouts; a hand-made one may not
        raise ConfigError("the binary layout has no frame with t, gx, gy, gz, ax, ay, az")
    imu = (decoded[imu_fr.name][0], values(imu_fr, ("t",)), values(imu_fr, GYRO), values(imu_fr, ACCEL))
    mag_fr = lay.frame_for("mag")
    mag = None
    if mag_fr is not None:
        mag = (decoded[mag_fr.name][0], values(mag_fr, ("t",)), values(mag_fr, MAG))
    return build_log(
        label=label,
        fmt="binary-layout.gz" if was_gzip else "binary-layout",
        units=lay.units,
        imu=imu,
        mag=mag,
        rows=int(acc.size + taken.size),
        skipped=skipped,
        counts=counts,
        extra={"layout": lname, "truncated": truncated},
        wrap_period=float(2**lay.units.time_wrap_bits) * abs(imu_fr.field("t")[0].scale),  # type: ignore[index]
        record_name="frames",
    )


# --------------------------------------------------------------------------------------------
# Writer
# --------------------------------------------------------------------------------------------


def _encode(fr: BinaryFrame, t: np.ndarray, cols: dict[str, np.ndarray], wrap_bits: int, stats: dict[str, int]) -> np.ndarray:
    """(m, size) uint8 rows of frames holding ``t`` (raw time unit) and ``cols`` (file units)."""
    m = t.size
    rec = np.zeros(m, fr.dtype)
    rec["sync"] = np.void(fr.sync)
    for f in fr.fields:
        if f.name in ("_", "checksum"):
            continue
        if f.name in ("type", "length"):
            rec[f.name] = f.value
            continue
        v = (t if f.name == "t" else cols[f.name]).astype(np.float64)
        raw = (v - f.offset) / f.scale
        if f.is_int:
            raw = np.rint(raw)
            if f.name == "t" and wrap_bits:
                raw = np.mod(raw, float(2**wrap_bits))
            info = np.iinfo(f.dtype)
            clipped = (raw < info.min) | (raw > info.max) | ~np.isfinite(raw)
            if clipped.any():
                stats["clipped values"] = stats.get("clipped values", 0) + int(clipped.sum())
                raw = np.clip(np.nan_to_num(raw), info.min, info.max)
        rec[f.name] = raw
    rows = rec.view(np.uint8).reshape(m, fr.size).copy()
    if fr.checksum != "none":
        field, off = fr.field("checksum")  # type: ignore[misc]
        ck = frame_checksums(rows, fr).astype(field.dtype)
        rows[:, off : off + field.size] = ck.view(np.uint8).reshape(m, field.size)
    return rows


def write_binary_layout(path: str | os.PathLike[str], log: ImuLog | RawImuLog, layout: Any) -> dict[str, int]:
    """Write ``log`` as frames of ``layout`` (atomically; ``.gz`` → gzip, ``"-"`` → stdout).

    An ImuLog needs ``values = "si"``, a RawImuLog ``"counts"``. Raw field value =
    (value in the file's unit − offset) / scale, rounded for integer types (out-of-range
    values are clipped and counted); a wrapping time counter is written modulo 2^bits.
    Frames are written in time order (IMU before MAG at equal times). A frame that carries
    both IMU and mag needs the log's mag samples at exactly the IMU times. Frames without
    sensor fields are not written. Returns {"frames <name>": n, "clipped values": k}."""
    lay, _ = resolve_layout(layout, "binary")

    if str(path) != "-":
        check_not_input(path, ())
    imu_t, gyro, accel, mag_t, mag = _streams_for_write(log, lay)
    scale_t = lay.units.time_scale
    vals = {**{n: gyro[:, i] for i, n in enumerate(GYRO)}, **{n: accel[:, i] for i, n in enumerate(ACCEL)}}
    mvals = {n: mag[:, i] for i, n in enumerate(MAG)}
    stats: dict[str, int] = {}
    parts: list[tuple[np.ndarray, np.ndarray, int]] = []  # (times, rows, kind)
    for k, fr in enumerate(lay.frames):
        if "imu" in fr.streams:
            t, cols = imu_t, dict(vals)
            if "mag" in fr.streams:
                if mag_t.shape != imu_t.shape or not np.array_equal(mag_t, imu_t):
                    raise ConfigError(f"frame {fr.name!r} carries IMU and mag: the log's mag samples must be at the IMU times")
                cols.update(mvals)
        elif "mag" in fr.streams:
            t, cols = mag_t, mvals
        else:
            continue
        stats[f"frames {fr.name}"] = int(t.size)
        if t.size:
            parts.append((t, _encode(fr, t / scale_t, cols, lay.units.time_wrap_bits, stats), k))
    keys = np.concatenate([p[0] for p in parts])
    kind = np.concatenate([np.full(p[0].size, i) for i, p in enumerate(parts)])
    order = np.lexsort((kind, keys))
    sizes = np.array([p[1].shape[1] for p in parts])[kind[order]]
    starts = np.concatenate(([0], np.cumsum(sizes)[:-1]))
    out = np.empty(int(sizes.sum()), np.uint8)
    for i, (_, rows, _) in enumerate(parts):
        where = starts[kind[order] == i]
        idx_in_part = order[kind[order] == i] - int(np.flatnonzero(kind == i)[0])
        ar = np.arange(rows.shape[1])
        for a in range(0, where.size, _CHUNK):
            w = where[a : a + _CHUNK]
            out[w[:, None] + ar] = rows[idx_in_part[a : a + _CHUNK]]
    data = out.tobytes()
    if str(path) == "-":
        buf = getattr(sys.stdout, "buffer", None)
        if buf is None:
            raise ConfigError("binary output to '-' needs a binary stdout")
        sys.stdout.flush()
        buf.write(data)
        buf.flush()
        return stats
    target = Path(path)
    if target.name.endswith(".gz"):
        data = gzip.compress(data, compresslevel=6, mtime=0)
    with atomic_output(target) as tmp:
        tmp.write_bytes(data)
    return stats
