"""Where `attlog run` gets a log from: its chunks in order (types.LogChunk), and before the first
one the whole log's statistics (estimation.logstats.LogStats), its metadata and read report.

* MemorySource: a log read whole (every format), cut into chunks of its arrays.
* SerialFileSource: an attlog serial dump larger than IN_MEMORY_BYTES, never held whole. A
  first pass decodes the file for the statistics and the read report (the bytes are read again,
  ~300 MB/s, much faster than the filter); each chunks() call then decodes it again from the
  start. Memory: one 8 MiB block of bytes, the samples it decoded and up to two chunks of
  samples being cut into chunks.

open_source picks one; a dump whose statistics cannot be had exactly in bounded memory
(bursty host time stamps, which are re-timed over the whole stream; see logstats.NotStreamable)
is read whole instead. Standard input is spooled to a temporary file first when it is a serial
dump, so that it can be read twice.
"""
from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..calibration.calfile import apply_calibration, calibrate_samples, check_si_calibration
from ..errors import LogFormatError
from ..estimation.config import EkfConfig
from ..estimation.ekf import MAG_DELAY_SAMPLES, configured_mag_delay, magnetometer_delay, remove_mag_delay
from ..estimation.logstats import LogStats, NotStreamable, StatsAccumulator
from ..atomic import discard_spool, spool_stdin
from ..io.formats.base import HEAD_BYTES
from ..io.board_rotation import board_rotation_matrix, parse_board_rotation, rotate_samples
from ..io.readers import read_log, sniff_format
from ..io.serial_reader import SerialChunks, looks_like_serial, resolve_profile
from ..types import AttitudeTrack, ImuLog, ImuSamples, LogChunk, LogMeta, MagSamples, ReadReport, log_chunks

#: IMU samples per chunk: about 50 MB of working arrays in the pipeline (~800 bytes a sample).
CHUNK_SAMPLES = 1 << 16
#: Serial dumps up to this size are read whole (one read of the file); larger ones are streamed.
IN_MEMORY_BYTES = 64 << 20


@dataclass
class LogSource:
    """A log as chunks: chunks() iterates them from the start (any number of times)."""

    label: str
    meta: LogMeta
    report: ReadReport
    stats: LogStats
    reference: AttitudeTrack | None = None
    log: ImuLog | None = None  # the whole log as read, when it is in memory
    chunk_samples: int = CHUNK_SAMPLES
    cleanup: list[Path] = field(default_factory=list)
    mag_delay: Any = None  # calibration.timing.MagDelay removed from the magnetometer's time stamps

    def chunks(self) -> Iterator[LogChunk]:
        raise NotImplementedError

    def init_chunks(self) -> Iterator[tuple[ImuSamples, MagSamples | None]]:
        """(imu, mag) of the chunks from the start, for initialisation.initialise_chunks."""
        return ((c.imu, c.mag) for c in self.chunks())

    def close(self) -> None:
        for p in self.cleanup:
            discard_spool(p)
        self.cleanup.clear()


class MemorySource(LogSource):
    """A log in memory, in chunks of chunk_samples IMU samples (views of its arrays); the
    magnetometer's time stamps moved back by its delay (estimation.ekf.remove_mag_delay)."""

    def __init__(self, log: ImuLog, *, label: str = "", config: EkfConfig | None = None,
                 chunk_samples: int | None = None) -> None:
        config = config or EkfConfig()
        mag, delay = remove_mag_delay(log.imu, log.mag, config)
        self._mag = mag
        super().__init__(label or log.meta.source, log.meta, log.report, LogStats.of(log.imu, mag, config.max_update_hz),
                         log.reference, log, chunk_samples or CHUNK_SAMPLES)
        self.mag_delay = delay

    def chunks(self) -> Iterator[LogChunk]:
        assert self.log is not None
        return log_chunks(self.log.imu, self._mag, self.chunk_samples)


