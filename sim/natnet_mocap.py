"""A motion-capture emulator that speaks NatNet like Motive, over UDP on 127.0.0.1.

`NatNetEmitter` streams the sim world's floor poses as NatNet frames of a chosen bitstream
version, so that `swarm sim --mocap natnet` runs the real path: world, NatNet UDP, the
`swarm mocap` bridge, Zenoh, agents. Poses are encoded in Motive's convention for the chosen
up axis (Y-up by default: position (x, height, -y), a rotation of yaw about +y), the one the
bridge's default mapping inverts, so the bridge publishes back the world's (x, y, yaw).

Frames go to `data_addr`, which must be a loopback address. With a `command_port`, the
emitter also answers on 127.0.0.1:command_port as Motive does on 1510: NAT_CONNECT with its
server info (this version, the tick clock, the data port), NAT_REQUEST_MODELDEF with one
rigid-body description per body, NAT_ECHOREQUEST, "Bitstream" and "Bitstream,X.Y" requests
(which switch the version, as Motive does for unicast clients); keep-alives are accepted.
Requests are served, without threads, whenever a frame is sent or `serve_commands()` runs.

Time. `stamp` is the poses' source time (Unix seconds). A frame carries it three ways: the
NatNet timestamp (seconds since the emitter started), the 3.0+ tick stamps (mid-exposure and
data-received at `stamp`, transmit at send time, on a `clock_frequency` tick clock), and for
4.1+ the precision timestamp (Unix seconds and a 2^-32 fraction).

Usage::

    with NatNetEmitter("4.1", data_addr=("127.0.0.1", 1511), command_port=1510,
                       bodies={1: "tb3_1"}) as mocap:
        mocap.send_frame(frame_number, time.time(), {1: (x, y, yaw)})

`NatNetPoseOutput` adapts it to the world's pose output (robot names -> rigid-body ids from
the swarm file); `natnet_output_factory(...)` builds one for `World(output_factory=...)`.
"""

from __future__ import annotations

import ipaddress
import logging
import math
import socket
import time
from collections.abc import Callable, Collection, Mapping
from types import TracebackType

from mocap_bridge.axes import UpAxis, natnet_pose
from mocap_bridge.natnet import (
    ConnectionInfo,
    ConnectMessage,
    DiscoveryMessage,
    EchoRequest,
    EchoResponse,
    FrameOfData,
    Message,
    MessageId,
    ModelDefinitions,
    NatNetDecodeError,
    NatNetVersion,
    Request,
    RequestModelDefinitions,
    Response,
    RigidBody,
    RigidBodyDescription,
    ServerInfo,
    UnrecognizedRequest,
    decode_packet,
    encode_packet,
    peek_message_id,
)
from swarm.bus import Bus
from swarm.config import SwarmConfig
from swarm.protocol import Keys

log = logging.getLogger(__name__)

FloorPose3 = tuple[float, float, float]  # x, y, yaw
APP_VERSION = (3, 1, 0, 0)
MULTICAST_GROUP = "239.255.42.99"  # what Motive reports even to unicast clients
_KNOWN_IDS = {int(m) for m in MessageId}


def _require_loopback(host: str, what: str) -> None:
    try:
        ok = ipaddress.ip_address(host).is_loopback
    except ValueError:
        ok = False
    if not ok:
        raise ValueError(f"{what} {host!r}: the emulator only sends to loopback (127.0.0.1)")


