"""Tables out (docs/output.md, docs/formats.md): the Parquet and CSV writers.

:func:`open_table` opens a TableWriter for a path (``.csv``, ``.csv.gz``, ``.parquet``, or
``"-"`` for CSV on stdout) that takes the table chunk by chunk, written atomically (a temporary
file renamed into place), optionally on a background thread; :func:`write_attitude_csv` /
:func:`write_attitude_parquet` write a whole table at once, with metadata as leading
``# key: value`` comment lines (CSV) or in the schema metadata (Parquet). :func:`write_log_csv`
writes an :class:`~attlog.types.ImuLog` in the default schema so that
attlog.io.tables.reader.read_csv_log gives back every sample bit for bit.
"""
from __future__ import annotations

import contextlib
import gzip
import queue
import sys
import threading
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv

from ...errors import AttlogError
from ...types import ImuLog, LogMeta
from ...world import world_of
from ...atomic import atomic_output, check_not_input
from ..formats import output_format
from .mapping import ColumnMapping
from .source import PathLike


def _metadata_lines(metadata: Mapping[str, Any] | None) -> bytes:
    out = []
    for key, value in (metadata or {}).items():
        k = str(key).strip()
        if not k or ":" in k or "\n" in k or "\r" in k:
            raise ValueError(f"metadata key {key!r} must be non-empty without ':' or newlines")
        v = " ".join(str(value).splitlines()).strip()
        out.append(f"# {k}: {v}\n")
    return "".join(out).encode("utf-8")


def _arrow(values: Any) -> pa.Array:
    """A numpy column as an Arrow array: numbers without a copy when contiguous (and without
    pa.array, whose first call imports pandas: 0.2 s of every run's start-up)."""
    a = np.asarray(values)
    if a.ndim == 1 and a.dtype.kind in "fiu" and a.dtype.byteorder in "=|":
        a = np.ascontiguousarray(a)
        return pa.Array.from_buffers(pa.from_numpy_dtype(a.dtype), a.shape[0], [None, pa.py_buffer(a)])
    return pa.array(a)


def _to_table(columns: Mapping[str, Any], metadata: Mapping[str, Any] | None = None) -> pa.Table:
    if len(columns) == 0:
        raise ValueError("no columns to write")
    arrays, lengths = {}, set()
    for name, values in columns.items():
        if "," in name or "\n" in name or name.startswith("#"):
            raise ValueError(f"column name {name!r} must not contain ',' or newlines or start with '#'")
        arrays[name] = arr = values if isinstance(values, (pa.Array, pa.ChunkedArray)) else _arrow(values)
        lengths.add(len(arr))
    if len(lengths) != 1:
        raise ValueError(f"columns have different lengths: {sorted(lengths)}")
    table = pa.table(arrays)
    if metadata:
        table = table.replace_schema_metadata({str(k): str(v) for k, v in metadata.items()})
    return table


_WRITE_OPTIONS = dict(quoting_style="needed", quoting_header="none")

#: Rows per Parquet row group: the output is cut into groups of this many rows whatever the
#: chunks it was written in, so a log written chunk by chunk gives the bytes of one write.
PARQUET_ROW_GROUP = 1 << 17


class TableWriter:
    """Rows of an output table written incrementally (open_table): write(columns) appends rows;
    every call must give the same columns in the same order and dtypes."""

    def write(self, columns: Mapping[str, Any]) -> None:
        raise NotImplementedError

    def close(self) -> None:
        pass


class _CsvWriter(TableWriter):
    """`# key: value` lines, a header, then rows in shortest round-trip form (pyarrow); a
    column named in `decimals` is rounded to that many decimal places first, so that it reads
    as the decimal it stands for (0.05, not 0.049999999999999996)."""

    def __init__(self, fh: Any, metadata: Mapping[str, Any] | None, decimals: Mapping[str, int] | None = None) -> None:
        self.fh = fh
        self.metadata = metadata
        self.decimals = decimals or {}
        self.writer: Any = None

    def write(self, columns: Mapping[str, Any]) -> None:
        if self.decimals:
            columns = {name: np.round(values, self.decimals[name])
                       if name in self.decimals and np.asarray(values).dtype.kind == "f" else values
                       for name, values in columns.items()}
        table = _to_table(columns)
        if self.writer is None:
            self.fh.write(_metadata_lines(self.metadata))
            self.writer = pacsv.CSVWriter(self.fh, table.schema, write_options=pacsv.WriteOptions(**_WRITE_OPTIONS))
        self.writer.write_table(table)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


