"""Damage a clean serial dump the way real serial links do, and record exactly what was done.

`inject_faults(data, ...)` takes a clean attlog serial dump (every byte in a valid frame) and
returns the damaged bytes with a :class:`FaultLog`; `FaultInjector` does the same to a dump
fed piece by piece (whole frames per piece), in memory proportional to the piece and the
damage, and gives the same bytes however the dump is cut. Operations, in this order:

1. duplicates — each frame is repeated right after itself with probability `duplicates`
   (a repeated buffer after an overrun; the reader drops the second copy);
2. truncate — the stream ends inside its last frame (at least its two sync bytes kept, at
   least one byte missing); that partial frame is left otherwise intact, so the reader can
   only report it as a truncated frame;
3. bit flips — every bit flips with probability `bit_flips`;
4. byte loss — every byte is lost with probability `byte_loss`;
5. garbage prefix — random bytes and the tail of a frame (one of the first 16) are put in
   front (a capture that starts mid-stream).

Each kind of damage draws from its own random stream (`np.random.SeedSequence(seed)`), in
stream order: a uniform per frame for the duplicates, and for flips and losses the gaps between
damaged positions (geometric, so that the positions come in order and need no knowledge of the
dump's length). `FaultLog.expected()` predicts the reader's result: the original frames that
survive (in order, duplicates dropped), the lost frames, duplicates, truncated frame and bytes
skipped.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..io.serial_reader import frame_spans

__all__ = ["FaultInjector", "FaultLog", "inject_faults", "parse_fault_spec"]

#: The garbage prefix ends with the tail of one of the dump's first PREFIX_FRAMES frames.
PREFIX_FRAMES = 16


@dataclass(frozen=True)
class FaultLog:
    """What inject_faults (or a FaultInjector) did: counts, the frames of which no copy arrived
    intact (`dropped`, original indices) and the reader's predicted counts."""

    n_frames: int
    garbage_prefix: int
    duplicated: int
    bits_flipped: int
    bytes_deleted: int
    truncated: bool
    n_copies: int = 0
    damaged: int = 0
    dropped: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64), repr=False)
    seq_gaps: int = 0  # frames the sequence counter says are missing between surviving frames
    second_copies: int = 0  # frames whose two copies both arrived intact
    kept_bytes: int = 0  # bytes of the intact frame copies
    last_intact: bool = True
    output_size: int = 0

    @property
    def damaged_copies(self) -> int:
        return self.damaged

    def expected(self) -> dict[str, Any]:
        """What the reader must report for the output: "frames" (original indices decoded, in
        order, second copies dropped), "lost frames", "duplicates", "bytes skipped", and
        "truncated frame" (None when it cannot be predicted: the last copy was damaged)."""
        if self.truncated:
            trunc: int | None = 1
        elif self.n_copies and self.last_intact:
            trunc = 0
        else:
            trunc = None
        return {
            "frames": np.setdiff1d(np.arange(self.n_frames), self.dropped),
            "lost frames": self.seq_gaps,
            "duplicates": self.second_copies,
            "bytes skipped": self.output_size - self.kept_bytes,
            "truncated frame": trunc,
        }

    def summary(self) -> str:
        """One line for people: what was injected."""
        parts = [f"{self.garbage_prefix} garbage bytes in front"] if self.garbage_prefix else []
        parts += [f"{self.bytes_deleted} bytes lost", f"{self.bits_flipped} bits flipped",
                  f"{self.duplicated} frames repeated"]
        if self.truncated:
            parts.append("last frame cut")
        return (f"faults: {', '.join(parts)}; {self.damaged} of {self.n_copies} "
                f"frame copies damaged")


def _prob(name: str, value: float) -> float:
    """value as a float; ValueError naming it unless it is a probability."""
    v = float(value)
    if not 0.0 <= v <= 1.0:
        raise ValueError(f"{name} must be a probability in [0, 1], got {value!r}")
    return v