class NatNetEmitter:
    def __init__(
        self,
        version: NatNetVersion | str = "3.0",
        data_addr: tuple[str, int] = ("127.0.0.1", 1511),
        command_port: int | None = None,
        bodies: Mapping[int, str] | None = None,
        up_axis: UpAxis = UpAxis.Y,
        height: float = 0.0,
        clock_frequency: int = 10_000_000,
        app_name: str = "swarm-sim",
        clock: Callable[[], float] = time.time,
    ) -> None:
        """`command_port`: None for no command channel, 0 for an ephemeral port."""
        self.version = NatNetVersion.parse(version) if isinstance(version, str) else version
        _require_loopback(data_addr[0], "data address")
        self.data_addr = data_addr
        self.bodies = dict(bodies or {})
        self.up_axis = up_axis
        self.height = height
        self.clock_frequency = clock_frequency
        self.app_name = app_name
        self.clock = clock
        self.started_at = clock()
        self.frames_sent = 0
        self.send_errors = 0
        self.requests = 0
        self.bad_requests = 0
        self._data: socket.socket | None = None  # opened on the first send
        self._command: socket.socket | None = None
        if command_port is not None:
            self._command = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._command.bind(("127.0.0.1", command_port))
            self._command.setblocking(False)

    # --- lifecycle

    @property
    def command_address(self) -> tuple[str, int] | None:
        if self._command is None:
            return None
        host, port = self._command.getsockname()[:2]
        return host, port

    def close(self) -> None:
        if self._data is not None:
            self._data.close()
            self._data = None
        if self._command is not None:
            self._command.close()
            self._command = None

    def __enter__(self) -> NatNetEmitter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # --- frames

    def ticks(self, t: float) -> int:
        return max(0, round(t * self.clock_frequency))

    def frame(
        self,
        frame_number: int,
        stamp: float,
        poses: Mapping[int, FloorPose3],
        untracked: Collection[int] = (),
    ) -> FrameOfData:
        """The NatNet frame for these floor poses, without sending it."""
        bodies = []
        for rb_id, (x, y, yaw) in poses.items():
            position, q = natnet_pose(x, y, yaw, self.height, self.up_axis)
            bodies.append(RigidBody(rb_id, position, q, 0.0002, 0 if rb_id in untracked else 1))
        now = self.clock()
        seconds = math.floor(stamp)
        fraction = min(int((stamp - seconds) * 2**32), 2**32 - 1)
        return FrameOfData(
            frame_number=frame_number,
            rigid_bodies=tuple(bodies),
            latency=max(0.0, now - stamp),
            timestamp=stamp - self.started_at,
            stamp_camera_mid_exposure=self.ticks(stamp),
            stamp_data_received=self.ticks(stamp),
            stamp_transmit=max(self.ticks(now), self.ticks(stamp)),
            precision_timestamp=(int(seconds) & 0xFFFFFFFF, fraction),
            params=0,
        )

    def send_frame(
        self,
        frame_number: int,
        stamp: float,
        poses: Mapping[int, FloorPose3],
        untracked: Collection[int] = (),
    ) -> bytes:
        """Send one frame: `poses` maps rigid-body ids to floor poses (x, y, yaw).

        Bodies in `untracked` are sent with the tracking-valid bit off. Returns the datagram.
        """
        self.serve_commands()
        packet = encode_packet(self.frame(frame_number, stamp, poses, untracked), self.version)
        self.send_raw(packet)
        self.frames_sent += 1
        return packet

    def send_raw(self, packet: bytes) -> None:
        """Send any datagram to the data address (tests use it to inject garbage)."""
        if self._data is None:
            self._data = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._data.bind(("127.0.0.1", 0))
            self._data.setblocking(False)  # never stall the world's tick on a full buffer
        try:
            self._data.sendto(packet, self.data_addr)
        except OSError as exc:  # nobody listening yet, buffer full: a lost frame, as on a LAN
            self.send_errors += 1
            log.debug("NatNet frame not sent: %s", exc)

    # --- command channel

    def server_info(self) -> ServerInfo:
        connection = (
            ConnectionInfo(self.clock_frequency, self.data_addr[1], False, MULTICAST_GROUP)
            if self.version >= NatNetVersion(3, 0)
            else None
        )
        return ServerInfo(self.app_name, APP_VERSION, self.version.as_tuple(), connection)

    def model_definitions(self) -> ModelDefinitions:
        return ModelDefinitions(
            tuple(RigidBodyDescription(name, rb_id) for rb_id, name in sorted(self.bodies.items()))
        )

    def serve_commands(self) -> int:
        """Answer every request waiting on the command port; return how many were read."""
        sock = self._command
        if sock is None:
            return 0
        served = 0
        while True:
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return served
            except OSError:  # an ICMP error from an earlier reply: the client went away
                continue
            served += 1
            reply = self.answer(data)
            if reply is not None:
                try:
                    sock.sendto(reply, addr)
                except OSError as exc:
                    self.send_errors += 1
                    log.debug("NatNet reply not sent: %s", exc)

    def answer(self, data: bytes) -> bytes | None:
        """The reply to one request datagram, or None (keep-alive, disconnect, garbage)."""
        self.requests += 1
        try:
            request = decode_packet(data, self.version)
        except NatNetDecodeError:
            self.bad_requests += 1
            mid = peek_message_id(data)
            if mid is not None and mid not in _KNOWN_IDS:
                return encode_packet(UnrecognizedRequest(), self.version)
            return None
        reply = self._reply(request)
        return None if reply is None else encode_packet(reply, self.version)

    def _reply(self, request: Message) -> Message | None:
        if isinstance(request, ConnectMessage | DiscoveryMessage):
            return self.server_info()
        if isinstance(request, RequestModelDefinitions):
            return self.model_definitions()
        if isinstance(request, EchoRequest):
            return EchoResponse(request.timestamp, self.ticks(self.clock()))
        if isinstance(request, Request):
            return self._command_reply(request.command)
        return None

    def _command_reply(self, command: str) -> Response:
        name, _, argument = command.partition(",")
        if name.strip().lower() != "bitstream":
            return Response(code=-1)  # Motive's other commands drive its UI: not emulated
        if not argument:
            return Response(text=f"Bitstream,{self.version.major}.{self.version.minor}")
        try:
            self.version = NatNetVersion.parse(argument)
        except ValueError:
            return Response(code=-1)
        return Response(code=0)


class NatNetPoseOutput:
    """The sim world's pose output, streamed as NatNet instead of published on the bus."""

    def __init__(self, config: SwarmConfig, emitter: NatNetEmitter) -> None:
        missing = [r.name for r in config.robots if r.rigid_body_id is None]
        if missing:
            raise ValueError(
                f"robots {missing} have no rigid_body_id: the NatNet path needs one per robot"
            )
        self.ids = {r.name: r.rigid_body_id for r in config.robots if r.rigid_body_id is not None}
        self.emitter = emitter
        emitter.bodies.update({rb_id: name for name, rb_id in self.ids.items()})

    def publish(self, frame: int, stamp: float, poses: Mapping[str, FloorPose3]) -> None:
        self.emitter.send_frame(
            frame, stamp, {self.ids[name]: pose for name, pose in poses.items() if name in self.ids}
        )

    def close(self) -> None:
        self.emitter.close()


def natnet_output_factory(
    config: SwarmConfig,
    version: NatNetVersion | str = "3.0",
    data_port: int = 1511,
    command_port: int | None = None,
    up_axis: UpAxis = UpAxis.Y,
) -> Callable[[Bus, Keys], NatNetPoseOutput]:
    """A `World(output_factory=...)` argument: frames to 127.0.0.1:data_port."""

    def make(bus: Bus, keys: Keys) -> NatNetPoseOutput:
        emitter = NatNetEmitter(version, ("127.0.0.1", data_port), command_port, up_axis=up_axis)
        return NatNetPoseOutput(config, emitter)

    return make
