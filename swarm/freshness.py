"""Replay and rollback refusal: which message of a source is newer, at any time.

Every stream (a leader's state, an agent's state, the formation template) carries the
source's session `epoch` with its sequence number. The epoch is the source's start time in
nanoseconds since the Unix epoch with its low 16 bits random (`new_epoch`), so a restarted
source is newer than every message of its last life, and two sources that start in the same
microsecond still differ. A receiver keeps, per source, the newest (epoch, seq) it took:

- same epoch: only a larger seq is newer, and only by a plausible jump (no source publishes
  faster than `max_rate_hz`), so one forged message with seq 2**62 cannot lock the source out;
- a newer epoch: taken only if its start time is not in the future (beyond the allowed clock
  skew), so a forged epoch far ahead cannot either; a restarted source is taken at once;
- an older epoch: a replay of a previous session, refused; except that when the epoch taken
  last has gone silent for `stale_s` and the one before it carries on where it left off, the
  receiver goes back to it (the newer one was a single forged message).

Messages without an epoch (0) are from a source that does not number its sessions; they
are judged by seq alone within epoch 0. Pure: the caller passes its clocks in.
"""

from __future__ import annotations

import secrets
import time
from dataclasses import dataclass

REPLAY = "replay"
FUTURE_EPOCH = "future_epoch"
SEQ_JUMP = "seq_jump"


def new_epoch(now_ns: int | None = None) -> int:
    """This session's epoch: the start time in ns (`now_ns`, or the wall clock's), its low
    16 bits random."""
    start = time.time_ns() if now_ns is None else now_ns
    return (start & ~0xFFFF) | secrets.randbits(16)


@dataclass
class _Seen:
    epoch: int
    seq: int
    at: float  # receiver's monotonic time


@dataclass(frozen=True)
class FreshnessRules:
    stale_s: float  # a source silent this long may be given up for its previous epoch
    clock_skew_s: float  # how far ahead of our clock a source's start time may be
    max_rate_hz: float  # no source numbers its messages faster than this
    seq_slack: int = 16  # jump allowed on top of rate * elapsed (bursts, reordering)


class Freshness:
    """The newest (epoch, seq) taken per source, and the rules for the next one."""

    def __init__(self, rules: FreshnessRules) -> None:
        self.rules = rules
        self._current: dict[str, _Seen] = {}
        self._previous: dict[str, _Seen] = {}

    def check(self, source: str, epoch: int, seq: int, now: float, wall_ns: int) -> str | None:
        """Why the message is refused, or None, in which case it is recorded as taken."""
        cur = self._current.get(source)
        if cur is None:
            if self._future(epoch, wall_ns):
                return FUTURE_EPOCH
            self._current[source] = _Seen(epoch, seq, now)
            return None
        if epoch == cur.epoch:
            if seq <= cur.seq:
                return REPLAY
            if not self._plausible_jump(cur, seq, now):
                return SEQ_JUMP
            cur.seq, cur.at = seq, now
            return None
        if epoch > cur.epoch:
            if self._future(epoch, wall_ns):
                return FUTURE_EPOCH
            self._previous[source] = cur
            self._current[source] = _Seen(epoch, seq, now)
            return None
        prev = self._previous.get(source)
        if (
            prev is not None
            and epoch == prev.epoch
            and now - cur.at > self.rules.stale_s
            and seq > prev.seq
            and self._plausible_jump(prev, seq, now)
        ):
            # The newer epoch went silent while this one carries on: it was forged.
            self._current[source] = _Seen(epoch, seq, now)
            del self._previous[source]
            return None
        return REPLAY

    def forget(self, source: str) -> None:
        self._current.pop(source, None)
        self._previous.pop(source, None)

    def _future(self, epoch: int, wall_ns: int) -> bool:
        return epoch > wall_ns + int(self.rules.clock_skew_s * 1e9)

    def _plausible_jump(self, seen: _Seen, seq: int, now: float) -> bool:
        elapsed = max(0.0, now - seen.at)
        return seq - seen.seq <= self.rules.seq_slack + self.rules.max_rate_hz * (elapsed + 1.0)
