"""The record of one check of a machine before a run, shared by everything that checks.

A component contributes checks of its own (a device it drives, a network it joins) through
an entry point: a `CheckProvider` takes a `CheckContext` and returns `Check` records. The
record lives in the kernel so that a component needs nothing but the kernel to write them.
Pure data, no I/O.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

Verdict = Literal["OK", "WARN", "FAIL", "SKIP"]


@dataclass(frozen=True)
class Check:
    """What was found (`detail`) and, for anything not OK, how to put it right (`fix`)."""

    name: str
    status: Verdict
    detail: str
    fix: str = ""


@dataclass(frozen=True)
class CheckContext:
    """What a provider checks: one robot of the swarm file, its back end and its options.

    `user` is the account whose access to devices is judged, None for this process's own.
    """

    robot: str
    driver: str
    options: Mapping[str, Any] = field(default_factory=dict)
    user: str | None = None


CheckProvider = Callable[[CheckContext], Sequence[Check]]
