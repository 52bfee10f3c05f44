"""A run's outputs: the table (CSV, gzip CSV, Parquet, stdout) or MCAP file (a ROS 2 bag, or for
Foxglove), its metadata and
column selection, and the names derived from the input's (default output, figure stem)."""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .. import __version__
from ..conventions import QUATERNION_CONVENTION
from ..errors import ConfigError
from ..estimation.config import EkfConfig
from ..io.formats import NAME_SUFFIXES, TABLE_SUFFIXES, output_format
from ..io.tables.writers import open_table
from ..schema import CSV_DECIMALS, REFERENCE_COLUMN_NAMES, reference_columns, result_columns, select_columns
from ..types import AttitudeTrack, LogMeta
from .chunks import EstimateChunk

if TYPE_CHECKING:
    from .estimate import Estimate


def run_metadata(input_name: str, init_mode: str, meta: LogMeta, config: EkfConfig, smoothed: bool,
                 world: str = "ned", reference: AttitudeTrack | None = None) -> dict[str, str]:
    """Metadata written beside the output table: frames, quaternion convention, provenance; with
    a reference attitude (its ref_* columns), where it comes from and the declination its north
    refers to (`ref_declination_deg`, when the log records one: attlog compare OUT uses it)."""
    more = _reference_metadata(meta, world) if reference is not None and init_mode == "ned" else {}
    if init_mode == "ned":
        world = world.upper()
    else:
        world = "start frame (attitude relative to the first sample)"
    return {
        "attlog_version": __version__,
        "input": input_name,
        "world_frame": world,
        "body_frame": meta.body_frame,
        "quaternion": QUATERNION_CONVENTION,
        "euler": "ZYX aerospace: C_nb = Rz(yaw) Ry(pitch) Rx(roll), degrees",
        "time": "seconds since the log's first sample",
        "estimate": "RTS-smoothed EKF (uses the whole log)" if smoothed else "forward EKF (causal)",
        "config": repr(config),
    } | {k: str(v) for k, v in (("t0_utc_ns", meta.t0_utc_ns),
                                ("t_first_s", meta.extra.get("t_first_s"))) if v is not None} | (
        {"declination_deg": repr(float(config.declination_deg or 0.0))} if init_mode == "ned" else {}) | more


def _reference_metadata(meta: LogMeta, world: str) -> dict[str, str]:
    from ..world import world_of

    src = meta.extra.get("reference_source") or "the log's reference quaternions"
    out = {"reference": f"ref_* columns: {src}, body→{world.upper()} (turned from its own world if need be), "
                        "slerp onto the IMU times"}
    w = world_of(meta)
    if w is not None and w.declination_deg is not None:
        out["ref_declination_deg"] = repr(float(w.declination_deg))
    return out


def output_metadata(est: Estimate, input_name: str, world: str = "ned") -> dict[str, str]:
    """Metadata written beside the output table of an Estimate (run_metadata)."""
    return run_metadata(input_name, est.ekf.init.mode, est.log.meta, est.config, est.smoothed is not None, world,
                        est.drawn_reference)


#: Name endings default_output_path removes, once each, in this order: those of the formats
#: attlog reads and writes, the six it always had first, then any other single ending a format
#: of attlog.io.formats declares.
NAME_ENDINGS = (".gz", ".csv", ".bin", ".txt", ".mcap", ".parquet")
NAME_ENDINGS += tuple(s for s in NAME_SUFFIXES if s.count(".") == 1 and s not in NAME_ENDINGS)


def default_output_path(log_path: str) -> Path:
    """`flight.csv.gz` → `flight.attlog.csv` beside the input (never the input itself)."""
    p = Path(log_path)
    name = p.name
    for suffix in NAME_ENDINGS:
        if name.endswith(suffix):
            name = name[: -len(suffix)]
    return p.with_name(name + ".attlog.csv")


