"""`swarm view`: the live page (aiohttp: static files and a WebSocket of snapshots) and,
optionally, the Foxglove WebSocket protocol (foxglove-sdk) with the recording's channels.

Read-only by construction: it opens the bus, subscribes and watches liveliness; it never
calls `put` or declares a token. The page gets the arena once and then a snapshot of the
swarm (observe.view_model) SNAPSHOT_HZ times a second; it keeps trails and the error plot
itself, and reconnects on its own if this server restarts.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from typing import Any

from aiohttp import WSMsgType, web

from observe.view_model import SwarmModel
from swarm.bus import BusProfile, open_bus
from swarm.config import SwarmConfig
from swarm.protocol import Keys

SNAPSHOT_HZ = 20.0
STATIC_FILES = {"/": ("index.html", "text/html"), "/view.js": ("view.js", "text/javascript")}


@dataclass(frozen=True)
class ViewOptions:
    config: SwarmConfig | None
    bus: BusProfile
    host: str = "127.0.0.1"
    port: int = 8080
    foxglove_port: int | None = None
    swarm: str | None = None


def _static(name: str) -> bytes:
    return resources.files("observe").joinpath("static", name).read_bytes()


class ViewApp:
    def __init__(self, model: SwarmModel) -> None:
        self.model = model
        self.clients: set[web.WebSocketResponse] = set()
        self.app = web.Application()
        for path, (name, media) in STATIC_FILES.items():
            self.app.router.add_get(path, self._file_handler(name, media))
        self.app.router.add_get("/ws", self.websocket)
        self.app.router.add_get("/state.json", self.state)

    def _file_handler(self, name: str, media: str) -> Callable[[web.Request], Any]:
        body = _static(name)

        async def handler(request: web.Request) -> web.Response:
            return web.Response(body=body, content_type=media)

        return handler

    def hello(self) -> dict[str, Any]:
        return {"type": "hello", "swarm": self.model.swarm, "arena": self.model.arena()}

    async def state(self, request: web.Request) -> web.Response:
        return web.json_response(self.model.snapshot(time.time()))

    async def websocket(self, request: web.Request) -> web.WebSocketResponse:
        ws = web.WebSocketResponse(heartbeat=5.0)
        await ws.prepare(request)
        await ws.send_str(json.dumps(self.hello()))
        self.clients.add(ws)
        try:
            async for msg in ws:  # the page sends nothing; this only waits for it to close
                if msg.type == WSMsgType.ERROR:
                    break
        finally:
            self.clients.discard(ws)
        return ws

    async def broadcast(self, stop: asyncio.Event) -> None:
        period = 1.0 / SNAPSHOT_HZ
        while not stop.is_set():
            if self.clients:
                text = json.dumps({"type": "snapshot", **self.model.snapshot(time.time())})
                for ws in list(self.clients):
                    with contextlib.suppress(ConnectionError, RuntimeError):
                        await ws.send_str(text)
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), timeout=period)


async def serve(
    opts: ViewOptions, stop: asyncio.Event, announce: Callable[[str], None] = print
) -> None:
    model = SwarmModel(swarm=opts.swarm or "default", config=opts.config)
    keys = Keys(model.swarm)
    view = ViewApp(model)
    runner = web.AppRunner(view.app, handle_signals=False)
    await runner.setup()
    site = web.TCPSite(runner, opts.host, opts.port)
    await site.start()
    server = getattr(site, "_server", None)
    sockets = getattr(server, "sockets", None) or []
    port = sockets[0].getsockname()[1] if sockets else opts.port
    foxglove_log = None
    foxglove_server = None
    bus = await open_bus(opts.bus)
    try:

        def on_sample(key: str, payload: bytes) -> None:
            model.on_sample(key, payload, time.time())
            if foxglove_log is not None:
                foxglove_log.add_sample(key, payload)

        def on_alive(key: str, alive: bool) -> None:
            model.on_alive(key, alive)
            if foxglove_log is not None:
                foxglove_log.add_liveliness(key, alive)

        if opts.foxglove_port is not None:
            foxglove_log, foxglove_server = _start_foxglove(opts, model)
            fox_port = foxglove_server.port
            announce(f"foxglove ws://{opts.host}:{fox_port}")
        bus.subscribe(f"{keys.root}/**", on_sample)
        bus.watch_liveliness(keys.alive("*"), on_alive)
        announce(f"view http://{opts.host}:{port}/")
        await view.broadcast(stop)
    finally:
        await bus.close()
        for ws in list(view.clients):
            await ws.close()
        await runner.cleanup()
        if foxglove_log is not None:
            foxglove_log.close()
        if foxglove_server is not None:
            foxglove_server.stop()


def _start_foxglove(opts: ViewOptions, model: SwarmModel) -> tuple[Any, Any]:
    """The Foxglove WebSocket server with the same channels as a recording."""
    import foxglove

    from observe.channels import Decoder
    from observe.recording import ChannelLog

    context = foxglove.Context()
    edges = opts.config.edges_by_name() if opts.config is not None else []
    log = ChannelLog(context, Decoder(edges=edges))
    server = foxglove.start_server(
        name=f"swarm {model.swarm}",
        host=opts.host,
        port=opts.foxglove_port,
        context=context,
    )
    return log, server