class SerialFileSource(LogSource):
    """An attlog serial dump (a file) read chunk by chunk, through a device profile and an
    optional calibration, never held whole. Passes over the file: its first MAG_DELAY_SAMPLES
    IMU samples for the magnetometer delay (when config.mag_delay_s leaves it to be estimated),
    the whole file for the statistics and the read report, then chunks() each time."""

    def __init__(self, path: str | os.PathLike[str], *, label: str | None = None, profile: Any = None,
                 calibration: Any = None, config: EkfConfig | None = None, chunk_samples: int | None = None,
                 byte_chunk: int = 8 << 20, board_rotation: Any = None) -> None:
        config = config or EkfConfig()
        self.path = Path(path)
        self.board_rotation = board_rotation_matrix(board_rotation)
        self.byte_chunk = byte_chunk
        self.calibration = calibration
        self.shift = 0.0
        if calibration is not None:
            check_si_calibration(calibration, LogMeta().body_frame)
        label = label or str(path)
        self.model, name, notes = resolve_profile(profile, None)
        # the magnetometer delay, from the first chunk of MAG_DELAY_SAMPLES (as for a log in memory)
        delay = configured_mag_delay(config, True)
        if delay is None:
            pieces = _cut(self._decoded(label).si, MAG_DELAY_SAMPLES)
            first = next(pieces, None)
            pieces.close()
            has_mag = first is not None and (first.mag is not None or first.next_t_imu is not None)
            delay = (magnetometer_delay(first.imu, first.mag_or_empty(), config) if has_mag
                     else configured_mag_delay(config, False))
            del first  # 2^21 samples: not to be held through the passes that follow
        self.shift = delay.delay_s
        # the statistics and the read report
        acc = StatsAccumulator(config.max_update_hz)
        decoded = self._decoded(label)
        for chunk in _cut(decoded.si, chunk_samples or CHUNK_SAMPLES):
            acc.add(chunk)
        stats = acc.finish()
        meta, report = decoded.chunks.meta, decoded.chunks.report
        _, _, notes = resolve_profile(profile, meta.extra.get("header"))
        meta = LogMeta(source=meta.source, format=meta.format, t0_utc_ns=meta.t0_utc_ns, body_frame=meta.body_frame,
                       world_frame=meta.world_frame, extra=dict(meta.extra) | {"profile": name, "profile_notes": notes})
        angles = parse_board_rotation(board_rotation)
        if angles is not None:
            meta.extra["board_rotation_deg"] = list(angles)
        if stats.imu_bursty or stats.mag_bursty:
            raise NotStreamable("bursty time stamps are re-timed over the whole stream")
        if stats.n_usable < 2:
            n = stats.n_imu
            raise LogFormatError(f"{label}: {n - stats.n_usable} of {n} IMU samples have NaN/inf gyro or accelerometer "
                                 "values; at least 2 usable samples are needed")
        if stats.n_mag == 0:
            delay = configured_mag_delay(config, False)
        super().__init__(label, meta, report, stats, None, None, chunk_samples or CHUNK_SAMPLES)
        self.mag_delay = delay

    def _decoded(self, label: str) -> "_Decoded":
        return _Decoded(SerialChunks(self.path, chunk_size=self.byte_chunk, label=label), self.model, self.calibration,
                        self.shift, self.board_rotation)

    def chunks(self) -> Iterator[LogChunk]:
        return _cut(self._decoded(self.label).si, self.chunk_samples)


@dataclass
class _Decoded:
    """The SI samples of a dump's byte blocks, in stream order (the magnetometer's time stamps
    moved back by `shift`, its delay)."""

    chunks: Any  # serial_reader.SerialChunks
    model: Any  # DeviceModel
    calibration: Any
    shift: float = 0.0
    board_rotation: Any = None  # C_bs (attlog.io.board_rotation), before the calibration

    def si(self) -> Iterator[tuple[ImuSamples, MagSamples | None]]:
        for imu_t, gyro, accel, mag_t, mag in self.chunks:
            imu, m = self.model.to_si(imu_t, gyro, accel, mag_t, mag)
            if self.board_rotation is not None:
                imu, m = rotate_samples(imu, m, self.board_rotation)
            if self.calibration is not None:
                imu, m = calibrate_samples(imu, m, self.calibration)
            if m is not None and self.shift != 0.0:
                m = MagSamples(m.t - self.shift, m.m_b)
            yield imu, m