class _ParquetWriter(TableWriter):
    """Parquet (zstd; floats byte-stream-split, small integer columns dictionary-encoded; no
    dictionary attempt on float columns, which never pays) in row groups of PARQUET_ROW_GROUP
    rows, the metadata in the schema."""

    def __init__(self, path: PathLike, metadata: Mapping[str, Any] | None) -> None:
        self.path = path
        self.metadata = {str(k): str(v) for k, v in (metadata or {}).items()}
        self.writer: Any = None
        self.pending: list[pa.Table] = []
        self.rows = 0

    def write(self, columns: Mapping[str, Any]) -> None:
        import pyarrow.parquet as pq  # pyarrow.parquet (20 ms) only for a Parquet output

        table = _to_table(columns)
        if self.writer is None:
            schema = table.schema.with_metadata(self.metadata) if self.metadata else table.schema
            floats = [f.name for f in schema if pa.types.is_floating(f.type)]
            others = [f.name for f in schema if not pa.types.is_floating(f.type)]
            self.writer = pq.ParquetWriter(self.path, schema, compression="zstd", use_dictionary=others,
                                           column_encoding={name: "BYTE_STREAM_SPLIT" for name in floats})
            self.schema = schema
        self.pending.append(table.replace_schema_metadata(self.schema.metadata))
        self.rows += table.num_rows
        if self.rows >= PARQUET_ROW_GROUP:
            self._flush(final=False)

    def _flush(self, final: bool) -> None:
        whole = pa.concat_tables(self.pending)
        k = self.rows if final else self.rows // PARQUET_ROW_GROUP * PARQUET_ROW_GROUP
        if k:
            self.writer.write_table(whole.slice(0, k), row_group_size=PARQUET_ROW_GROUP)
        rest = whole.slice(k)
        self.pending = [rest] if rest.num_rows else []
        self.rows = rest.num_rows

    def close(self) -> None:
        if self.writer is not None:
            if self.rows:
                self._flush(final=True)
            self.writer.close()


class _Background(TableWriter):
    """Another TableWriter run on a thread: pyarrow encodes and compresses (without the GIL)
    while the caller computes the next rows. At most `depth` calls wait; an error of the
    writer is raised at the caller's next write or at finish."""

    def __init__(self, inner: TableWriter, depth: int = 2) -> None:
        self.inner = inner
        self.queue: Any = queue.Queue(maxsize=depth)
        self.error: BaseException | None = None
        self.aborted = False
        self.thread = threading.Thread(target=self._work, name="attlog-writer", daemon=True)
        self.thread.start()

    def _work(self) -> None:
        while True:
            item = self.queue.get()
            if item is None:
                return
            if self.error is None and not self.aborted:
                try:
                    self.inner.write(item)
                except BaseException as exc:  # noqa: BLE001 - handed to the caller
                    self.error = exc

    def write(self, columns: Mapping[str, Any]) -> None:
        if self.error is not None:
            raise self.error
        self.queue.put(columns)

    def stop(self) -> None:
        """Let the thread finish the rows already given, then end it."""
        if self.thread.is_alive():
            self.queue.put(None)
            self.thread.join()

    def abort(self) -> None:
        """Drop the rows still waiting and end the thread without waiting long for it: a write
        stuck on a pipe nobody reads must not keep an interrupted run from exiting (the
        thread is a daemon; the output is discarded)."""
        self.aborted = True
        with contextlib.suppress(queue.Empty):
            while True:
                self.queue.get_nowait()
        with contextlib.suppress(queue.Full):
            self.queue.put_nowait(None)
        self.thread.join(timeout=2.0)

    def close(self) -> None:
        self.stop()
        if self.error is not None:
            raise self.error
        self.inner.close()


@contextlib.contextmanager
def _threaded(inner: TableWriter, background: bool) -> Iterator[TableWriter]:
    """inner, or inner run on a thread (_Background); closed when the block ends normally."""
    bg = _Background(inner) if background else None
    try:
        yield bg or inner
    except BaseException:
        if bg is not None:
            bg.abort()
            if bg.thread.is_alive():  # still writing: leave the file to it, it is discarded anyway
                raise
        with contextlib.suppress(Exception):  # release the file; the output is discarded anyway
            inner.close()
        raise
    (bg or inner).close()


class _TextStdout:
    """A binary sink onto a text-only stdout (e.g. under a test runner)."""

    def write(self, data: bytes) -> int:
        sys.stdout.write(bytes(data).decode("utf-8"))
        return len(data)

    def flush(self) -> None:
        sys.stdout.flush()


@contextlib.contextmanager
def open_table(path: PathLike, metadata: Mapping[str, Any] | None = None, *,
               protect: Sequence[PathLike] = (), background: bool = False,
               decimals: Mapping[str, int] | None = None) -> Iterator[TableWriter]:
    """A TableWriter onto `path`: .parquet, .csv, .csv.gz, or '-' for CSV on stdout. Files are
    written atomically (attlog.atomic: a temporary file renamed into place when the block
    ends normally, removed on any exception); stdout gets the rows as they are written.
    background: encode and write on a thread while the caller computes the next rows.
    decimals: column → decimal places its CSV text is rounded to (Parquet keeps every bit)."""
    if str(path) == "-":
        buf = getattr(sys.stdout, "buffer", None)
        sys.stdout.flush()
        with _threaded(_CsvWriter(buf if buf is not None else _TextStdout(), metadata, decimals), background) as w:
            yield w
        (buf or sys.stdout).flush()
        return
    target = Path(path)
    with atomic_output(target, protect=protect) as tmp_path:
        if output_format(target).NAME == "parquet":
            with _threaded(_ParquetWriter(tmp_path, metadata), background) as w:
                yield w
            return
        with open(tmp_path, "wb") as fh:
            if target.name.endswith(".gz"):
                with gzip.GzipFile(filename="", fileobj=fh, mode="wb", compresslevel=6, mtime=0) as z:
                    with _threaded(_CsvWriter(z, metadata, decimals), background) as w:
                        yield w
            else:
                with _threaded(_CsvWriter(fh, metadata, decimals), background) as w:
                    yield w


