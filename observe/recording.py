"""The MCAP file of a run: writing raw, liveliness and decoded channels, and reading them back.

The writer is foxglove-sdk's and the reader the `mcap` library's; this module only decides
channels and schemas (see observe.channels). The swarm file the recorder was given goes in
as an attachment (`swarm.toml`), so `swarm plot` knows the robots and rates without being
told again.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import foxglove
from mcap.reader import make_reader

from observe.channels import (
    DECODED,
    LIVELINESS,
    RAW,
    RAW_ENCODING,
    ROLE_KEY,
    Decoder,
    SchemaDef,
    decoded_schema,
    liveliness_schema,
    peek_kind,
    raw_schema,
)
from swarm.ticker import wall_time_ns

CONFIG_ATTACHMENT = "swarm.toml"


class ChannelLog:
    """Logs samples as raw, liveliness and decoded channels into a foxglove-sdk context.

    Whatever sinks the context has receive them: an MCAP file (McapRecording) or the
    Foxglove WebSocket server of `swarm view`, so both carry the same channels.
    """

    def __init__(self, context: foxglove.Context, decoder: Decoder | None = None) -> None:
        self.context = context
        self.decoder = decoder or Decoder()
        self._channels: dict[tuple[str, str], foxglove.Channel] = {}
        self.counts: dict[str, int] = {}
        self.closed = False

    def _channel(self, role: str, topic: str, encoding: str, schema: SchemaDef) -> foxglove.Channel:
        channel = self._channels.get((role, topic))
        if channel is None:
            channel = foxglove.Channel(
                topic,
                schema=foxglove.Schema(
                    name=schema.name, encoding=schema.encoding, data=schema.data
                ),
                message_encoding=encoding,
                context=self.context,
                metadata={ROLE_KEY: role},
            )
            self._channels[(role, topic)] = channel
        return channel

    def _log(self, channel: foxglove.Channel, topic: str, data: bytes, log_ns: int) -> None:
        channel.log(data, log_time=log_ns)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def add_sample(self, key: str, payload: bytes, log_ns: int | None = None) -> None:
        """One bus sample: raw as received, then whatever it decodes to."""
        if self.closed:
            return
        log_ns = wall_time_ns() if log_ns is None else log_ns
        channel = self._channels.get((RAW, key))
        if channel is None:
            channel = self._channel(RAW, key, RAW_ENCODING, raw_schema(peek_kind(payload)))
        self._log(channel, key, payload, log_ns)
        for d in self.decoder.decode(key, payload):
            decoded = self._channel(DECODED, d.topic, "json", decoded_schema(d.schema))
            self._log(decoded, d.topic, d.payload(), log_ns)

    def add_liveliness(self, key: str, alive: bool, log_ns: int | None = None) -> None:
        if self.closed:
            return
        log_ns = wall_time_ns() if log_ns is None else log_ns
        channel = self._channel(LIVELINESS, key, "json", liveliness_schema())
        self._log(channel, key, json.dumps({"alive": alive}).encode(), log_ns)

    def close(self) -> None:
        self.closed = True
        for channel in self._channels.values():
            channel.close()


class McapRecording(ChannelLog):
    """An MCAP file taking samples as they arrive (call `close` to write its index).

    foxglove-sdk's writer (Rust) does the chunking and compression: the recorder must keep
    up with every pose of a 120 Hz mocap on a loaded machine, and the pure-Python writer cost
    several times more per message.
    """

    def __init__(
        self,
        path: Path,
        decoder: Decoder | None = None,
        config_text: str | None = None,
        metadata: dict[str, str] | None = None,
    ) -> None:
        super().__init__(foxglove.Context(), decoder)
        self.path = path
        self._writer = foxglove.open_mcap(path, allow_overwrite=True, context=self.context)
        if config_text is not None:
            now = wall_time_ns()
            self._writer.attach(
                log_time=now,
                create_time=now,
                name=CONFIG_ATTACHMENT,
                media_type="application/toml",
                data=config_text.encode(),
            )
        if metadata:
            self._writer.write_metadata("swarm", metadata)

    def close(self) -> None:
        if not self.closed:
            super().close()
            self._writer.close()


@dataclass(frozen=True)
class RawEvent:
    """A raw sample (payload set) or a liveliness change (alive set), at its receive time."""

    log_ns: int
    key: str
    payload: bytes | None = None
    alive: bool | None = None


class RecordingError(ValueError):
    """A file that is not a readable swarm recording; the text says why."""


def read_config_text(path: Path) -> str | None:
    with path.open("rb") as f:
        reader = make_reader(f)
        for att in reader.iter_attachments():
            if att.name == CONFIG_ATTACHMENT:
                data: bytes = att.data
                return data.decode()
    return None


def iter_raw(
    path: Path, start_ns: int | None = None, end_ns: int | None = None
) -> Iterator[RawEvent]:
    """Raw samples and liveliness changes in the order they were recorded."""
    try:
        f = path.open("rb")
    except OSError as exc:
        raise RecordingError(f"{path}: {exc.strerror or exc}") from None
    with f:
        try:
            reader = make_reader(f)
            messages: Iterator[Any] = reader.iter_messages(
                starting_at=start_ns, ending_before=end_ns, log_time_order=False
            )
            for _, channel, message in messages:
                role = channel.metadata.get(ROLE_KEY)
                if role == RAW:
                    yield RawEvent(message.log_time, channel.topic, payload=message.data)
                elif role == LIVELINESS:
                    alive = bool(json.loads(message.data).get("alive"))
                    yield RawEvent(message.log_time, channel.topic, alive=alive)
        except RecordingError:
            raise
        except Exception as exc:  # the mcap reader raises its own and struct/zstd errors
            raise RecordingError(f"{path}: not a readable MCAP file ({exc})") from None


def time_range(path: Path) -> tuple[int, int]:
    """First and last log time (ns) of the recording, from its summary."""
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    if summary is None or summary.statistics is None:
        raise RecordingError(f"{path}: no summary (was the recording closed cleanly?)")
    return summary.statistics.message_start_time, summary.statistics.message_end_time
