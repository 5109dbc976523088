"""The vehicle core against the simulator core, in memory, under a fake clock.

The core's MAVLink goes to the sim's link 0 as bytes and back (``link_up = False`` drops
both ways, as a cut cable would); STATUSTEXTs arrive a step after the rest, as from
ArduPilot, which queues them behind its COMMAND_ACKs (``late_texts=False``: as the sim
sends them); a second client on link 1 (``gcs``) stands for a pilot
or ground station acting behind the agent's back. Every effect is recorded. The
ground station ``operator`` is a trusted source (``OPERATOR_KEY``): what it sends is
signed, as a real one's would be.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from typing import Any

import msgspec

from fabric import keys, messages, signing
from fabric.messages import Ack, Command
from vehicles import mavlink as mav
from vehicles.agent.commands import library  # noqa: F401  (registers the built-in commands)
from vehicles.agent.config import SourcePolicy, VehicleConfig
from vehicles.agent.core import AckPublish, Emit, Executed, MavOut, TelemetryOut, VehicleCore
from vehicles.agent.registry import REGISTRY, Registry
from vehicles.mavlink import MAV_COMP_ID_ONBOARD_COMPUTER, Codec
from vehicles.sim.config import VehicleConfig as SimConfig
from vehicles.sim.vehicle import SimVehicle

WALL0 = 1_700_000_000.0
OPERATOR_KEY = bytes(range(32))


def with_operator(config: VehicleConfig) -> VehicleConfig:
    """``config`` with ``operator`` a trusted ground station, unless it names its own."""
    if config.authority.sources:
        return config
    operator = SourcePolicy(key=OPERATOR_KEY.hex(), gcs=True)
    authority = msgspec.structs.replace(config.authority, sources={"operator": operator})
    return msgspec.structs.replace(config, authority=authority)


class Pair:
    def __init__(
        self,
        config: VehicleConfig | None = None,
        sim: SimConfig | None = None,
        dt: float = 0.02,
        registry: Registry = REGISTRY,
        late_texts: bool = True,
        grace_s: float = 0.0,
    ) -> None:
        """``grace_s``: the config's ``controller_loss.grace_s`` (0 here, so that the
        controller-loss tests see a liveliness loss count at once; the grace has its own)."""
        self.t = 0.0
        self.late_texts = late_texts  # STATUSTEXTs a step after the rest, as ArduPilot does
        self._held: list[Any] = []
        self.drop_heartbeats = 0  # lose the autopilot's next N heartbeats on the way
        self.dt = dt
        self.sim = SimVehicle(sim or SimConfig(sysid=1, ekf_delay_s=3.0), 0.0)
        config = with_operator(config or VehicleConfig(id="1", system_id=1, arm_wait_s=30.0))
        loss = msgspec.structs.replace(config.controller_loss, grace_s=grace_s)
        self.config = msgspec.structs.replace(config, controller_loss=loss)
        self.core = VehicleCore(self.config, 0.0, registry)
        self.signers = {
            name: signing.Signer(name, signing.decode_key(policy.key))
            for name, policy in self.config.authority.sources.items()
        }
        self.codec = Codec(self.sim.sysid, MAV_COMP_ID_ONBOARD_COMPUTER)
        self.link_up = True
        self.acks: list[Ack] = []
        self.published: list[AckPublish] = []
        self.to_autopilot: list[Any] = []
        self.gcs = Codec(mav.GCS_SYSTEM_ID, 190)
        self.telemetry: list[TelemetryOut] = []
        self.emits: list[Emit] = []
        self.executed: list[Executed] = []
        self.ids = itertools.count(1)
        self._to_core(self.sim.connect(0, 0.0))
        self.sim.connect(1, 0.0)

    def _to_core(self, sends: list[Any]) -> None:
        if not self.link_up:
            return
        msgs = []
        for s in sends:
            if s.link == 0:
                msgs += self.codec.parse(s.data)
        while self.drop_heartbeats and any(m.get_type() == "HEARTBEAT" for m in msgs):
            beat = next(m for m in msgs if m.get_type() == "HEARTBEAT")
            msgs.remove(beat)
            self.drop_heartbeats -= 1
        if self.late_texts:
            self._held += [m for m in msgs if m.get_type() == "STATUSTEXT"]
            msgs = [m for m in msgs if m.get_type() != "STATUSTEXT"]
        self._effects(self.core.handle_mavlink(msgs, self.t))

    def _effects(self, effects: list[Any]) -> None:
        for eff in effects:
            if isinstance(eff, MavOut):
                self.to_autopilot.append(eff.msg)
                if self.link_up:
                    self._to_core(self.sim.handle_bytes(0, self.codec.encode(eff.msg), self.t))
            elif isinstance(eff, AckPublish):
                self.acks.append(eff.ack)
                self.published.append(eff)
            elif isinstance(eff, TelemetryOut):
                self.telemetry.append(eff)
            elif isinstance(eff, Emit):
                self.emits.append(eff)
            elif isinstance(eff, Executed):
                self.executed.append(eff)

    def step(self) -> None:
        self.t += self.dt
        if self._held and self.link_up:
            held, self._held = self._held, []
            self._effects(self.core.handle_mavlink(held, self.t))
        self._to_core(self.sim.tick(self.t))
        self._effects(self.core.tick(self.t))

    def run_until(self, pred: Callable[[], bool], max_s: float) -> bool:
        end = self.t + max_s
        while self.t < end:
            if pred():
                return True
            self.step()
        return pred()

    def run(self, seconds: float) -> None:
        self.run_until(lambda: False, seconds)

    def send(
        self,
        name: str,
        args: dict[str, Any] | None = None,
        *,
        source: str = "agent",
        priority: int = 0,
        id: str | None = None,
        ttl_s: float | None = None,
        payload: bytes | None = None,
        signed: bool = True,
    ) -> str:
        """Send as ``source``; signed (``signed``) when it is one of the trusted ones."""
        cid = id or f"c{next(self.ids)}"
        if payload is None:
            cmd = Command(
                id=cid,
                source=source,
                args=args or {},
                priority=priority,
                ttl_s=ttl_s,
                issued_at=WALL0 + self.t if ttl_s else None,
            )
            payload = messages.encode(cmd)
        wall = WALL0 + self.t
        key_expr = keys.cmd(self.core.vehicle, name)
        signer = self.signers.get(source) if signed else None
        if signer is not None:  # as the client API sends it: the signature in front
            payload = signing.frame(signer.sign(key_expr, payload, wall), payload)
        self._effects(self.core.handle_command(name, payload, self.t, wall, key_expr))
        return cid

    def statuses(self, cid: str) -> list[str]:
        return [a.status for a in self.acks if a.id == cid]

    def terminal(self, cid: str) -> Ack | None:
        return next((a for a in self.acks if a.id == cid and a.terminal), None)

    def wait_terminal(self, cid: str, max_s: float) -> Ack:
        self.run_until(lambda: self.terminal(cid) is not None, max_s)
        ack = self.terminal(cid)
        assert ack is not None, f"no terminal ack for {cid}: {self.statuses(cid)}"
        return ack

    def command(
        self, name: str, args: dict[str, Any] | None = None, max_s: float = 120.0, **kw: Any
    ) -> Ack:
        return self.wait_terminal(self.send(name, args, **kw), max_s)

    # --- extras for the tests -------------------------------------------------------------

    def raw(self, name: str, payload: bytes) -> None:
        """Publish ``payload`` as is on ``uav/<id>/cmd/<name>``."""
        self._effects(self.core.handle_command(name, payload, self.t, WALL0 + self.t))

    def of(self, source: str) -> list[Ack]:
        return [a for a in self.acks if a.source == source]

    def issued(self, source: str) -> list[Ack]:
        """The commands of ``source`` that were answered, in order: each one's first ack
        (``queued`` only if it waited: see ``vehicles.agent.acks``)."""
        first: dict[str, Ack] = {}
        for a in self.of(source):
            first.setdefault(a.id, a)
        return list(first.values())

    def status(self) -> messages.Status:
        """The newest ``status`` telemetry sample."""
        sample = next(t.sample for t in reversed(self.telemetry) if t.topic == "status")
        assert isinstance(sample, messages.Status)
        return sample

    def pilot(self, name: str, **fields: Any) -> None:
        """A message from a ground station on the sim's link 1 (behind the agent's back)."""
        self.sim.handle_bytes(1, self.gcs.pack(name, **fields), self.t)

    def routed(self, name: str, **fields: Any) -> None:
        """A ground station's message through the agent's router: the core sees it
        (``handle_gcs``) and the autopilot gets it on the agent's own link 0."""
        frame = self.gcs.pack(name, **fields)
        self._effects(self.core.handle_gcs(Codec(0, 0).parse(frame), self.t))
        self._to_core(self.sim.handle_bytes(0, frame, self.t))

    def pilot_mode(self, mode: int) -> None:
        self.pilot("COMMAND_LONG", target_system=self.sim.sysid, target_component=1,
                   command=mav.MavCmd.DO_SET_MODE, param1=1, param2=mode)  # fmt: skip

    @property
    def alt(self) -> float:
        return -self.sim.airframe.true_ned[2]

    def airborne(self, alt_m: float = 10.0, **kw: Any) -> None:
        """Arm and take off (both done) from a fresh pair."""
        assert self.command("arm", **kw).status == "done"
        ack = self.command("takeoff", {"alt_m": alt_m}, **kw)
        assert ack.status == "done", ack


