"""`attlog info` of an MCAP file (mcap_info): channels, schemas, chunks, CRCs, index and
statistics, metadata and damage, from one validating pass (attlog.io.mcap.records.walk_mcap)."""
from __future__ import annotations

from typing import Any

from .records import walk_mcap


def mcap_info(path: str) -> dict[str, Any]:
    """Everything `attlog info` shows about an MCAP file, from one validating pass: channels
    (topic, encodings, schema, role, message count, rate, time span), schemas, totals, chunk
    compression and CRC results, data-section CRC, whether a summary / index / statistics are
    present (and whether the statistics agree with the messages counted), metadata, and where
    and why reading stopped for a truncated or damaged file. Times are integer ns (log_time)."""
    res = walk_mcap(path)
    chans = []
    total = 0
    lo = hi = None
    for c in sorted(res.channels.values(), key=lambda c: c.id):
        span = None
        rate = None
        if c.first_log_ns is not None and c.last_log_ns is not None:
            span = (c.last_log_ns - c.first_log_ns) / 1e9
            rate = (c.messages - 1) / span if span > 0 and c.messages > 1 else None
            lo = c.first_log_ns if lo is None else min(lo, c.first_log_ns)
            hi = c.last_log_ns if hi is None else max(hi, c.last_log_ns)
        total += c.messages
        chans.append({
            "id": c.id, "topic": c.topic, "message_encoding": c.message_encoding,
            "schema": c.schema_name, "schema_encoding": c.schema_encoding, "role": c.role,
            "messages": c.messages, "first_log_ns": c.first_log_ns, "last_log_ns": c.last_log_ns,
            "duration_s": span, "rate_hz": rate,
        })
    stats = None
    stats_match = None
    if res.statistics is not None:
        s = res.statistics
        stats = {"message_count": s.message_count, "channel_count": s.channel_count, "chunk_count": s.chunk_count,
                 "schema_count": s.schema_count, "metadata_count": s.metadata_count,
                 "attachment_count": s.attachment_count, "message_start_time": s.message_start_time,
                 "message_end_time": s.message_end_time,
                 "channel_message_counts": {int(k): int(v) for k, v in s.channel_message_counts.items()}}
        stats_match = (s.message_count == total and all(
            res.channels[k].messages == v for k, v in s.channel_message_counts.items() if k in res.channels))
    return {
        "path": str(path),
        "format": "mcap",
        "size_bytes": res.size,
        "profile": res.profile,
        "library": res.library,
        "channels": chans,
        "schemas": [{"id": s.id, "name": s.name, "encoding": s.encoding, "bytes": len(s.data)}
                    for s in sorted(res.schemas.values(), key=lambda s: s.id)],
        "messages": total,
        "start_ns": lo,
        "end_ns": hi,
        "duration_s": (hi - lo) / 1e9 if lo is not None and hi is not None else None,
        "chunks": res.chunks,
        "chunk_compression": dict(res.chunk_compression),
        "chunk_crc": dict(res.chunk_crc),
        "corrupt_chunks": [{"offset": o, "reason": r} for o, r in res.corrupt_chunks],
        "messages_in_corrupt_chunks": res.messages_in_corrupt_chunks,
        "messages_outside_chunks": res.messages_outside_chunks,
        "data_section_crc": res.data_crc,
        "summary": res.summary,
        "indexed": res.summary and res.chunk_indexes > 0 and res.message_indexes > 0,
        "chunk_indexes": res.chunk_indexes,
        "message_indexes": res.message_indexes,
        "statistics": stats,
        "statistics_match": stats_match,
        "metadata": res.metadata,
        "attachments": res.attachments,
        "complete": res.complete and res.footer,
        "truncated": bool(res.stop_reason) and "truncated" in (res.stop_reason or ""),
        "stopped_at": res.stopped_at,
        "stop_reason": res.stop_reason,
        "findings": res.findings,
    }
