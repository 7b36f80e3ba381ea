"""Bitstream versions and what each one carries (`Rules`, the table in the package docstring)."""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import lru_cache

from mocap_bridge.natnet._primitives import NatNetDecodeError, Version4

_VERSION_TEXT = re.compile(r"^\s*(\d{1,3})\.(\d{1,3})(?:\.(\d{1,3}))?(?:\.(\d{1,3}))?\s*$")


@dataclass(frozen=True, order=True, slots=True)
class NatNetVersion:
    """A NatNet bitstream version, ordered (2.5 < 2.11 < 3.0 < 4.1)."""

    major: int
    minor: int
    build: int = 0
    revision: int = 0

    def __post_init__(self) -> None:
        for part in (self.major, self.minor, self.build, self.revision):
            if not 0 <= part <= 255:
                raise ValueError(f"NatNet version parts are bytes (0..255), got {self}")

    @classmethod
    def parse(cls, text: str) -> NatNetVersion:
        """`"3.0"`, `"4.1"`, `"2.11"` or a four-part `"3.0.0.0"`."""
        m = _VERSION_TEXT.match(text)
        if m is None:
            raise ValueError(f"NatNet version {text!r}: expected MAJOR.MINOR, e.g. 3.0 or 4.1")
        parts = [int(p) for p in m.groups(default="0")]
        return cls(parts[0], parts[1], parts[2], parts[3])

    @classmethod
    def from_bytes4(cls, parts: Version4) -> NatNetVersion:
        return cls(*parts)

    def as_tuple(self) -> Version4:
        return (self.major, self.minor, self.build, self.revision)

    def __str__(self) -> str:
        return f"{self.major}.{self.minor}"


def _at_least(v: NatNetVersion, major: int, minor: int) -> bool:
    return (v.major, v.minor) >= (major, minor)


@dataclass(frozen=True, slots=True)
class Rules:
    """What one bitstream version carries; see the table in the package docstring."""

    rigid_body_markers: bool
    params: bool
    skeletons: bool
    labeled_markers: bool
    labeled_residual: bool
    force_plates: bool
    devices: bool
    latency: bool
    timestamp_double: bool
    hires_stamps: bool
    section_sizes: bool
    assets: bool
    precision_timestamp: bool
    description_markers: bool
    description_marker_names: bool
    description_rotation: bool
    descriptions_3: bool
    dataset_sizes: bool

    @staticmethod
    @lru_cache(maxsize=64)
    def of(version: NatNetVersion) -> Rules:
        if version.major < 2:
            raise ValueError(f"NatNet {version}: versions before 2.0 are not supported")
        v3 = _at_least(version, 3, 0)
        v41 = _at_least(version, 4, 1)
        return Rules(
            rigid_body_markers=not v3,
            params=_at_least(version, 2, 6),
            skeletons=_at_least(version, 2, 1),
            labeled_markers=_at_least(version, 2, 3),
            labeled_residual=v3,
            force_plates=_at_least(version, 2, 9),
            devices=_at_least(version, 2, 11),
            latency=not v3,
            timestamp_double=_at_least(version, 2, 7),
            hires_stamps=v3,
            section_sizes=v41,
            assets=v41,
            precision_timestamp=v41,
            description_markers=v3,
            description_marker_names=_at_least(version, 4, 0),
            description_rotation=_at_least(version, 4, 2),
            descriptions_3=v3,
            dataset_sizes=v41,
        )


def rules_for_decoding(version: NatNetVersion) -> Rules:
    try:
        return Rules.of(version)
    except ValueError as exc:
        raise NatNetDecodeError(str(exc)) from None
