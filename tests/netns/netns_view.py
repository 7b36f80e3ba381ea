"""What the test knows about the swarm, folded from the observer's JSON lines.

Theory of operation
-------------------
`SwarmView.apply(event)` is pure bookkeeping: the latest state, status and ground-truth
velocity of every robot, each with the observer time it arrived, plus two things the
test asserts over a window rather than at an instant: the largest tracking error seen
since `mark()`, and whether the robot's true velocity has been non-zero since it last
stopped. The longest gap between two ground-truth samples since `mark()` (the first one
counted may start before the mark) tells apart a failure where the world stopped
delivering, and the survivors stopped for want of a pose, from a control failure.

`Feed` is the I/O shell: a thread that reads the observer's stdout into a view under a
lock, and `wait_for` polls a condition on the view with a deadline.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

ZERO_SPEED = 1e-9  # the world applies exactly (0, 0) once a command times out


@dataclass
class Seen:
    seq: int = -1
    mode: str = ""
    err: float = math.inf
    target: tuple[float, float] = (math.nan, math.nan)
    state_at: float = -math.inf
    status: dict[str, Any] = field(default_factory=dict)
    status_at: float = -math.inf
    vel: tuple[float, float] = (math.nan, math.nan)
    stopped_since: float | None = None  # observer time the true velocity became zero
    max_err: float = 0.0  # since the last mark()
    max_err_mode: str = ""  # the mode the agent reported with that error, for diagnosis


@dataclass
class SwarmView:
    robots: dict[str, Seen] = field(default_factory=dict)
    ready_at: float | None = None
    bad: int = 0
    last_t: float = -math.inf
    truth_at: float | None = None
    truth_gap_max: float = 0.0  # seconds, since the last mark()

    def robot(self, name: str) -> Seen:
        return self.robots.setdefault(name, Seen())

    def apply(self, ev: dict[str, Any]) -> None:
        kind, t = ev.get("k"), float(ev.get("t", math.nan))
        self.last_t = max(self.last_t, t)
        if kind == "ready":
            self.ready_at = t
        elif kind == "state":
            r = self.robot(str(ev["robot"]))
            r.seq, r.mode, r.err, r.state_at = int(ev["seq"]), str(ev["mode"]), ev["err"], t
            r.target = (float(ev["target"][0]), float(ev["target"][1]))
            if r.err > r.max_err:
                r.max_err, r.max_err_mode = r.err, r.mode
        elif kind == "status":
            r = self.robot(str(ev["src"]))
            r.status, r.status_at = dict(ev["fields"]), t
        elif kind == "truth":
            if self.truth_at is not None:
                self.truth_gap_max = max(self.truth_gap_max, t - self.truth_at)
            self.truth_at = t
            for name, (v, w) in ev["vel"].items():
                r = self.robot(name)
                r.vel = (float(v), float(w))
                if abs(v) > ZERO_SPEED or abs(w) > ZERO_SPEED:
                    r.stopped_since = None
                elif r.stopped_since is None:
                    r.stopped_since = t
        elif kind == "bad":
            self.bad += 1

    def mark(self, names: Iterable[str]) -> None:
        self.truth_gap_max = 0.0
        for n in names:
            self.robot(n).max_err = 0.0


def held(cond: Callable[[SwarmView], bool], seconds: float) -> Callable[[SwarmView], bool]:
    """A condition that is true once `cond` has been true for `seconds` of observer time."""
    since: float | None = None

    def check(view: SwarmView) -> bool:
        nonlocal since
        if not cond(view):
            since = None
            return False
        if since is None:
            since = view.last_t
        return view.last_t - since >= seconds

    return check


class Feed:
    """Reads JSON lines from a stream into a SwarmView on a daemon thread."""

    def __init__(self, stream: IO[bytes], record: Path | None = None) -> None:
        self.view = SwarmView()
        self.lock = threading.Lock()
        self._stream = stream
        # Every line is also kept on disk: when a test fails, the log shows the whole story.
        self._record = record.open("wb") if record is not None else None
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        for raw in self._stream:
            if self._record is not None:
                self._record.write(raw)
            try:
                ev = json.loads(raw)
            except ValueError:
                continue  # a stray non-JSON line (a library's warning) is not an event
            with self.lock:
                self.view.apply(ev)
        if self._record is not None:
            self._record.close()

    def read(self, fn: Callable[[SwarmView], Any]) -> Any:
        with self.lock:
            return fn(self.view)

    def wait_for(
        self,
        cond: Callable[[SwarmView], bool],
        timeout: float,
        what: str,
        check: Callable[[], None] = lambda: None,
    ) -> float:
        """Poll cond until true; returns the monotonic time it held. `check` raises on trouble."""
        deadline = time.monotonic() + timeout
        while True:
            with self.lock:
                ok = cond(self.view)
            if ok:
                return time.monotonic()
            check()
            if time.monotonic() > deadline:
                with self.lock:
                    seen = {
                        n: (r.mode, round(r.err, 3), r.vel, r.status)
                        for n, r in self.view.robots.items()
                    }
                raise AssertionError(
                    f"timed out after {timeout} s waiting for {what}; last seen: {seen}"
                )
            time.sleep(0.02)
