"""Fuzzing: 100 000+ mutated and truncated datagrams raise NatNetDecodeError and nothing else.

Seeded, so a failure reproduces; the mutations keep the header's length field consistent most
of the time so that they reach the body decoders instead of stopping at the header check.
"""

from __future__ import annotations

import random
import struct
from collections import Counter
from pathlib import Path

from mocap_bridge.natnet import (
    Asset,
    AssetDescription,
    AssetMarker,
    AssetMarkerDescription,
    AssetRigidBody,
    CameraDescription,
    Device,
    DeviceDescription,
    ForcePlate,
    ForcePlateDescription,
    FrameOfData,
    LabeledMarker,
    MarkerSet,
    MarkerSetDescription,
    ModelDefinitions,
    NatNetDecodeError,
    NatNetVersion,
    RigidBody,
    RigidBodyDescription,
    RigidBodyMarker,
    RigidBodyMarkerDescription,
    Rules,
    Skeleton,
    SkeletonDescription,
    decode_packet,
    encode_packet,
)

VERSIONS = [
    NatNetVersion.parse(v)
    for v in ("2.5", "2.6", "2.7", "2.9", "2.11", "3.0", "3.1", "4.0", "4.1", "4.2")
]
CASES = 100_000


def fixture_dir() -> Path:
    return Path(__file__).resolve().parents[1] / "fixtures" / "natnet"


def rich_frame(v: NatNetVersion, rng: random.Random) -> FrameOfData:
    """A frame with something in every section the version carries."""
    r = Rules.of(v)

    def vec() -> tuple[float, float, float]:
        return (rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(0, 2))

    def body(i: int) -> RigidBody:
        markers = tuple(RigidBodyMarker(vec(), k, 0.014) for k in range(3))
        return RigidBody(
            i,
            vec(),
            (0.0, 0.6, 0.0, 0.8),
            0.0004,
            1 if r.params else None,
            markers if r.rigid_body_markers else (),
        )

    return FrameOfData(
        frame_number=rng.randrange(1 << 30),
        marker_sets=(MarkerSet("tb3_1", (vec(), vec())), MarkerSet("all", (vec(),))),
        legacy_markers=(vec(),),
        rigid_bodies=tuple(body(i) for i in range(1, 4)),
        skeletons=(Skeleton(9, (body(90), body(91))),) if r.skeletons else (),
        assets=(
            Asset(
                5,
                (AssetRigidBody(51, vec(), (0.0, 0.0, 0.0, 1.0), 0.001, 1),),
                (AssetMarker(52, vec(), 0.01, 2, 0.0003),),
            ),
        )
        if r.assets
        else (),
        labeled_markers=tuple(
            LabeledMarker(
                (1 << 16) | k,
                vec(),
                0.02,
                10 if r.params else None,
                0.0005 if r.labeled_residual else None,
            )
            for k in range(3)
        )
        if r.labeled_markers
        else (),
        force_plates=(ForcePlate(1, ((1.0, 2.0), (3.0,))),) if r.force_plates else (),
        devices=(Device(2, ((0.5,),)),) if r.devices else (),
        latency=0.004 if r.latency else None,
        timecode=7,
        timecode_sub=1,
        timestamp=12.5 if r.params else None,
        stamp_camera_mid_exposure=1000 if r.hires_stamps else None,
        stamp_data_received=1100 if r.hires_stamps else None,
        stamp_transmit=1200 if r.hires_stamps else None,
        precision_timestamp=(1700000000, 12345) if r.precision_timestamp else None,
        params=2 if r.params else None,
    )


def rich_model_defs(v: NatNetVersion) -> ModelDefinitions:
    r = Rules.of(v)
    rb = RigidBodyDescription(
        "tb3_1",
        1,
        -1,
        (0.0, 0.0, 0.0),
        (0.0, 0.0, 0.0, 1.0) if r.description_rotation else None,
        tuple(
            RigidBodyMarkerDescription(
                (0.01 * k, 0.0, 0.0), k, f"m{k}" if r.description_marker_names else None
            )
            for k in range(3)
        )
        if r.description_markers
        else (),
    )
    sets: list[object] = [
        MarkerSetDescription("tb3_1", ("a", "b")),
        rb,
        SkeletonDescription("sk", 4, (rb, rb)),
    ]
    if r.descriptions_3:
        sets += [
            ForcePlateDescription(
                1, "FP-1", 0.5, 0.6, (0.0, 0.0, 0.0), (0.0,) * 144, (1.0,) * 12, 1, 2, ("Fx", "Fy")
            ),
            DeviceDescription(2, "daq", "S-2", 1, 1, ("ch0",)),
            CameraDescription("cam1", (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0)),
        ]
    if r.assets:
        sets.append(
            AssetDescription(
                "asset", 1, 3, (rb,), (AssetMarkerDescription("am", 1, (0.0, 0.0, 0.0), 0.01, 0),)
            )
        )
    return ModelDefinitions(tuple(sets))  # type: ignore[arg-type]