def check_lives(pair: Pair, final: bool) -> None:
    """Every command's acks so far are one life: refused (rejected, expired) on arrival
    until accepted, then queued, maybe executing, and one terminal ack, each shown only if
    it lasted beyond the turn it began in (an accepted command that ends in the turn it
    arrives shows its terminal ack alone); after the terminal nothing comes but refusals
    of other commands sent under the same id, and the terminal ack itself again (the same
    one, answering a re-send). ``final``: every accepted command has ended."""
    history: dict[tuple[str, str], list[str]] = {}
    seen_acks: set[int] = set()
    for ack in pair.acks:
        if id(ack) in seen_acks:
            continue  # answered again to a re-send: the same ack, not another life
        seen_acks.add(id(ack))
        history.setdefault((ack.source, ack.id), []).append(ack.status)
    for key, seen in history.items():
        lives = _lives(seen)
        assert all(life[-1] in messages.TERMINAL for life in lives[:-1]), (key, seen)
        accepted = [i for i, life in enumerate(lives) if life not in (["rejected"], ["expired"])]
        assert len(accepted) <= 1, (key, seen)  # one life per id: never run twice
        if accepted:
            assert all(life == ["rejected"] for life in lives[accepted[0] + 1 :]), (key, seen)
        if final:
            assert lives[-1][-1] in messages.TERMINAL, (key, seen)


def _lives(seen: list[str]) -> list[list[str]]:
    """``seen`` cut into lives: each ``queued``? ``executing``? then a terminal status."""
    lives: list[list[str]] = []
    i = 0
    while i < len(seen):
        life = []
        for state in ("queued", "executing"):
            if i < len(seen) and seen[i] == state:
                life.append(seen[i])
                i += 1
        if i < len(seen):
            assert seen[i] in messages.TERMINAL, seen
            life.append(seen[i])
            i += 1
        lives.append(life)
    return lives