def check_columns(columns: str | Sequence[str] | None, output: str | Path | None) -> tuple[str, ...] | None:
    """The checked column selection (attlog.schema.select_columns) for an output path, or None
    for all columns. ValueError for unknown names or a selection with an .mcap output."""
    if columns is None:
        return None
    chosen = select_columns(columns)
    fmt = output_format(output) if output is not None else None
    if fmt is not None and not fmt.TABLE:
        raise ConfigError(f"a column selection is for {', '.join(TABLE_SUFFIXES)} and stdout outputs, "
                          f"not {fmt.OUTPUT_SUFFIXES[0]}")
    return chosen


class TableSink:
    """The output table of a run, written chunk by chunk (attlog.io.tables.writers.open_table);
    with a reference attitude (the log's, for an absolute attitude), its REFERENCE_COLUMNS too."""

    def __init__(self, writer: Any, world: str, columns: Sequence[str] | None,
                 reference: AttitudeTrack | None = None) -> None:
        self.writer = writer
        self.world = world
        self.columns = columns
        self.reference = reference if reference is not None and len(reference) else None
        wanted = [c for c in (columns or ()) if c in REFERENCE_COLUMN_NAMES]
        if wanted and self.reference is None:
            raise ConfigError(f"column{'s' if len(wanted) > 1 else ''} {', '.join(wanted)}: the log has no "
                              "reference attitude (or the attitude is relative to the start)")

    def add(self, piece: EstimateChunk) -> None:
        meas = piece.measurements
        cols = result_columns(piece.result, piece.gyro, piece.accel_mag,
                              meas.imu_index if meas is not None else None, self.world)
        if self.reference is not None:
            cols |= reference_columns(piece.result.t, self.reference, self.world)
        if self.columns is not None:
            cols = {name: cols[name] for name in self.columns}
        self.writer.write(cols)


def _check_world(world: str, init_mode: str) -> None:
    if world == "enu" and init_mode != "ned":
        raise ConfigError("--world enu needs an absolute attitude (init ned), not one relative to the start")


#: Rows written per call when an estimate in memory is written out (bounded temporaries).
WRITE_ROWS = 1 << 18


def write_outputs(est: Estimate, output: str | Path, input_name: str, *, include_raw: bool = False,
                  world: str = "ned", columns: Sequence[str] | None = None, label: str | None = None,
                  mcap_profile: str = "ros2") -> str:
    """Write the output table (.csv, .csv.gz, .parquet, or '-' for CSV on stdout) or a .mcap
    (mcap_profile "ros2": a ROS 2 bag, "foxglove": Foxglove JSON channels; docs/mcap.md;
    include_raw: copy an MCAP input's sensor channels), atomically.
    input_name is the input's path (never overwritten); label, when given, names it in the
    metadata instead. columns: write only these table columns, in this order
    (attlog.schema.select_columns; not for .mcap)."""
    columns = check_columns(columns, output)
    _check_world(world, est.ekf.init.mode)
    meta = output_metadata(est, input_name if label is None else label, world)
    out = str(output)
    protect = [input_name] if input_name and input_name != "-" else []
    fmt = output_format(out)
    if not fmt.TABLE:  # MCAP: a ROS 2 bag or Foxglove's channels
        raw = input_name if include_raw else None
        fmt.write_result(out, est, profile=mcap_profile, include_raw_from=raw, world=world, metadata=meta,
                         protect=protect)
        return out
    with open_table(out, meta, protect=protect, decimals=CSV_DECIMALS) as writer:
        sink = TableSink(writer, world, columns, est.drawn_reference)
        for piece in est.pieces(WRITE_ROWS):
            sink.add(piece)
    return out


#: Name endings output_stem removes: those of the logs attlog reads and writes, and `.attlog`.
STEM_SUFFIXES = (*NAME_ENDINGS, ".attlog")


def output_stem(output: str | Path) -> str:
    """The figures' name stem of an output (or input): its name without the known endings, any
    case (`out/f.attlog.csv` → `f`, `f.v2.bin` → `f.v2`, `.a.bin` → `.a`; '-' → `attlog`)."""
    if str(output) == "-":
        return "attlog"
    stem = Path(output).name
    while True:
        end = next((s for s in STEM_SUFFIXES if stem.lower().endswith(s) and len(stem) > len(s)), None)
        if end is None:
            return stem
        stem = stem[: -len(end)]
