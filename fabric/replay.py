"""`uav replay`'s loop: a recording's samples put back on the fabric, at their pace.

Each raw sample (:mod:`fabric.channels`) is put on its key with its payload and attachment
exactly as recorded, ``speed`` times as fast as it was recorded. Which samples:
:func:`fabric.channels.replayed` (telemetry, camera frames and products; acks and
commands only when asked).

A replay must not make an aircraft move, and must not mix a recorded flight with a live
one: agents acting on replayed telemetry would command the live vehicle. So a replay
refuses to start while a vehicle it would replay is online in the session's fleet (replay
into another ``--fleet``), and stops if one comes online.
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from fabric import channels, discovery, keys
from fabric.errors import FabricError, InvalidKeyError
from fabric.recording import Recorded, read_samples, recorded_keys

LEFT_OUT = {"cmd": "commands (--commands)", "ack": "acks (--acks)",
            "data": "products (--no-products)"}  # fmt: skip
MAX_PUBLISHERS = 4096  # keys replayed through a declared publisher; any more with plain puts


class ReplayError(FabricError):
    """A replay that cannot start or had to stop."""


@dataclass(frozen=True)
class ReplayOptions:
    speed: float = 1.0
    vehicles: Sequence[str] = ()
    commands: bool = False
    acks: bool = False
    products: bool = True


@dataclass
class ReplayReport:
    put: int = 0
    left_out: Counter[str] = field(default_factory=Counter)  # by reason
    recorded_s: float = 0.0  # from the first sample put to the last
    stopped: str = ""  # why it stopped early ("" when it played to the end)


def kind_of(key: str) -> str:
    try:
        return keys.parse_sample(key).kind
    except InvalidKeyError:
        return "unknown"


def vehicle_of(key: str) -> str:
    try:
        return keys.parse_sample(key).vehicle
    except InvalidKeyError:
        return ""


class Replayer:
    def __init__(
        self,
        session: zenoh.Session,
        path: Path,
        options: ReplayOptions,
        stop: threading.Event | None = None,
    ) -> None:
        if not options.speed > 0:
            raise ReplayError(f"--speed must be > 0, got {options.speed:g}")
        self.session = session
        self.path = path
        self.options = options
        self.report = ReplayReport()
        self.stop = stop or threading.Event()
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._replayed_vehicles: set[str] = set()
        self._directory: discovery.Directory | None = None
        self._checked = False

    def _wanted(self, sample: Recorded) -> bool:
        o = self.options
        if channels.replayed(sample.key, o.vehicles, commands=o.commands, acks=o.acks,
                             products=o.products):  # fmt: skip
            return True
        self.report.left_out[self._why_not(sample.key)] += 1
        return False

    def _why_not(self, key: str) -> str:
        if not channels.wanted(key, self.options.vehicles):
            return "of other vehicles"
        return LEFT_OUT.get(kind_of(key), "on keys the fabric does not define")

    def _refuse_live(self, online: Sequence[str]) -> None:
        live = sorted(set(online) & self._replayed_vehicles)
        if live:
            who = f"vehicle {live[0]} is" if len(live) == 1 else f"vehicles {', '.join(live)} are"
            raise ReplayError(
                f"{who} online in this fleet: replaying the recording here would mix a "
                "recorded flight with a live one (agents could act on it); replay into another "
                "--fleet, or leave them out with --vehicles"
            )

    def _on_presence(self, kind: str, name: str, online: bool) -> None:
        if kind == "vehicle" and online and name in self._replayed_vehicles:
            self.report.stopped = f"vehicle {name} came online: the replay stopped"
            self.stop.set()

    def check(self) -> None:
        """Refuse (:class:`ReplayError`) while a vehicle this replay would put is online."""
        self._replayed_vehicles = {v for v in self._vehicles() if v != keys.ALL}
        self._refuse_live(discovery.snapshot(self.session, agents=False)[0])
        self._checked = True

    def run(self, progress: Callable[[ReplayReport, int], None] | None = None) -> ReplayReport:
        """:meth:`check`, then replay to the end (or until ``stop``); ``progress(report,
        log_ns)`` about every second."""
        if not self._checked:
            self.check()
        self._directory = discovery.Directory(self.session, self._on_presence)
        try:
            self._play(progress)
        finally:
            self._directory.close()
            for pub in self._publishers.values():
                pub.undeclare()
            self._publishers.clear()
        return self.report

    def _vehicles(self) -> set[str]:
        """The vehicles whose samples this replay would put."""
        o = self.options
        return {vehicle_of(k) for k in recorded_keys(self.path)
                if channels.replayed(k, o.vehicles, commands=o.commands, acks=o.acks,
                                     products=o.products)}  # fmt: skip

    def _play(self, progress: Callable[[ReplayReport, int], None] | None) -> None:
        first_ns: int | None = None
        started = last_tick = time.monotonic()
        for sample in read_samples(self.path):
            if self.stop.is_set():
                break
            if not self._wanted(sample):
                continue
            if first_ns is None:
                first_ns = sample.log_ns
            offset_s = (sample.log_ns - first_ns) / 1e9
            wait_s = started + offset_s / self.options.speed - time.monotonic()
            if wait_s > 0 and self.stop.wait(wait_s):
                break
            self._put(sample)
            self.report.recorded_s = offset_s
            if progress is not None and time.monotonic() - last_tick >= 1.0:
                last_tick = time.monotonic()
                progress(self.report, sample.log_ns)

    def _put(self, sample: Recorded) -> None:
        pub = self._publishers.get(sample.key)
        if pub is None and len(self._publishers) < MAX_PUBLISHERS:
            # as recorded: nothing dropped on the way out (frames included)
            pub = self.session.declare_publisher(
                sample.key, congestion_control=zenoh.CongestionControl.BLOCK
            )
            self._publishers[sample.key] = pub
        if pub is None:
            self.session.put(sample.key, sample.payload, attachment=sample.attachment,
                             congestion_control=zenoh.CongestionControl.BLOCK)  # fmt: skip
        else:
            pub.put(sample.payload, attachment=sample.attachment)
        self.report.put += 1
