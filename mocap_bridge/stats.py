"""Stream health: frame-number gap detection, frame rate and latency percentiles (pure).

`FrameSequence.observe(n)` classifies each frame number against the last one accepted:
the next one (in order), a jump forward (a gap: frames lost on the wire or by Motive), the
same number again (duplicate: dropped), a little behind (late, reordered: dropped, the newer
pose is already out), or far behind or far ahead (a reset: Motive restarted, or a recorded
take looped; accepted as a new start). Percentiles use a bounded window of recent samples.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from enum import Enum


class Order(Enum):
    FIRST = "first"
    NEXT = "next"
    GAP = "gap"
    DUPLICATE = "duplicate"
    LATE = "late"
    RESET = "reset"

    @property
    def accepted(self) -> bool:
        return self not in (Order.DUPLICATE, Order.LATE)


@dataclass
class FrameSequence:
    """Gap detection over NatNet frame numbers (int32, increasing by one per frame)."""

    reset_after: int = 1000  # a jump larger than this, either way, is a new start
    last: int | None = None
    gaps: int = 0
    lost: int = 0
    duplicates: int = 0
    late: int = 0
    resets: int = 0

    def observe(self, frame_number: int) -> Order:
        last = self.last
        if last is None:
            self.last = frame_number
            return Order.FIRST
        step = frame_number - last
        if step == 1:
            self.last = frame_number
            return Order.NEXT
        if step == 0:
            self.duplicates += 1
            return Order.DUPLICATE
        if abs(step) > self.reset_after:
            self.resets += 1
            self.last = frame_number
            return Order.RESET
        if step < 0:
            self.late += 1
            return Order.LATE
        self.gaps += 1
        self.lost += step - 1
        self.last = frame_number
        return Order.GAP


@dataclass
class Window:
    """The last `size` samples of a measurement, for percentiles."""

    size: int = 2000
    samples: deque[float] = field(default_factory=deque)

    def add(self, value: float) -> None:
        if math.isfinite(value):
            self.samples.append(value)
            while len(self.samples) > self.size:
                self.samples.popleft()

    def percentile(self, q: float) -> float | None:
        """The q-th percentile (0..100), nearest-rank; None without samples."""
        if not self.samples:
            return None
        ordered = sorted(self.samples)
        rank = max(1, math.ceil(q / 100.0 * len(ordered)))
        return ordered[rank - 1]


@dataclass
class RateMeter:
    """Events per second between two reads."""

    count: int = 0
    _last_count: int = 0
    _last_time: float | None = None

    def tick(self, n: int = 1) -> None:
        self.count += n

    def rate(self, now: float) -> float:
        if self._last_time is None or now <= self._last_time:
            self._last_time, self._last_count = now, self.count
            return 0.0
        value = (self.count - self._last_count) / (now - self._last_time)
        self._last_time, self._last_count = now, self.count
        return value


@dataclass
class StreamStats:
    """Everything the status message reports about the NatNet stream."""

    datagrams: int = 0
    decode_errors: int = 0
    awaiting_version: int = 0  # frames dropped because the bitstream version is not known yet
    last_error: str = ""
    sequence: FrameSequence = field(default_factory=FrameSequence)
    frames: RateMeter = field(default_factory=RateMeter)
    latency_s: Window = field(default_factory=Window)

    def fields(self, now: float) -> dict[str, float | int | str]:
        out: dict[str, float | int | str] = {
            "frame_rate_hz": round(self.frames.rate(now), 2),
            "frames": self.frames.count,
            "datagrams": self.datagrams,
            "decode_errors": self.decode_errors,
            "gaps": self.sequence.gaps,
            "lost_frames": self.sequence.lost,
            "duplicates": self.sequence.duplicates,
            "late": self.sequence.late,
            "resets": self.sequence.resets,
            "awaiting_version": self.awaiting_version,
            "latency_samples": len(self.latency_s.samples),
        }
        p50, p99 = self.latency_s.percentile(50), self.latency_s.percentile(99)
        if p50 is not None and p99 is not None:
            out["latency_p50_ms"] = round(p50 * 1000.0, 3)
            out["latency_p99_ms"] = round(p99 * 1000.0, 3)
        if self.last_error:
            out["last_error"] = self.last_error[:200]
        return out
