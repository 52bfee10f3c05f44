"""Damage a clean serial dump the way real serial links do, and record exactly what was done.

`inject_faults(data, ...)` takes a clean attlog serial dump (every byte in a valid frame) and
returns the damaged bytes with a :class:`FaultLog`. Operations, in this order:

1. duplicates — each frame is repeated right after itself with probability `duplicates`
   (a repeated buffer after an overrun; the reader drops the second copy);
2. truncate — the stream ends inside its last frame (at least its two sync bytes kept, at
   least one byte missing); that partial frame is left otherwise intact, so the reader can
   only report it as a truncated frame;
3. bit flips — every bit flips with probability `bit_flips`;
4. byte loss — every byte is lost with probability `byte_loss`;
5. garbage prefix — random bytes and the tail of a frame are put in front (a capture that
   starts mid-stream).

Damage positions are drawn as a binomial count of uniform positions (duplicates merged), so
memory stays proportional to the damage, not to the dump. `FaultLog.expected()` predicts the
reader's result: the original frames that survive (in order, duplicates dropped), the lost
frames, duplicates, truncated frame and bytes skipped.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ConfigError

__all__ = ["FaultLog", "inject_faults", "parse_fault_spec"]


@dataclass(frozen=True)
class FaultLog:
    """What inject_faults did.

    Per copy of a frame in the output (in output order): `copy_frame` the index of the
    original frame, `copy_intact` False when a flip or a loss hit it or it is the truncated
    one. `frame_seq`, `frame_type`, `frame_t_us`, `frame_size` describe the original frames."""

    n_frames: int
    garbage_prefix: int
    duplicated: int
    bits_flipped: int
    bytes_deleted: int
    truncated: bool
    copy_frame: np.ndarray = field(repr=False)
    copy_intact: np.ndarray = field(repr=False)
    frame_seq: np.ndarray = field(repr=False)
    frame_size: np.ndarray = field(repr=False)
    output_size: int = 0

    @property
    def damaged_copies(self) -> int:
        return int(np.count_nonzero(~self.copy_intact))

    def expected(self) -> dict[str, Any]:
        """What the reader must report for the output: "frames" (original indices decoded, in
        order, second copies dropped), "lost frames", "duplicates", "bytes skipped", and
        "truncated frame" (None when it cannot be predicted: the last copy was damaged)."""
        intact = self.copy_frame[self.copy_intact]
        if intact.shape[0]:
            dup = np.concatenate(([False], intact[1:] == intact[:-1]))
        else:
            dup = np.zeros(0, dtype=bool)
        frames = intact[~dup]
        seq = self.frame_seq[frames]
        gaps = ((seq[1:] - seq[:-1]) & 0xFFFF) - 1 if frames.shape[0] > 1 else np.zeros(0, np.int64)
        kept_bytes = int(self.frame_size[intact].sum()) if intact.shape[0] else 0
        if self.truncated:
            trunc: int | None = 1
        elif self.copy_intact.shape[0] and self.copy_intact[-1]:
            trunc = 0
        else:
            trunc = None
        return {
            "frames": frames,
            "lost frames": int(np.maximum(gaps, 0).sum()),
            "duplicates": int(np.count_nonzero(dup)),
            "bytes skipped": self.output_size - kept_bytes,
            "truncated frame": trunc,
        }

    def summary(self) -> str:
        """One line for people: what was injected."""
        parts = [f"{self.garbage_prefix} garbage bytes in front"] if self.garbage_prefix else []
        parts += [f"{self.bytes_deleted} bytes lost", f"{self.bits_flipped} bits flipped",
                  f"{self.duplicated} frames repeated"]
        if self.truncated:
            parts.append("last frame cut")
        return (f"faults: {', '.join(parts)}; {self.damaged_copies} of {self.copy_frame.shape[0]} "
                f"frame copies damaged")


def _positions(rng: np.random.Generator, n: int, p: float) -> np.ndarray:
    if n <= 0 or p <= 0:
        return np.zeros(0, dtype=np.int64)
    k = int(rng.binomial(n, min(p, 1.0)))
    return np.unique(rng.integers(0, n, size=k))


def _prob(name: str, value: float) -> float:
    v = float(value)
    if not 0.0 <= v <= 1.0:
        raise ValueError(f"{name} must be a probability in [0, 1], got {value!r}")
    return v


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
    from ..io.serial_reader import frame_spans

    byte_loss = _prob("byte_loss", byte_loss)
    bit_flips = _prob("bit_flips", bit_flips)
    duplicates = _prob("duplicates", duplicates)
    rng = np.random.default_rng(seed)
    src = np.frombuffer(bytes(data), dtype=np.uint8)
    spans = frame_spans(src)
    starts, sizes = spans["start"], spans["size"]
    n_frames = int(starts.shape[0])
    if n_frames == 0 or int(sizes.sum()) != src.shape[0]:
        raise ValueError("inject_faults needs a clean attlog serial dump (every byte in a valid frame)")

    # 1. duplicates
    reps = 1 + (rng.random(n_frames) < duplicates).astype(np.int64)
    copy_frame = np.repeat(np.arange(n_frames), reps)
    copy_size = sizes[copy_frame]
    copy_off = np.cumsum(copy_size) - copy_size
    total = int(copy_size.sum())
    idx = np.repeat(starts[copy_frame] - copy_off, copy_size) + np.arange(total)
    out = src[idx]
    intact = np.ones(copy_frame.shape[0], dtype=bool)

    # 2. truncate inside the last frame copy (its remaining bytes are protected from damage)
    damage_end = total
    if truncate:
        last = copy_frame.shape[0] - 1
        cut = int(rng.integers(2, int(copy_size[last])))
        out = out[: int(copy_off[last]) + cut]
        damage_end = int(copy_off[last])
        intact[last] = False

    # 3. bit flips, 4. byte loss (positions in [0, damage_end))
    bits = _positions(rng, 8 * damage_end, bit_flips)
    if bits.shape[0]:
        np.bitwise_xor.at(out, bits // 8, (1 << (bits % 8)).astype(np.uint8))
        intact[np.searchsorted(copy_off, bits // 8, side="right") - 1] = False
    lost = _positions(rng, damage_end, byte_loss)
    if lost.shape[0]:
        intact[np.searchsorted(copy_off, lost, side="right") - 1] = False
        keep = np.ones(out.shape[0], dtype=bool)
        keep[lost] = False
        out = out[keep]

    # 5. garbage prefix: noise, then the tail of a frame (capture started mid-frame)
    prefix = b""
    if garbage_prefix:
        noise = rng.integers(0, 256, size=int(rng.integers(8, 65)), dtype=np.uint8).tobytes()
        j = int(rng.integers(0, n_frames))
        s, z = int(starts[j]), int(sizes[j])
        prefix = noise + src[s + int(rng.integers(2, z)): s + z].tobytes()
    result = prefix + out.tobytes()
    log = FaultLog(
        n_frames=n_frames, garbage_prefix=len(prefix), duplicated=int(np.count_nonzero(reps > 1)),
        bits_flipped=int(bits.shape[0]), bytes_deleted=int(lost.shape[0]), truncated=bool(truncate),
        copy_frame=copy_frame, copy_intact=intact, frame_seq=spans["seq"], frame_size=sizes,
        output_size=len(result),
    )
    return result, log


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
