"""Resolves a `--formation` argument (a built-in name or a file) into a `Plan`."""

from __future__ import annotations

import math
from collections.abc import Sequence

from leader.reference import Plan, Rotation, StaticPose, circle_offsets


class FormationError(ValueError):
    """An unknown formation name or an invalid formation file."""


def builtin_names() -> list[str]:
    return ["circle", "rotating-circle"]


def resolve(spec: str, robots: Sequence[str]) -> Plan:
    if spec == "circle":
        return Plan(
            name="circle",
            reference=StaticPose("circle", (0.0, 0.0, 0.0, 1.0)),
            offsets=circle_offsets(robots, 0.5),
        )
    if spec == "rotating-circle":
        # The report's formation four (pi/5 rad every 3 s about (0, -0.5)), made continuous.
        return Plan(
            name="rotating-circle",
            reference=Rotation("rotating-circle", (0.0, -0.5), (math.pi / 5) / 3.0),
            offsets=circle_offsets(robots, 0.5),
        )
    raise FormationError(f"unknown formation {spec!r}; built in: {', '.join(builtin_names())}")
