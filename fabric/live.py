"""The fabric live in Foxglove: a Foxglove WebSocket server (``foxglove-sdk``) carrying the
channels a recording would hold (:mod:`fabric.channels`). foxglove-sdk enters here only.

A channel is advertised when its first message arrives; the server sends a client only the
channels it subscribed to, so unwatched raw channels and frames cost no bandwidth.
"""

from __future__ import annotations

import foxglove

from fabric.channels import Channel, ChannelMessage
from fabric.errors import FabricError

SERVER_NAME = "uav-fabric"


class LiveError(FabricError):
    """A live view that cannot start."""


class FoxgloveSink:
    def __init__(self, host: str = "127.0.0.1", port: int = 8765) -> None:
        self._context = foxglove.Context()
        try:
            self._server = foxglove.start_server(
                name=SERVER_NAME, host=host, port=port, context=self._context
            )
        except RuntimeError as exc:
            raise LiveError(f"cannot serve Foxglove WebSocket on {host}:{port}: {exc}") from None
        self.host = host
        self._channels: dict[Channel, foxglove.Channel] = {}
        self.messages = 0

    @property
    def port(self) -> int:
        return int(self._server.port)

    @property
    def channel_count(self) -> int:
        return len(self._channels)

    def write(self, message: ChannelMessage) -> None:
        channel = self._channels.get(message.channel)
        if channel is None:
            c = message.channel
            schema = foxglove.Schema(name=c.schema_name, encoding=c.schema_encoding, data=c.schema)
            channel = foxglove.Channel(c.topic, schema=schema, message_encoding=c.message_encoding,
                                       context=self._context, metadata=c.metadata)  # fmt: skip
            self._channels[message.channel] = channel
        channel.log(message.data, log_time=message.log_ns)
        self.messages += 1

    def close(self) -> None:
        self._server.stop()
