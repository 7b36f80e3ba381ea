"""UDP payloads out of a .pcap or .pcapng capture (for `swarm mocap decode --pcap`).

dpkt reads both file formats and the link, IP and UDP headers. What it does not do, and is
written here by hand, is IPv4 reassembly: a NatNet frame larger than the MTU (many rigid
bodies, labeled markers on) crosses the wire as IP fragments, and only the reassembled
datagram is a NatNet packet. Fragments are grouped by (source, destination, protocol, id)
and a datagram is complete when its pieces cover [0, end) with the last one flagged final.
"""

from __future__ import annotations

import socket
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import dpkt

PCAPNG_MAGIC = b"\x0a\x0d\x0d\x0a"
_RAW_IP = {12, 14, 101, 228}  # DLT_RAW's values across platforms, and LINKTYPE_IPV4
_MAX_PENDING = 256  # incomplete datagrams kept at once; older ones are given up


class PcapError(ValueError):
    """A file that is not a readable pcap/pcapng capture of a supported link type."""


@dataclass(frozen=True)
class UdpDatagram:
    time: float
    src: str
    sport: int
    dst: str
    dport: int
    payload: bytes


@dataclass
class _Pending:
    pieces: dict[int, bytes] = field(default_factory=dict)
    end: int | None = None


class _Reassembler:
    def __init__(self) -> None:
        self.pending: dict[tuple[bytes, bytes, int, int], _Pending] = {}

    def add(self, ip: Any) -> bytes | None:
        """The full IP payload once every fragment of this datagram has been seen."""
        more = bool(ip.mf)
        offset = int(ip.offset) * 8
        data = bytes(ip.data) if not isinstance(ip.data, bytes) else ip.data
        if not more and offset == 0:
            return data
        key = (ip.src, ip.dst, ip.p, ip.id)
        entry = self.pending.get(key)
        if entry is None:
            if len(self.pending) >= _MAX_PENDING:
                self.pending.pop(next(iter(self.pending)))
            entry = self.pending[key] = _Pending()
        entry.pieces[offset] = data
        if not more:
            entry.end = offset + len(data)
        if entry.end is None:
            return None
        out = bytearray()
        for start in sorted(entry.pieces):
            if start != len(out):
                return None  # a hole (or an overlap): wait for more
            out += entry.pieces[start]
        if len(out) != entry.end:
            return None
        del self.pending[key]
        return bytes(out)


def _reader(f: BinaryIO) -> Any:
    magic = f.read(4)
    f.seek(0)
    try:
        return dpkt.pcapng.Reader(f) if magic == PCAPNG_MAGIC else dpkt.pcap.Reader(f)
    except (ValueError, dpkt.dpkt.UnpackError) as exc:
        raise PcapError(f"not a pcap or pcapng capture: {exc}") from None


def _link_decoder(linktype: int) -> Any:
    if linktype == dpkt.pcap.DLT_EN10MB:
        return dpkt.ethernet.Ethernet
    if linktype == dpkt.pcap.DLT_LINUX_SLL:
        return dpkt.sll.SLL
    if linktype == 276:
        return dpkt.sll2.SLL2
    if linktype in (dpkt.pcap.DLT_NULL, dpkt.pcap.DLT_LOOP):
        return dpkt.loopback.Loopback
    if linktype in _RAW_IP:
        return dpkt.ip.IP
    raise PcapError(
        f"link type {linktype} is not supported (Ethernet, Linux SLL, loopback, raw IP)"
    )


def udp_payloads(path: str | Path, port: int | None = None) -> Iterator[UdpDatagram]:
    """Every IPv4 UDP datagram of a capture, reassembled, optionally only to/from `port`."""
    with open(path, "rb") as f:
        reader = _reader(f)
        link = _link_decoder(reader.datalink())
        frags = _Reassembler()
        try:
            for ts, raw in reader:
                try:
                    frame = link(raw)
                except (dpkt.dpkt.UnpackError, ValueError, IndexError):
                    continue  # a truncated capture record: skip it, keep reading
                ip = frame if isinstance(frame, dpkt.ip.IP) else getattr(frame, "data", None)
                if not isinstance(ip, dpkt.ip.IP) or ip.p != dpkt.ip.IP_PROTO_UDP:
                    continue
                whole = frags.add(ip)
                if whole is None or len(whole) < 8:
                    continue
                try:
                    udp = dpkt.udp.UDP(whole)
                except (dpkt.dpkt.UnpackError, ValueError):
                    continue
                if port is not None and port not in (udp.sport, udp.dport):
                    continue
                payload = bytes(udp.data)[: max(0, udp.ulen - 8)] if udp.ulen >= 8 else b""
                yield UdpDatagram(
                    float(ts),
                    socket.inet_ntoa(ip.src),
                    udp.sport,
                    socket.inet_ntoa(ip.dst),
                    udp.dport,
                    payload,
                )
        except (dpkt.dpkt.NeedData, dpkt.dpkt.UnpackError, ValueError) as exc:
            raise PcapError(f"{path}: capture ends in a damaged record: {exc}") from None
