"""A one-line progress bar with the time left, for long commands on a terminal.

Quiet when the stream is not a terminal or `CI` is set, so logs and CI output stay clean.
Written here rather than taken from a library: one line of `\\r` text needs no dependency.
"""

from __future__ import annotations

import os
import sys
import time
from typing import TextIO

REDRAW_S = 0.2
BAR_WIDTH = 24


def progress_enabled(stream: TextIO) -> bool:
    return stream.isatty() and not os.environ.get("CI")


def format_line(label: str, done: float, total: float, elapsed_s: float, unit: str = "s") -> str:
    """`label [#####-----]  42%  12.6/30.0 s  ~17 s left` (pure, for tests and callers)."""
    frac = 0.0 if total <= 0 else min(max(done / total, 0.0), 1.0)
    filled = round(frac * BAR_WIDTH)
    bar = "#" * filled + "-" * (BAR_WIDTH - filled)
    left = "?" if frac <= 0 else f"{elapsed_s * (1 - frac) / frac:.0f} s"
    return f"{label} [{bar}] {frac * 100:3.0f}%  {done:.1f}/{total:.1f} {unit}  ~{left} left"


class Progress:
    def __init__(
        self,
        label: str,
        total: float,
        unit: str = "s",
        stream: TextIO | None = None,
        enabled: bool | None = None,
    ) -> None:
        self.label = label
        self.total = total
        self.unit = unit
        self.stream = stream or sys.stderr
        self.enabled = progress_enabled(self.stream) if enabled is None else enabled
        self._start = time.monotonic()
        self._next_draw = 0.0
        self._drawn = False

    def update(self, done: float) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if now < self._next_draw:
            return
        self._next_draw = now + REDRAW_S
        line = format_line(self.label, done, self.total, now - self._start, self.unit)
        self.stream.write("\r" + line)
        self.stream.flush()
        self._drawn = True

    def close(self) -> None:
        if self.enabled and self._drawn:
            self.stream.write("\n")
            self.stream.flush()