def write_attitude_csv(
    path: PathLike,
    columns: Mapping[str, np.ndarray],
    metadata: Mapping[str, str] | None = None,
    *,
    protect: Sequence[PathLike] = (),
) -> Path | None:
    """Write ``columns`` (in the given order) as CSV, atomically; ``"-"`` writes to stdout.

    ``metadata`` becomes leading ``# key: value`` lines (keys without ':'; newlines in values
    become spaces). Floats are written in shortest round-trip form (float64 exact), NaN as
    ``nan``; a path ending in ``.gz`` is gzip-compressed. Returns the path (None for stdout).
    """
    _to_table(columns)  # bad columns fail before any output exists
    _metadata_lines(metadata)
    with open_table(path, metadata, protect=protect) as w:
        w.write(columns)
    return None if str(path) == "-" else Path(path)


def write_attitude_parquet(
    path: PathLike,
    columns: Mapping[str, np.ndarray],
    metadata: Mapping[str, str] | None = None,
    *,
    protect: Sequence[PathLike] = (),
) -> Path:
    """Write ``columns`` as a Parquet file (open_table), atomically, ``metadata`` in the schema metadata."""
    if str(path) == "-":
        raise AttlogError("Parquet output needs a file path, not '-' (use CSV for stdout)")
    _to_table(columns)
    with open_table(path, metadata, protect=protect) as w:
        w.write(columns)
    return Path(path)


def log_table(log: ImuLog) -> tuple[dict[str, pa.Array], dict[str, str]]:
    """The default-schema columns of an ImuLog (the sorted union of the IMU, magnetometer and
    reference times, nulls where a stream has no sample) and the metadata that lets
    read_csv_log return every array bit for bit on the same time base."""
    m = ColumnMapping()
    streams: list[tuple[np.ndarray, np.ndarray, tuple[str, ...]]] = [
        (log.imu.t, np.column_stack([log.imu.omega_b, log.imu.f_b]), (*m.gyro, *m.accel))
    ]
    if log.mag is not None and len(log.mag):
        streams.append((log.mag.t, log.mag.m_b, m.mag))
    if log.reference is not None and len(log.reference):
        streams.append((log.reference.t, log.reference.q_nb, m.quat))
    t = np.unique(np.concatenate([s[0] for s in streams]))
    columns: dict[str, pa.Array] = {m.t: pa.array(t)}
    for ts, vals, names in streams:
        idx = np.searchsorted(t, ts)
        absent = np.ones(t.shape[0], bool)
        absent[idx] = False
        for j, name in enumerate(names):
            col = np.zeros(t.shape[0])
            col[idx] = vals[:, j]
            columns[name] = pa.array(col, mask=absent)
    has_reference = log.reference is not None and len(log.reference) > 0
    return columns, log_metadata(log.meta, log.reference.world if has_reference else None)


def log_metadata(meta: LogMeta, reference_world: str | None = None) -> dict[str, str]:
    """The leading metadata of a log in the default schema (log_table): format, frames, time
    origin, source and world; reference_world when the log has reference columns."""
    metadata: dict[str, str] = {"format": "attlog-imu-csv 1", "body_frame": meta.body_frame}
    if reference_world is not None:
        metadata["reference_world"] = reference_world
    metadata["t_first_s"] = repr(float(meta.extra.get("t_first_s", 0.0) or 0.0))
    if meta.t0_utc_ns is not None:
        metadata["t0_utc_ns"] = str(int(meta.t0_utc_ns))
    if meta.source:
        metadata["source"] = meta.source
    return metadata | world_metadata(meta)


def world_metadata(meta: LogMeta) -> dict[str, str]:
    """The metadata lines of the world a log records (attlog.world: declination, field, gravity)."""
    w = world_of(meta)
    return w.metadata() if w is not None else {}


def write_log_csv(path: PathLike, log: ImuLog, *, protect: Sequence[PathLike] = ()) -> Path | None:
    """Write ``log`` in the default schema (log_table), atomically (``.gz`` → gzip; ``"-"`` →
    stdout). NaN values are written as ``nan``, distinct from empty cells. Returns the path."""
    if str(path) != "-":
        check_not_input(path, protect)
    columns, metadata = log_table(log)
    with open_table(path, metadata, protect=protect) as w:
        w.write(columns)
    return None if str(path) == "-" else Path(path)


def write_log_parquet(path: PathLike, log: ImuLog, *, protect: Sequence[PathLike] = ()) -> Path:
    """Write `log` as Parquet with the columns and metadata of the CSV default schema
    (t, gx gy gz, ax ay az, mx my mz, qw qx qy qz; nulls where a stream has no sample), atomically."""
    columns, md = log_table(log)
    return write_attitude_parquet(path, columns, md, protect=protect)
