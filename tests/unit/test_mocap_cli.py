"""`swarm mocap decode` on raw fixtures and on pcap/pcapng captures (written here with dpkt)."""

from __future__ import annotations

import json
import socket
import struct
from pathlib import Path

import dpkt
import pytest
from typer.testing import CliRunner

from mocap_bridge.cli import mocap_app
from mocap_bridge.natnet import FrameOfData, NatNetVersion, RigidBody, encode_packet
from mocap_bridge.pcap import PcapError, udp_payloads

runner = CliRunner()


def fixture_dir() -> Path:
    return Path(__file__).resolve().parents[1] / "fixtures" / "natnet"


def lines(output: str) -> list[dict[str, object]]:
    return [json.loads(line) for line in output.splitlines() if line.startswith("{")]


def test_decode_a_frame_prints_the_issue_fields() -> None:
    result = runner.invoke(
        mocap_app, ["decode", str(fixture_dir() / "natnet3/mocapframe_packet_v3.bin")]
    )
    assert result.exit_code == 0, result.output
    (obj,) = lines(result.output)
    assert obj["message_id"] == 7 and obj["frame_number"] == 162734
    assert obj["timestamp"] == 1356.1166666666666
    (rb,) = obj["rigid_bodies"]  # type: ignore[misc]
    assert set(rb) >= {"id", "position", "quaternion", "mean_error", "tracking_valid"}
    assert rb["id"] == 2 and rb["tracking_valid"] is True
    assert rb["quaternion"] == pytest.approx([-0.05459423, 0.5099482, 0.04370357, -0.8573577])


def test_the_server_info_in_the_input_sets_the_rules() -> None:
    d = fixture_dir() / "natnet2"
    files = [str(d / f"frame-motive-1.5.0-00{k}.bin") for k in "012"]
    result = runner.invoke(mocap_app, ["decode", *files])
    assert result.exit_code == 0, result.output
    info, a, b = lines(result.output)
    assert info["message"] == "SERVERINFO" and info["natnet_version"] == [2, 5, 0, 0]
    assert (a["rules"], a["frame_number"], b["frame_number"]) == ("2.5", 92881, 92882)


def test_undecodable_packets_are_reported_and_exit_1(tmp_path: Path) -> None:
    junk = tmp_path / "junk.bin"
    junk.write_bytes(b"\x07\x00\x03\x00abc")
    frame = str(fixture_dir() / "natnet3/mocapframe_packet_v3.bin")
    result = runner.invoke(mocap_app, ["decode", str(junk), frame, "--natnet-version", "4.1"])
    assert result.exit_code == 1
    first, second = lines(result.output)
    assert first["message_id"] == 7 and "truncated" in str(first["error"])
    assert second["rules"] == "4.1" and "declares" in str(second["error"])


def test_bad_version_option() -> None:
    result = runner.invoke(mocap_app, ["decode", "x.bin", "--natnet-version", "three"])
    assert result.exit_code == 2


def udp_ip(payload: bytes, sport: int = 1511, dport: int = 1511) -> dpkt.ip.IP:
    udp = dpkt.udp.UDP(sport=sport, dport=dport, data=payload)
    udp.ulen = len(udp)
    ip = dpkt.ip.IP(
        src=socket.inet_aton("127.0.0.1"),
        dst=socket.inet_aton("127.0.0.1"),
        p=dpkt.ip.IP_PROTO_UDP,
        data=udp,
        id=77,
    )
    ip.len = len(ip)
    return ip


def fragments(ip: dpkt.ip.IP, size: int = 1480) -> list[dpkt.ip.IP]:
    body = bytes(ip.data)
    out = []
    for start in range(0, len(body), size):
        chunk = body[start : start + size]
        more = start + size < len(body)
        frag = dpkt.ip.IP(src=ip.src, dst=ip.dst, p=ip.p, id=ip.id, data=chunk)
        frag.mf = int(more)
        frag.offset = start // 8
        frag.len = len(frag)
        out.append(frag)
    return out


def big_frame() -> bytes:
    bodies = tuple(
        RigidBody(i, (0.1 * i, 0.2, 0.3), (0.0, 0.0, 0.0, 1.0), 0.0, 1) for i in range(120)
    )
    return encode_packet(FrameOfData(5, rigid_bodies=bodies, params=0), NatNetVersion(4, 1))


def write_capture(path: Path, ng: bool) -> list[bytes]:
    payloads = [
        (fixture_dir() / "natnet3/serverinfo_packet_v3.bin").read_bytes(),
        (fixture_dir() / "natnet3/mocapframe_packet_v3.bin").read_bytes(),
    ]
    with path.open("wb") as f:
        w = dpkt.pcapng.Writer(f) if ng else dpkt.pcap.Writer(f)
        for i, p in enumerate(payloads):
            eth = dpkt.ethernet.Ethernet(data=udp_ip(p), type=dpkt.ethernet.ETH_TYPE_IP)
            w.writepkt(bytes(eth), ts=1.0 + i)
        # Unrelated traffic on another port, and a frame split into IP fragments.
        w.writepkt(
            bytes(
                dpkt.ethernet.Ethernet(
                    data=udp_ip(b"dns?", 5353, 5353), type=dpkt.ethernet.ETH_TYPE_IP
                )
            ),
            ts=3.0,
        )
        big = big_frame()
        for frag in reversed(fragments(udp_ip(big))):  # out of order on purpose
            w.writepkt(
                bytes(dpkt.ethernet.Ethernet(data=frag, type=dpkt.ethernet.ETH_TYPE_IP)), ts=4.0
            )
    return [*payloads, big]