def corpus() -> list[tuple[bytes, NatNetVersion]]:
    rng = random.Random(1)
    seeds: list[tuple[bytes, NatNetVersion]] = []
    for v in VERSIONS:
        seeds.append((encode_packet(rich_frame(v, rng), v), v))
        seeds.append((encode_packet(rich_model_defs(v), v), v))
    natnet2 = {"1.5.0": "2.5", "1.7.2": "2.7", "1.9.0": "2.9"}
    for f in sorted(fixture_dir().glob("natnet*/*.bin")):
        motive = f.name.split("-")[2] if f.name.startswith("frame-") else None
        seeds.append((f.read_bytes(), NatNetVersion.parse(natnet2[motive] if motive else "3.0")))
    return seeds


INTERESTING = [0, 1, 2, 255, 256, 0x7FFF, 0xFFFF, 0x7FFFFFFF, -1, -(2**31), 1000, 65535 * 16]


def fix_header(b: bytearray) -> bytes:
    if len(b) >= 4:
        struct.pack_into("<H", b, 2, (len(b) - 4) & 0xFFFF)
    return bytes(b)


def mutate(data: bytes, rng: random.Random) -> bytes:
    b = bytearray(data)
    kind = rng.randrange(8)
    if kind == 0:  # truncate, header unchanged
        return bytes(b[: rng.randrange(len(b) + 1)])
    if kind == 1:  # truncate, header fixed so the body decoders hit the end
        return fix_header(b[: rng.randrange(4, len(b) + 1)] if len(b) > 4 else b)
    if kind == 2:  # bit flips
        for _ in range(rng.randint(1, 6)):
            i = rng.randrange(len(b))
            b[i] ^= 1 << rng.randrange(8)
        return fix_header(b) if rng.random() < 0.8 else bytes(b)
    if kind == 3 and len(b) >= 8:  # forge a count or size
        i = rng.randrange(4, len(b) - 3)
        value = rng.choice(INTERESTING) if rng.random() < 0.7 else rng.randrange(-(2**31), 2**31)
        struct.pack_into("<i", b, i, value)
        return bytes(b)
    if kind == 4:  # insert or delete a run of bytes
        i = rng.randrange(4, max(5, len(b)))
        if rng.random() < 0.5:
            b[i:i] = rng.randbytes(rng.randint(1, 16))
        else:
            del b[i : i + rng.randint(1, 16)]
        return fix_header(b)
    if kind == 5:  # random tail
        b += rng.randbytes(rng.randint(1, 40))
        return fix_header(b) if rng.random() < 0.8 else bytes(b)
    if kind == 6:  # random body behind a plausible header
        body = rng.randbytes(rng.randint(0, 300))
        mid = rng.choice([0, 1, 2, 3, 4, 5, 7, 8, 12, 13, 14, 100, rng.randrange(1 << 16)])
        return struct.pack("<HH", mid, len(body)) + body
    # kind 7: overwrite a byte with an extreme value
    b[rng.randrange(len(b))] = rng.choice([0, 0xFF, 0x7F, 0x80])
    return fix_header(b)


def test_mutated_and_truncated_datagrams_raise_only_the_documented_error() -> None:
    rng = random.Random(20240611)
    seeds = corpus()
    outcomes: Counter[str] = Counter()
    for case in range(CASES):
        data, version = seeds[case % len(seeds)]
        packet = mutate(data, rng)
        if rng.random() < 0.1:
            version = rng.choice(VERSIONS)  # the wrong rules must fail cleanly too
        try:
            decode_packet(packet, version)
        except NatNetDecodeError as exc:
            outcomes["header" if "header" in str(exc) else "body"] += 1
        except Exception as exc:  # pragma: no cover - this is the failure being hunted
            raise AssertionError(
                f"case {case}: {type(exc).__name__}: {exc} for {packet.hex()} under {version}"
            ) from exc
        else:
            outcomes["decoded"] += 1
    assert sum(outcomes.values()) >= 100_000
    # The fuzzer must exercise the body decoders and still let some mutants through.
    assert outcomes["body"] > CASES // 4, outcomes
    assert outcomes["decoded"] > CASES // 20, outcomes


def test_forged_counts_never_allocate_past_the_packet() -> None:
    # A frame that claims 2**31-1 rigid bodies in a 20-byte body is refused before any loop.
    body = struct.pack("<iiii", 1, 0, 0, 0x7FFFFFFF) + b"\0" * 4
    packet = struct.pack("<HH", 7, len(body)) + body
    try:
        decode_packet(packet, NatNetVersion(3, 0))
    except NatNetDecodeError as exc:
        assert "rigid bodies count 2147483647" in str(exc)
    else:  # pragma: no cover
        raise AssertionError("a forged count was accepted")