def _cut(pieces: Any, size: int) -> Iterator[LogChunk]:
    """LogChunks of `size` IMU samples from (imu, mag) pieces in stream order, as
    types.log_chunks cuts a log in memory: a chunk takes the magnetometer samples up to its last
    IMU time. A chunk is cut once a magnetometer sample after its end has been decoded and an
    IMU sample after that one (so the look-ahead times are known), or at the end of the stream;
    or, should the magnetometer fall silent, once two chunks more of IMU samples are waiting
    (a magnetometer sample older than that would then be late: a serial link does not lag by
    minutes)."""
    bt, bw, bf = np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3))
    mt, mm = np.zeros(0), np.zeros((0, 3))
    offset = 0

    def emit(final: bool) -> Iterator[LogChunk]:
        nonlocal bt, bw, bf, mt, mm, offset
        while bt.shape[0] >= (1 if final else size + 1):
            k = min(size, bt.shape[0])
            last = final and k == bt.shape[0]
            t_end = bt[k - 1]
            j = mt.shape[0] if last else int(np.searchsorted(mt, t_end, side="right"))
            if not final and not (j < mt.shape[0] and bt[-1] >= mt[j]) and bt.shape[0] < 3 * size:
                return
            next_mag = None
            if j < mt.shape[0] and mt[j] <= bt[-1]:
                next_mag = float(mt[j])
            imu = ImuSamples(bt[:k], bw[:k], bf[:k])
            mag = MagSamples(mt[:j], mm[:j]) if j else None
            yield LogChunk(imu, mag, offset, None if last else float(bt[k]), next_mag)
            offset += k
            bt, bw, bf = bt[k:], bw[k:], bf[k:]
            mt, mm = mt[j:], mm[j:]

    for imu, mag in pieces():
        if len(imu):
            bt, bw, bf = (np.concatenate([a, b]) for a, b in ((bt, imu.t), (bw, imu.omega_b), (bf, imu.f_b)))
        if mag is not None and len(mag):
            mt, mm = np.concatenate([mt, mag.t]), np.concatenate([mm, mag.m_b])
        yield from emit(False)
    yield from emit(True)


def open_source(log_path: str, read_options: dict[str, Any] | None = None, *, calibration: Any = None,
                config: EkfConfig | None = None, chunk_samples: int | None = None,
                in_memory_bytes: int = IN_MEMORY_BYTES, label: str | None = None) -> LogSource:
    """The log at log_path ('-': standard input) as a LogSource: streamed when it is an attlog
    serial dump larger than in_memory_bytes (SerialFileSource), else read whole (read_log,
    then the calibration) and cut into chunks (MemorySource). read_options as for read_log."""

    opts = dict(read_options or {})
    label = label or ("<stdin>" if log_path == "-" else str(log_path))
    fmt = opts.get("fmt")
    path = log_path
    cleanup: list[Path] = []
    # a serial dump is streamed unless options for other readers are given (read_log then says so)
    streamable_opts = all(v is None for k, v in opts.items() if k not in ("fmt", "profile", "time", "board_rotation")) \
        and opts.get("time", "header") == "header"
    if log_path == "-" and streamable_opts and fmt in (None, "attlog-serial"):
        stdin = getattr(sys.stdin, "buffer", None)
        peek = getattr(stdin, "peek", None)  # a look at the first bytes, leaving them in the stream
        if peek is not None:
            head = peek(HEAD_BYTES)[:HEAD_BYTES]
            if fmt == "attlog-serial" or (head and looks_like_serial(head)):
                tmp = spool_stdin(stdin)  # spooled: a dump is read twice (statistics, then chunks)
                cleanup.append(tmp)
                path, fmt = str(tmp), "attlog-serial"
    try:
        if streamable_opts and path != "-" and os.path.isfile(path) and os.path.getsize(path) > in_memory_bytes:
            if fmt is None:
                with open(path, "rb") as fh:
                    fmt = sniff_format(fh.read(HEAD_BYTES))
            if fmt == "attlog-serial":
                try:
                    src = SerialFileSource(path, label=label, profile=opts.get("profile"), calibration=calibration,
                                           config=config, chunk_samples=chunk_samples,
                                           board_rotation=opts.get("board_rotation"))
                    src.cleanup = cleanup
                    return src
                except NotStreamable:
                    pass
        log = read_log(path, **opts, label=label)
        if calibration is not None:
            log = apply_calibration(log, calibration)
        src = MemorySource(log, label=label, config=config, chunk_samples=chunk_samples)
        src.cleanup = cleanup
        return src
    except BaseException:
        for p in cleanup:
            discard_spool(p)
        raise