@pytest.mark.parametrize("ng", [False, True], ids=["pcap", "pcapng"])
def test_capture_payloads_are_filtered_and_reassembled(tmp_path: Path, ng: bool) -> None:
    path = tmp_path / ("cap.pcapng" if ng else "cap.pcap")
    expected = write_capture(path, ng)
    assert [d.payload for d in udp_payloads(path, port=1511)] == expected
    assert len(list(udp_payloads(path))) == 4


@pytest.mark.parametrize("ng", [False, True], ids=["pcap", "pcapng"])
def test_decode_pcap(tmp_path: Path, ng: bool) -> None:
    path = tmp_path / "cap.bin"
    write_capture(path, ng)
    result = runner.invoke(mocap_app, ["decode", "--pcap", "--port", "1511", str(path)])
    assert result.exit_code == 1  # the 4.1 frame does not decode with the server's 3.0 rules
    info, frame, big = lines(result.output)
    assert info["message"] == "SERVERINFO" and frame["frame_number"] == 162734
    assert frame["src"] == "127.0.0.1:1511" and frame["rules"] == "3.0"
    assert "error" in big
    result = runner.invoke(
        mocap_app, ["decode", "--pcap", "--port", "1511", str(path), "--natnet-version", "4.1"]
    )
    *_, big = lines(result.output)
    assert big["frame_number"] == 5 and len(big["rigid_bodies"]) == 120  # type: ignore[arg-type]


def motive_21_unrecognized_request() -> bytes:
    """A NAT_UNRECOGNIZED_REQUEST as a Motive 2.1 server sends it: 264 bytes after the header.

    The session's own bytes are not among the fixtures; this payload has their length and the
    shape of a sender block (name, app version, NatNet version).
    """
    payload = b"Motive".ljust(256, b"\0") + bytes([2, 1, 0, 0, 3, 0, 0, 0])
    return struct.pack("<HH", 100, len(payload)) + payload


def test_decode_a_motive_session_that_holds_an_unrecognized_request(tmp_path: Path) -> None:
    d = fixture_dir() / "natnet3"
    session = [
        (1510, (d / "serverinfo_packet_v3.bin").read_bytes()),
        (1510, (d / "modeldef_packet_v3.bin").read_bytes()),
        (1510, motive_21_unrecognized_request()),
        (1511, (d / "mocapframe_packet_v3.bin").read_bytes()),
        (1511, (d / "mocapframe_packet_occluded_v3.bin").read_bytes()),
    ]
    path = tmp_path / "motive-2.1-session.pcap"
    with path.open("wb") as f:
        w = dpkt.pcap.Writer(f)
        for i, (port, payload) in enumerate(session):
            eth = dpkt.ethernet.Ethernet(
                data=udp_ip(payload, port, 50000 + port), type=dpkt.ethernet.ETH_TYPE_IP
            )
            w.writepkt(bytes(eth), ts=1.0 + i)
    result = runner.invoke(mocap_app, ["decode", "--pcap", str(path)])
    assert result.exit_code == 0, result.output
    decoded = lines(result.output)
    assert [obj.get("error") for obj in decoded] == [None] * len(session)
    info, models, unrecognized, frame, occluded = decoded
    assert info["message"] == "SERVERINFO" and models["message"] == "MODELDEF"
    assert unrecognized["message"] == "UNRECOGNIZED_REQUEST"
    assert unrecognized["payload"] == session[2][1][4:].hex()
    assert (frame["frame_number"], occluded["frame_number"]) == (162734, 269007)
    assert frame["rules"] == "3.0"


def test_not_a_capture(tmp_path: Path) -> None:
    path = tmp_path / "x.pcap"
    path.write_bytes(b"definitely not a capture file")
    with pytest.raises(PcapError):
        list(udp_payloads(path))
    result = runner.invoke(mocap_app, ["decode", "--pcap", str(path)])
    assert result.exit_code == 2 and "not a pcap" in result.output


def test_bridge_check_resolves_the_settings(tmp_path: Path) -> None:
    import tomli_w

    from swarm.config import default_config

    cfg = tmp_path / "swarm.toml"
    cfg.write_text(tomli_w.dumps(default_config(3)))
    result = runner.invoke(
        mocap_app,
        [
            "--config",
            str(cfg),
            "--multicast",
            "239.255.42.99",
            "--interface",
            "10.0.0.5",
            "--natnet-version",
            "4.1",
            "--up-axis",
            "Z",
            "--check",
        ],
    )
    assert result.exit_code == 0, result.output
    out = json.loads(result.output)
    assert out["bodies"] == {"1": "tb3_1", "2": "tb3_2", "3": "tb3_3"}
    assert out["natnet_version"] == "4.1" and out["up_axis"] == "z"
    assert out["data"] == "239.255.42.99:1511"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ([], "--config is required"),
        (["--up-axis", "x"], "up axis"),
        (["--multicast", "10.0.0.1"], "not a multicast group"),
        (["--natnet-version", "x"], "expected MAJOR.MINOR"),
        (["--bus", "nope"], "bus profile"),
    ],
)
def test_bridge_option_errors(tmp_path: Path, args: list[str], message: str) -> None:
    import tomli_w

    from swarm.config import default_config

    cfg = tmp_path / "swarm.toml"
    cfg.write_text(tomli_w.dumps(default_config(2)))
    full = args if not args else ["--config", str(cfg), *args]
    result = runner.invoke(mocap_app, [*full, "--check"])
    assert result.exit_code == 2
    assert message in result.output