class _Arrivals:
    """Positions 0, 1, 2, … each hit with probability p, in order: geometric gaps drawn in
    fixed batches, so the same positions however far ahead they are asked for."""

    BATCH = 4096

    def __init__(self, rng: np.random.Generator, p: float) -> None:
        self.rng, self.p = rng, p
        self.ahead = np.zeros(0, np.int64)
        self.last = -1

    def take(self, limit: int) -> np.ndarray:
        """The positions below `limit` not taken yet."""
        if self.p <= 0:
            return np.zeros(0, np.int64)
        out = []
        while True:
            if not self.ahead.shape[0]:
                self.ahead = self.last + np.cumsum(self.rng.geometric(self.p, self.BATCH).astype(np.int64))
                self.last = int(self.ahead[-1])
            k = int(np.searchsorted(self.ahead, limit, side="left"))
            out.append(self.ahead[:k])
            self.ahead = self.ahead[k:]
            if self.ahead.shape[0]:
                return np.concatenate(out)


@dataclass
class _Frames:
    """Clean frames to damage: their bytes, offsets in them, sizes, sequence numbers, copies."""

    buf: np.ndarray
    start: np.ndarray
    size: np.ndarray
    seq: np.ndarray
    reps: np.ndarray
    first: int  # original index of the first frame

    def slice(self, a: int, b: int) -> _Frames:
        """Frames a … b−1 (a single frame is copied: it is held after its piece is gone)."""
        lo = int(self.start[a]) if a < self.start.shape[0] else self.buf.shape[0]
        hi = int(self.start[b - 1] + self.size[b - 1]) if b > a else lo
        return _Frames(self.buf[lo:hi].copy() if b - a == 1 else self.buf[lo:hi], self.start[a:b] - lo,
                       self.size[a:b], self.seq[a:b], self.reps[a:b], self.first + a)


