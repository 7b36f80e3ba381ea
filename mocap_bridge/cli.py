"""`swarm mocap`: run the NatNet bridge; `swarm mocap decode`: print NatNet packets as JSON."""

from __future__ import annotations

import asyncio
import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated, Any

import typer

from mocap_bridge.natnet import NatNetDecodeError, NatNetVersion, ServerInfo, decode_packet
from swarm.bus._plaintext import require_secure
from swarm.process import BUS_HELP, DEFAULT_BUS, parse_bus, run_until_signal

FALLBACK_VERSION = NatNetVersion(3, 0)

mocap_app = typer.Typer(
    help="OptiTrack NatNet (2.5 to 4.x) into poses on the swarm's bus.",
    invoke_without_command=True,
    no_args_is_help=False,
)


def _version(text: str | None) -> NatNetVersion | None:
    if text is None:
        return None
    try:
        return NatNetVersion.parse(text)
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from None


@mocap_app.callback()
def mocap(
    ctx: typer.Context,
    config: Annotated[
        Path | None, typer.Option(help="The swarm file (robots' rigid_body_id).")
    ] = None,
    server: Annotated[str, typer.Option(help="The NatNet server (Motive) address.")] = "127.0.0.1",
    interface: Annotated[
        str, typer.Option(help="Local address facing the server: bind and multicast join.")
    ] = "127.0.0.1",
    multicast: Annotated[
        str | None,
        typer.Option(
            help="Multicast group to join (Motive's default 239.255.42.99); unicast if unset."
        ),
    ] = None,
    data_port: Annotated[int, typer.Option(help="NatNet data port.")] = 1511,
    command_port: Annotated[int, typer.Option(help="NatNet command port.")] = 1510,
    natnet_version: Annotated[
        str | None,
        typer.Option(help="Bitstream rules X.Y; default: the version the server reports."),
    ] = None,
    up_axis: Annotated[str, typer.Option(help="Motive's streaming up axis: y or z.")] = "y",
    bus: Annotated[str, typer.Option(help=BUS_HELP)] = DEFAULT_BUS,
    connect: Annotated[
        bool, typer.Option(help="Ask the server for its info (version, clock); keep-alive.")
    ] = True,
    source: Annotated[
        str, typer.Option(help="Name for status, liveliness and the frame key poses/NAME.")
    ] = "mocap",
    status_period: Annotated[float, typer.Option(help="Seconds between status messages.")] = 1.0,
    check: Annotated[bool, typer.Option(help="Validate the options and exit.")] = False,
    insecure: Annotated[
        bool, typer.Option(help="Accept a plain-text bus off loopback (no TLS).")
    ] = False,
) -> None:
    """Run the bridge until SIGINT/SIGTERM: NatNet frames in, poses/<source>, pose/<robot> out."""
    if ctx.invoked_subcommand is not None:
        return
    from mocap_bridge.axes import UpAxis
    from mocap_bridge.bridge import BridgeError, BridgeSettings, bodies_from_config, run_bridge
    from mocap_bridge.client import ClientSettings, membership_request
    from swarm.config import ConfigError, load_config

    if config is None:
        typer.echo("mocap: --config is required to run the bridge (or use a subcommand)", err=True)
        raise typer.Exit(2)
    try:
        cfg = load_config(config)
        bodies = bodies_from_config(cfg)
        axis = UpAxis.parse(up_axis)
        version = _version(natnet_version)
        profile = parse_bus(bus)
        require_secure(profile, insecure)
        if multicast is not None:
            membership_request(multicast, interface)
        if not 0 < status_period <= 60:
            raise ValueError("--status-period must be in (0, 60] seconds")
    except (ConfigError, ValueError, typer.BadParameter) as exc:
        typer.echo(f"mocap: {exc}", err=True)
        raise typer.Exit(2) from None
    client = ClientSettings(
        server=server,
        interface=interface,
        command_port=command_port,
        data_port=data_port,
        multicast_group=multicast,
        version=version,
        connect=connect,
    )
    settings = BridgeSettings(source=source, up_axis=axis, status_period_s=status_period)
    if check:
        typer.echo(
            json.dumps(
                {
                    "swarm": cfg.name,
                    "bodies": {str(k): v for k, v in sorted(bodies.items())},
                    "natnet_version": str(version) if version else "from server",
                    "up_axis": axis.value,
                    "data": f"{multicast or interface}:{data_port}",
                    "server": f"{server}:{command_port}" if connect else None,
                    # Frames from any other address are ignored and counted in status.
                    "accept_from": server,
                }
            )
        )
        return

    async def main(stop: asyncio.Event) -> None:
        await run_bridge(cfg, profile, client, settings, stop)

    try:
        run_until_signal(main)
    except OSError as exc:
        typer.echo(f"mocap: cannot open the NatNet sockets: {exc}", err=True)
        raise typer.Exit(1) from None
    except BridgeError as exc:
        typer.echo(f"mocap: {exc}", err=True)
        raise typer.Exit(1) from None


def _packets(
    files: list[Path], pcap: bool, port: int | None
) -> Iterator[tuple[dict[str, Any], bytes]]:
    if not pcap:
        for f in files:
            yield {"source": str(f)}, f.read_bytes()
        return
    from mocap_bridge.pcap import udp_payloads

    for f in files:
        for dgram in udp_payloads(f, port):
            where = {
                "source": str(f),
                "time": dgram.time,
                "src": f"{dgram.src}:{dgram.sport}",
                "dst": f"{dgram.dst}:{dgram.dport}",
            }
            yield where, dgram.payload


@mocap_app.command("decode")
def decode(
    files: Annotated[
        list[Path], typer.Argument(help="Raw NatNet datagrams, or captures with --pcap.")
    ],
    natnet_version: Annotated[
        str | None,
        typer.Option(
            help="Bitstream rules X.Y; default: from the server info in the input, else 3.0."
        ),
    ] = None,
    pcap: Annotated[
        bool, typer.Option(help="Read the UDP payloads of .pcap/.pcapng files.")
    ] = False,
    port: Annotated[
        int | None, typer.Option(help="With --pcap: only datagrams to or from this port.")
    ] = None,
) -> None:
    """Print one JSON object per packet; exit 1 if any packet did not decode."""
    from mocap_bridge.dump import to_json
    from mocap_bridge.pcap import PcapError

    forced = _version(natnet_version)
    reported: NatNetVersion | None = None
    failed = 0
    try:
        for where, data in _packets(files, pcap, port):
            version = forced or reported or FALLBACK_VERSION
            try:
                message = decode_packet(data, version)
            except NatNetDecodeError as exc:
                failed += 1
                mid = int.from_bytes(data[:2], "little") if len(data) >= 2 else None
                hint = "" if forced or reported else " (no server info seen: try --natnet-version)"
                out: dict[str, Any] = {
                    "message_id": mid,
                    "error": f"{exc}{hint}",
                    "length": len(data),
                }
            else:
                if isinstance(message, ServerInfo):
                    reported = message.version
                out = to_json(message)
            out["rules"] = str(version)  # the bitstream rules this packet was decoded with
            out.update(where)
            typer.echo(json.dumps(out, allow_nan=False))
    except (OSError, PcapError) as exc:
        typer.echo(f"mocap decode: {exc}", err=True)
        raise typer.Exit(2) from None
    if failed:
        typer.echo(f"mocap decode: {failed} packet(s) did not decode", err=True)
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    app.add_typer(mocap_app, name="mocap")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(mocap_app())
