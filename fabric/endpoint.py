"""The vehicle side of the fabric: commands in, acks, telemetry and state out.

A :class:`VehicleEndpoint` subscribes to ``uav/<id>/cmd/*`` (fleet puts on
``uav/*/cmd/<name>`` match it too), declares the vehicle's liveliness token, answers
state queries and publishes acks and telemetry. It knows nothing of MAVLink: the vehicle
agent (and the test responders) give it callbacks. The command callback runs on a zenoh
thread and must return quickly: by default a thread zenoh-python keeps for the
subscriber; with ``direct=True`` zenoh's network thread itself, which saves a thread
switch per command but holds up whatever arrives behind it, so such a callback must not
block (beyond a short lock) nor call zenoh (it hands its puts over to another thread).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

import zenoh

from fabric import discovery, keys, messages, signing
from fabric.errors import InvalidKeyError
from fabric.messages import Ack, Encoding, Telemetry, VehicleState

log = logging.getLogger(__name__)

# (key name, payload, monotonic now, the key expression it was put on, its attachment)
CommandCallback = Callable[[str, bytes, float, str, bytes | None], None]
StateProvider = Callable[[], VehicleState]
MAX_ACK_PUBLISHERS = 256  # sources answered through a cached publisher; older ones re-made


def delivery(
    callback: Callable[[zenoh.Sample], None], *, direct: bool
) -> zenoh.handlers.Callback[zenoh.Sample]:
    """A subscriber's handler: ``callback`` on zenoh's network thread (``direct``) or on
    the Python thread zenoh-python keeps for it (its default)."""
    return zenoh.handlers.Callback(callback, indirect=not direct)


def stamp_of(sample_ts: zenoh.Timestamp | None) -> float:
    """Unix seconds of a zenoh timestamp (0.0 when the sample had none)."""
    return sample_ts.get_time().timestamp() if sample_ts is not None else 0.0


class VehicleEndpoint:
    """Everything vehicle ``vehicle`` exposes on the fabric."""

    def __init__(
        self,
        session: zenoh.Session,
        vehicle: str,
        on_command: CommandCallback,
        state: StateProvider,
        *,
        sequence: bool = False,
        direct: bool = False,
    ) -> None:
        """``sequence``: attach a per-topic counter (8 bytes, little-endian) to every
        telemetry sample, so that benchmarks can count the lost ones. ``direct``: run
        ``on_command`` on zenoh's network thread (see the module's docstring)."""
        self.session = session
        self.vehicle = keys.validate_id(vehicle)
        self._on_command = on_command
        self._state = state
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._ack_publishers: dict[str, zenoh.Publisher] = {}  # by source
        self._rings: dict[str, signing.Keyring] = {}  # by fleet: the acks' signing states
        self._sequence: dict[str, int] | None = {} if sequence else None
        self._entities: list[Any] = [
            session.declare_subscriber(
                keys.cmd_subscription(vehicle), delivery(self._on_sample, direct=direct)
            ),
            session.declare_queryable(keys.state(vehicle), self._on_query),
            discovery.declare_vehicle(session, vehicle),
        ]

    def _on_sample(self, sample: zenoh.Sample) -> None:
        now = time.monotonic()
        key = str(sample.key_expr)
        name = key.rsplit("/", 1)[-1]
        attachment = sample.attachment
        signature = attachment.to_bytes() if attachment is not None else None
        self._on_command(name, sample.payload.to_bytes(), now, key, signature)

    def _on_query(self, query: zenoh.Query) -> None:
        query.reply(keys.state(self.vehicle), messages.encode(self._state()))

    def publish_ack(
        self,
        ack: Ack,
        encoding: Encoding = "msgpack",
        key: bytes | None = None,
        fleet: str = "default",
    ) -> None:
        """Publish ``ack``; with ``key`` (the secret of the source it answers), signed."""
        pub: zenoh.Publisher | _KeyPut | None = self._ack_publishers.get(ack.source)
        if pub is None:
            pub = self._ack_publisher(ack.source)
        payload = messages.encode(ack, encoding)
        if key is None:
            pub.put(payload)
            return
        ring = self._rings.get(fleet)
        if ring is None:
            ring = self._rings[fleet] = signing.Keyring(fleet)
        key_expr = str(pub.key_expr)
        pub.put(payload, attachment=signing.sign_ack(key, fleet, self.vehicle, key_expr, payload,
                                                     time.time(), ring))  # fmt: skip

    def _ack_publisher(self, source: str) -> zenoh.Publisher | _KeyPut:
        """A declared publisher per source (cheaper per put than a key string), for the
        first ``MAX_ACK_PUBLISHERS`` sources; any further one is answered with plain puts:
        declaring a publisher (and undeclaring an older one) costs ~0.5 ms, so a flood of
        invented source names would otherwise hold up everything else the loop publishes."""
        key = keys.ack(self.vehicle, source if keys.is_name(source) else "anonymous")
        if len(self._ack_publishers) >= MAX_ACK_PUBLISHERS:
            return _KeyPut(self.session, key)
        # acks must not be dropped under load (zenoh's default for puts is DROP)
        pub = self.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        self._ack_publishers[source] = pub
        return pub

    def publish_telemetry(self, topic: str, sample: Telemetry) -> None:
        pub = self._publishers.get(topic)
        if pub is None:
            pub = self.session.declare_publisher(keys.telemetry(self.vehicle, topic))
            self._publishers[topic] = pub
        ts = self.session.new_timestamp()
        sample.stamp_s = stamp_of(ts)
        if self._sequence is None:
            pub.put(messages.encode(sample), timestamp=ts)
            return
        seq = self._sequence[topic] = self._sequence.get(topic, 0) + 1
        pub.put(messages.encode(sample), timestamp=ts, attachment=seq.to_bytes(8, "little"))

    def close(self) -> None:
        for pub in [*self._publishers.values(), *self._ack_publishers.values()]:
            pub.undeclare()
        for entity in self._entities:
            try:
                entity.undeclare()
            except zenoh.ZError as exc:
                log.debug("undeclare: %s", exc)
        self._publishers.clear()
        self._ack_publishers.clear()
        self._entities.clear()


class _KeyPut:
    """A put on a key without a declared publisher (``put`` and ``key_expr`` like a
    publisher's)."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.session = session
        self.key_expr = key

    def put(self, payload: bytes, attachment: bytes | None = None) -> None:
        self.session.put(self.key_expr, payload, attachment=attachment,
                         congestion_control=zenoh.CongestionControl.BLOCK)  # fmt: skip


def key_name_is_canonical(name: str) -> bool:
    """A command key segment must be snake_case: ``ARM`` must not sneak past an ACL."""
    try:
        keys.validate_name(name, "command name")
    except InvalidKeyError:
        return False
    return True