class FaultInjector:
    """Damage a clean dump fed in pieces of whole frames: feed(piece) returns the damaged
    bytes ready so far, finish() the rest and log the FaultLog. The output is the same bytes
    as inject_faults of the whole dump, however it was cut (arguments as inject_faults's)."""

    def __init__(self, *, byte_loss: float = 0.0, bit_flips: float = 0.0, duplicates: float = 0.0,
                 truncate: bool = False, garbage_prefix: bool = True, seed: int = 0) -> None:
        self.p_dup = _prob("duplicates", duplicates)
        rng_dup, rng_flip, rng_loss, rng_trunc, rng_garbage = (
            np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(5))
        self.rng_dup, self.rng_trunc, self.rng_garbage = rng_dup, rng_trunc, rng_garbage
        self.flips = _Arrivals(rng_flip, _prob("bit_flips", bit_flips))
        self.losses = _Arrivals(rng_loss, _prob("byte_loss", byte_loss))
        self.truncate = bool(truncate)
        self.garbage = bool(garbage_prefix)
        self.pos = 0  # bytes of the duplicated stream already damaged
        self.n_frames = 0
        self.held: _Frames | None = None  # the last frame seen: the dump may end inside it
        self.heads: list[bytes] = []  # the first PREFIX_FRAMES clean frames (garbage prefix)
        self.pending: list[bytes] | None = [] if self.garbage else None  # output before the prefix
        self.prefix = 0
        self.counts = dict(copies=0, damaged=0, duplicated=0, bits=0, lost=0, kept=0, gaps=0, second=0)
        self.dropped: list[np.ndarray] = []
        self.last_seq: int | None = None
        self.last_intact = True
        self.out_size = 0
        self.log: FaultLog | None = None

    def feed(self, data: bytes | np.ndarray) -> bytes:
        """Damage the next piece of the clean dump (whole frames); returns the bytes to write."""

        src = np.frombuffer(bytes(data), dtype=np.uint8) if not isinstance(data, np.ndarray) else data
        if not src.shape[0]:
            return b""
        spans = frame_spans(src)
        n = int(spans["start"].shape[0])
        if n == 0 or int(spans["size"].sum()) != src.shape[0]:
            raise ValueError("inject_faults needs a clean attlog serial dump (every byte in a valid frame)")
        reps = 1 + (self.rng_dup.random(n) < self.p_dup).astype(np.int64) if self.p_dup > 0 else np.ones(n, np.int64)
        frames = _Frames(src, spans["start"], spans["size"], spans["seq"], reps, self.n_frames)
        for j in range(min(n, PREFIX_FRAMES - len(self.heads))):
            s0 = int(frames.start[j])
            self.heads.append(src[s0:s0 + int(frames.size[j])].tobytes())
        self.n_frames += n
        out = [self._damage(self.held, False)] if self.held is not None else []
        out.append(self._damage(frames.slice(0, n - 1), False))
        self.held = frames.slice(n - 1, n)
        return self._emit(b"".join(out))

    def finish(self) -> bytes:
        """The damaged end of the dump (and the garbage prefix if nothing was written yet)."""
        if self.held is None:
            raise ValueError("inject_faults needs a clean attlog serial dump (every byte in a valid frame)")
        tail = self._damage(self.held, True)
        self.held = None
        data = self._emit(tail, final=True)
        c = self.counts
        dropped = np.concatenate(self.dropped) if self.dropped else np.zeros(0, np.int64)
        self.log = FaultLog(
            n_frames=self.n_frames, garbage_prefix=self.prefix, duplicated=c["duplicated"], bits_flipped=c["bits"],
            bytes_deleted=c["lost"], truncated=self.truncate, n_copies=c["copies"], damaged=c["damaged"],
            dropped=dropped, seq_gaps=c["gaps"], second_copies=c["second"], kept_bytes=c["kept"],
            last_intact=self.last_intact, output_size=self.out_size)
        return data

    def _emit(self, data: bytes, final: bool = False) -> bytes:
        """Data out, once the garbage prefix (which needs the first frames) has been written."""
        if self.pending is not None:
            self.pending.append(data)
            if len(self.heads) < PREFIX_FRAMES and not final:
                return b""
            data = self._garbage() + b"".join(self.pending)
            self.pending = None
        self.out_size += len(data)
        return data

    def _garbage(self) -> bytes:
        """Noise, then the tail of one of the first frames (a capture started mid-frame)."""
        rng = self.rng_garbage
        noise = rng.integers(0, 256, size=int(rng.integers(8, 65)), dtype=np.uint8).tobytes()
        head = self.heads[int(rng.integers(0, len(self.heads)))]
        prefix = noise + head[int(rng.integers(2, len(head))):]
        self.prefix = len(prefix)
        return prefix

    def _damage(self, f: _Frames, last: bool) -> bytes:
        """Duplicate, (last: truncate,) flip and delete in these frames; book-keep what survives."""
        n = f.size.shape[0]
        if n == 0:
            return b""
        copy_frame = np.repeat(np.arange(n), f.reps)
        copy_size = f.size[copy_frame]
        copy_off = np.cumsum(copy_size) - copy_size
        total = int(copy_size.sum())
        if copy_frame.shape[0] == n:
            out = f.buf.copy()
        else:
            out = f.buf[np.repeat(f.start[copy_frame] - copy_off, copy_size) + np.arange(total)]
        intact = np.ones(copy_frame.shape[0], dtype=bool)
        end = total
        if last and self.truncate:  # the last copy is cut, and protected from other damage
            k = copy_frame.shape[0] - 1
            end = int(copy_off[k])
            out = out[: end + int(self.rng_trunc.integers(2, int(copy_size[k])))]
            intact[k] = False
        bits = self.flips.take(8 * (self.pos + end)) - 8 * self.pos
        if bits.shape[0]:
            np.bitwise_xor.at(out, bits // 8, (1 << (bits % 8)).astype(np.uint8))
            intact[np.searchsorted(copy_off, bits // 8, side="right") - 1] = False
        lost = self.losses.take(self.pos + end) - self.pos
        if lost.shape[0]:
            intact[np.searchsorted(copy_off, lost, side="right") - 1] = False
            keep = np.ones(out.shape[0], dtype=bool)
            keep[lost] = False
            out = out[keep]
        self.pos += total
        self._book(f, copy_frame, copy_size, intact, int(bits.shape[0]), int(lost.shape[0]))
        return out.tobytes()

    def _book(self, f: _Frames, copy_frame: np.ndarray, copy_size: np.ndarray, intact: np.ndarray,
              bits: int, lost: int) -> None:
        """Add these frames to the counts the FaultLog predicts the reader's report from."""
        c = self.counts
        good = np.bincount(copy_frame[intact], minlength=f.size.shape[0])
        c["copies"] += copy_frame.shape[0]
        c["damaged"] += int(np.count_nonzero(~intact))
        c["duplicated"] += int(np.count_nonzero(f.reps > 1))
        c["bits"] += bits
        c["lost"] += lost
        c["kept"] += int(copy_size[intact].sum())
        c["second"] += int(np.count_nonzero(good > 1))
        gone = np.flatnonzero(good == 0)
        if gone.shape[0]:
            self.dropped.append(gone + f.first)
        seq = f.seq[good > 0]
        if self.last_seq is not None:
            seq = np.concatenate(([self.last_seq], seq))
        if seq.shape[0] > 1:
            c["gaps"] += int(np.maximum(((seq[1:] - seq[:-1]) & 0xFFFF) - 1, 0).sum())
        if seq.shape[0]:
            self.last_seq = int(seq[-1])
        self.last_intact = bool(intact[-1])


def inject_faults(
    data: bytes,
    *,
    byte_loss: float = 0.0,
    bit_flips: float = 0.0,
    duplicates: float = 0.0,
    truncate: bool = False,
    garbage_prefix: bool = True,
    seed: int = 0,
) -> tuple[bytes, FaultLog]:
    """Damage a clean serial dump (see the module docstring); returns (bytes, FaultLog).

    byte_loss: probability that a byte is lost; bit_flips: probability that a bit flips;
    duplicates: probability that a frame is sent twice; truncate: end inside the last frame;
    garbage_prefix: random bytes and a partial frame in front. Raises ValueError if `data` is
    not a clean dump (bytes outside valid frames)."""
    inj = FaultInjector(byte_loss=byte_loss, bit_flips=bit_flips, duplicates=duplicates, truncate=truncate,
                        garbage_prefix=garbage_prefix, seed=seed)
    out = inj.feed(data) + inj.finish()
    assert inj.log is not None
    return out, inj.log


_KEYS = {
    "loss": "byte_loss", "byte_loss": "byte_loss",
    "flips": "bit_flips", "bit_flips": "bit_flips",
    "dups": "duplicates", "duplicates": "duplicates",
    "truncate": "truncate",
    "garbage": "garbage_prefix", "garbage_prefix": "garbage_prefix",
    "seed": "seed",
}
_FLAGS = {"truncate", "garbage_prefix"}


def _flag(key: str, text: str, spec: str) -> bool:
    t = text.strip().lower()
    if t in ("1", "true", "yes", "on"):
        return True
    if t in ("0", "false", "no", "off"):
        return False
    raise ConfigError(f"--faults {spec!r}: {key} takes 0/1/true/false, got {text!r}")


def parse_fault_spec(spec: str) -> dict[str, Any]:
    """Keyword arguments of inject_faults from a spec such as "loss=1e-4,flips=1e-5,truncate".

    Items, comma-separated: loss=P (byte loss), flips=P (bit flips), dups=P (repeated frames),
    truncate[=0|1], garbage=0|1 (or "nogarbage"), seed=N; "none" means no damage at all (no
    garbage prefix either). Long names (byte_loss, bit_flips, duplicates, garbage_prefix) are
    accepted too. Raises ConfigError naming a bad item."""
    out: dict[str, Any] = {}
    text = spec.strip()
    if text.lower() in ("", "none", "0"):
        return {"garbage_prefix": False} if text.lower() in ("none", "0") else {}
    for item in text.split(","):
        item = item.strip()
        if not item:
            continue
        key, eq, value = item.partition("=")
        key = key.strip().lower()
        if key == "nogarbage" and not eq:
            out["garbage_prefix"] = False
            continue
        if key not in _KEYS:
            raise ConfigError(f"--faults {spec!r}: unknown item {key!r} "
                              f"(known: loss, flips, dups, truncate, garbage, nogarbage, seed)")
        name = _KEYS[key]
        if name in _FLAGS:
            out[name] = True if not eq else _flag(key, value, spec)
            continue
        if not eq:
            raise ConfigError(f"--faults {spec!r}: {key} needs a value ({key}=...)")
        try:
            if name == "seed":
                out[name] = int(value)
            else:
                v = float(value)
                if not 0.0 <= v <= 1.0:
                    raise ValueError
                out[name] = v
        except ValueError:
            what = "an integer" if name == "seed" else "a probability in [0, 1]"
            raise ConfigError(f"--faults {spec!r}: {key} must be {what}, got {value!r}") from None
    return out
