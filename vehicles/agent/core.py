"""The vehicle agent's sans-IO core: commands and MAVLink in, acks, telemetry, MAVLink out.

Theory of operation. ``handle_command`` turns a payload from ``uav/<id>/cmd/<name>`` into
a validated request (decode, access list, registry, argument schema, safety limits, link
state — each refusal is a ``rejected`` ack naming the reason, counted in ``status``) and
gives it to the :class:`~vehicles.agent.executor.Executor`. The executor's ``Start`` effects
become :class:`~vehicles.agent.flow.FlowRunner` s driving the command's handler; MAVLink from
the autopilot updates the :class:`~vehicles.agent.model.AutopilotModel` and wakes the flows.
``tick`` does the timers: telemetry rates, our heartbeat, stream requests, link loss,
TTLs, and controller loss (hold, then RTL after ``controller_loss.rtl_after_s``), and
checks the :class:`~vehicles.agent.fence.Fence` on every new position (a breach: brake
and hold, then RTL).

The vehicle's own commands (hold, RTL) run under the reserved source ``vehicle``, which
no network command may claim, and outside the duplicate-id tables. The controlling
source is the one that last took motion control while airborne: it stays so after its
lease, until another takes over or the vehicle lands, and its loss is a controller loss
whenever it happens (after the lease, in GUIDED only: in AUTO the autopilot flies on).
Nothing here reads a clock: ``now`` (monotonic) and ``wall`` (unix) are passed in.
"""

from __future__ import annotations

import itertools
import logging
from collections import Counter, OrderedDict
from dataclasses import dataclass
from typing import Any

from fabric import keys, messages, signing
from fabric.errors import DecodeError, InvalidKeyError
from fabric.messages import Ack, Status, VehicleState
from vehicles import mavlink as mav
from vehicles.agent import acks, router, safety, stopping
from vehicles.agent.absence import SILENT, Absences
from vehicles.agent.commands.start import SHARED_KEY as MISSION_START
from vehicles.agent.config import SourcePolicy, VehicleConfig
from vehicles.agent.executor import (
    AckOut,
    Cancel,
    Controller,
    ControllerLost,
    Executor,
    ExecutorConfig,
    Request,
    TokenBucket,
)
from vehicles.agent.executor import Start as StartFlow
from vehicles.agent.fence import Fence, FenceParams
from vehicles.agent.flow import Context, Emit, FlowRunner
from vehicles.agent.model import LINK_TIMEOUT_S, AutopilotModel
from vehicles.agent.registry import REGISTRY, ArgumentError, Registry
from vehicles.agent.streams import StreamRequests

log = logging.getLogger(__name__)

INTERNAL_SOURCE = "vehicle"
INTERNAL_PRIORITY = 1_000  # above any network priority (0..255)
# refusals of who sent a command: counted even for a re-sent id (which gets no second ack)
AUTH_REFUSALS = frozenset({"signature", "unsigned", "replay"})
CLAIMED = "claimed:"  # prefixes the id of a refusal answered under the vehicle's own source
GCS_COMMANDER = ":gcs"  # the commander while a routed ground station flies (no source's name)


# Effects are plain slotted records: built several times per command, and a frozen
# dataclass costs four times as much to build (object.__setattr__ per field).


@dataclass(slots=True)
class MavOut:
    msg: Any


@dataclass(slots=True)
class AckPublish:
    ack: Ack
    encoding: messages.Encoding
    key: bytes | None = None  # sign with this (the secret of the source it answers)


@dataclass(slots=True)
class TelemetryOut:
    topic: str
    sample: messages.Telemetry


@dataclass(slots=True)
class Executed:
    """A command's handler wrote its first MAVLink message (for latency tracing)."""

    request: Request
    at: float


Effect = MavOut | AckPublish | TelemetryOut | Emit | Executed


class VehicleCore:
    def __init__(
        self,
        config: VehicleConfig,
        now: float,
        registry: Registry = REGISTRY,
        *,
        wall: float = 0.0,
        fleet: str = "default",
    ) -> None:
        """``wall``: the unix time now (signed commands stamped before it are refused: a
        restarted agent has forgotten which ones it took); ``fleet``: signed with."""
        self.vehicle = keys.validate_id(config.id)
        self.config = config
        self.registry = registry
        self.model = AutopilotModel(system_id=config.system_id)
        self.executor = Executor(_executor_config(config))
        self.fence = Fence(config.safety)
        self.fence_params = FenceParams(config.safety) if config.safety.autopilot_fence else None
        self._fence_checked = -1  # the model version the fence last saw
        self._fence_rtl = False  # a breach's hold is running: RTL once it is done
        self._internal_ids = itertools.count(1)
        rate = config.limits.unfamiliar_answers_per_s
        self._answers = TokenBucket(rate, 2 * rate)  # refusals to sources not seen lately
        self._unanswered_logged = 0
        self.rejected: Counter[str] = Counter()
        self.flows: dict[tuple[str, str], FlowRunner] = {}
        self._now = now
        self.shared: dict[str, Any] = {"state": lambda: self.state(self._now)}
        self.streams = StreamRequests(config.rates)
        self._auto_ids = itertools.count(1)
        self._out: list[Effect] = []
        self._acks_out = 0  # AckPublish effects in _out (one: nothing to coalesce)
        self._next_fast = now
        self._next_slow = now
        self._next_heartbeat = now
        self._last_status: tuple[Any, ...] = ()
        self._rtl_at: float | None = None
        self._lost_source = ""
        self._rtl_why = ""  # what the next internal RTL is for (logged)
        self._setpoint_at: dict[str, float] = {}
        self._model_version = 0  # counts the model's updates: a safety check stays valid
        self._fingerprint = 0  # of the payload being admitted (a re-send, or another command)
        self.conflict = ""  # another vehicle agent answers for our id: who (see fabric.presence)
        auth = config.authority
        self.fleet = fleet
        self._keys = {name: signing.decode_key(p.key) for name, p in auth.sources.items()}
        self._guard = signing.ReplayGuard(auth.window_s, floor_us=int(wall * 1e6))
        self._ring = signing.Keyring(fleet)
        # names nobody may use unsigned: the vehicle's own, ground stations, trusted sources
        self._reserved = {INTERNAL_SOURCE, *config.controller_loss.gcs_sources, *self._keys}
        self.closing = False  # the agent is stopping: no command is taken any more
        self.stop_action: stopping.StopAction | None = None
        self._stop_sent_at = 0.0
        self._started_wall = wall  # a command issued before it may have run in a former run
        # (fingerprint, terminal ack) of each (source, id) that ended, refusals on admission
        # included (one life per id): a re-send is answered with that ack, never run anew
        self._ended: OrderedDict[tuple[str, str], tuple[int, AckPublish]] = OrderedDict()
        self.absences = Absences(config.controller_loss.grace_s)  # tokens gone, and back
        self.resent_answers = 0  # terminal acks sent again to a re-send

    # --- commands ----------------------------------------------------------------------

    def handle_command(
        self,
        key_name: str,
        payload: bytes,
        now: float,
        wall: float,
        key_expr: str = "",
        attachment: bytes | None = None,
    ) -> list[Effect]:
        """A payload from ``uav/<id>/cmd/<key_name>`` (published on ``key_expr``: a fleet
        command's is ``uav/*/cmd/<name>``), signed in front of its payload (or in its
        put's ``attachment``)."""
        self._now = now
        if payload[:1] == signing.FRAMED:  # never a msgpack or JSON command's first byte
            try:
                attachment, payload = signing.unframe(payload)
            except signing.SignatureError as exc:
                self.rejected["signature"] += 1  # no source to answer: logged and counted
                log.warning("command on %s dropped: %s", key_name, exc)
                return self._drain()
        req = self._admit(key_name, payload, now, wall, key_expr, attachment)
        if req is not None:
            self._apply(self.executor.submit(req, now), now)
        return self._drain()

    def _answered_again(self, source: str, cmd_id: str) -> bool:
        """A re-send of a command that ended (or was refused) gets its terminal ack again,
        the same one, and nothing else: its sender missed it (a partition, a router
        restart), and the command's life is over."""
        ended = self._ended.get((source, cmd_id))
        if ended is None or ended[0] != self._fingerprint:
            return False
        self.executor.duplicates += 1
        if self._may_answer(source):
            self.resent_answers += 1
            self._out.append(ended[1])
            self._acks_out += 1
        return True

    def _reject(
        self,
        reason: str,
        counter: str,
        ident: tuple[str, str, str],
        name: str,
        key: bytes | None = None,
    ) -> None:
        source, cmd_id, enc = ident
        seen = self.executor.remembered(source, cmd_id)
        if seen is not None and (
            counter in AUTH_REFUSALS
            or seen[0] == self._fingerprint
            or self.executor.live(source, cmd_id)
        ):
            # a re-send of a command we have, an unproven sender using its id, or another
            # command under the id of one still running: answering would put a second
            # terminal ack on the first one's id (another command under the id of one that
            # ended, from a proven sender if any, is answered)
            if counter in AUTH_REFUSALS or seen[0] != self._fingerprint:
                self.rejected[counter] += 1
            else:
                self.executor.duplicates += 1
            return
        self.rejected[counter] += 1
        if not self._may_answer(source):
            return
        cmd_id = cmd_id or f"auto-{next(self._auto_ids)}"  # as an accepted one would get
        if source == INTERNAL_SOURCE:
            # answered where the claim points (the vehicle's own ack key), never under an id
            # of the vehicle's own commands: a watcher must not read it as theirs
            cmd_id = f"{CLAIMED}{cmd_id}"
            reason = f"{reason} (answered as {cmd_id!r})"
        ack = Ack(id=cmd_id, command=name, status="rejected", vehicle=self.vehicle,
                  source=source, detail=reason)  # fmt: skip
        out = AckPublish(ack, enc, key)  # type: ignore[arg-type]
        self._out.append(out)
        self._acks_out += 1
        if counter not in AUTH_REFUSALS and source != INTERNAL_SOURCE:
            # a re-send gets this refusal again: were it judged anew, it might run after
            # its sender was told it would not (an unproven sender's refusals are not
            # kept under the ids of the source it claims)
            self._remember_end((source, cmd_id), out, self._fingerprint)

    def _decode(self, key_name: str, payload: bytes) -> tuple[Any, Any] | None:
        """The decoded command and the registered spec of its key, or None (answered)."""
        if len(payload) > messages.MAX_PAYLOAD_BYTES:
            self.rejected["oversized"] += 1  # not even the source is read: counted only
            log.warning("command of %d bytes on %s dropped", len(payload), key_name)
            return None
        registered = self.registry.get(key_name)
        self._fingerprint = hash((key_name, payload))  # tells a re-send from another command
        try:
            if registered is None:  # registered names are snake_case already
                keys.validate_name(key_name, "command name")
        except InvalidKeyError as exc:
            reason = f"{messages.printable(str(exc))} (command names in keys are snake_case)"
            self._refuse_undecoded(reason, "key", payload, key_name)
            return None
        try:
            decoded = messages.decode_command(payload, key_name)
        except DecodeError as exc:
            self._refuse_undecoded(f"malformed command: {exc}", "decode", payload, key_name)
            return None
        return decoded, registered

    def _admit(
        self,
        key_name: str,
        payload: bytes,
        now: float,
        wall: float,
        key_expr: str = "",
        attachment: bytes | None = None,
    ) -> Request | None:
        if (found := self._decode(key_name, payload)) is None:
            return None
        decoded, registered = found
        cmd, name = decoded.command, decoded.name
        ident = (cmd.source, cmd.id or f"auto-{next(self._auto_ids)}", decoded.encoding)
        if reason := self._claims_internal(cmd.source):
            self._reject(reason, "reserved", ident, name)
            return None
        key_expr = key_expr or keys.cmd(self.vehicle, key_name)
        policy, refusal = self._authenticate(cmd.source, key_expr, payload, attachment, wall)
        if refusal:
            self._reject(refusal[1], refusal[0], ident, name)
            return None
        self.absences.heard(cmd.source)
        if self._answered_again(cmd.source, ident[1]):
            return None
        key = self._keys[cmd.source] if policy is not None else None
        if self.closing:
            self._reject("the vehicle agent is shutting down", "stopping", ident, name, key)
            return None
        if reason := self._access(cmd.source, name):
            self._reject(reason, "access", ident, name, key)
            return None
        if reason := self._authorise(policy, cmd, name):
            self._reject(reason, "authority", ident, name, key)
            return None
        spec = registered if registered is not None and registered.name == name else None
        spec = spec or self.registry.get(name)  # the key may carry a thesis alias
        if spec is None:
            known = ", ".join(self.registry.names())
            self._reject(f"unknown command {name!r}; known: {known}", "unknown", ident, name, key)
            return None
        try:
            args = self.registry.validate(spec, cmd.args)
        except ArgumentError as exc:
            self._reject(str(exc), "arguments", ident, name, key)
            return None
        if reason := safety.check(args, self.model, self.config.safety):
            self._reject(reason, "safety", ident, name, key)
            return None
        if spec.needs_link and not self.model.link_up:
            reason = f"autopilot link lost: nothing heard from it for {LINK_TIMEOUT_S:g} s"
            self._reject(reason, "link", ident, name, key)
            return None
        expires = None
        if cmd.ttl_s is not None:
            age = max(0.0, wall - cmd.issued_at) if cmd.issued_at is not None else 0.0
            expires = now + cmd.ttl_s - age
        if (expires is None or expires > now) and (
            reason := self._before_start(cmd.issued_at, wall)
        ):
            self._reject(reason, "before_start", ident, name, key)
            return None
        gcs = policy is not None and (policy.gcs or cmd.source in self._gcs_names)
        priority = self._priority(cmd.priority, spec.kind != "plain", gcs, now)
        meta: dict[str, Any] = {"checked": self._model_version, "fingerprint": self._fingerprint}
        if key is not None:
            meta["key"] = key
        if not cmd.id:
            meta["auto_id"] = True
        return Request(ident[1], cmd.source, name, args, priority, spec.kind,
                       decoded.encoding, now, expires, meta)  # fmt: skip

    def _before_start(self, issued_at: float | None, wall: float) -> str:
        """Why a command issued before this agent started is not run ("" when it may be):
        the agent's run before this one may have executed it (its ack lost), and a re-send
        must never run twice. A clock set back since the start turns the check off."""
        started = self._started_wall
        if issued_at is None or not issued_at < started <= wall:
            return ""
        return (f"issued {started - issued_at:.1f} s before this vehicle agent started: its "
                "run before may have executed it, and a command never runs twice (or the "
                "sender's clock is behind)")  # fmt: skip

    def _refuse_undecoded(self, reason: str, counter: str, payload: bytes, key_name: str) -> None:
        """A command that did not decode: answered when its source can be read, counted."""
        who = messages.salvage(payload)
        if who is None:
            self.rejected[counter] += 1  # no source to answer: logged and counted
            log.warning("unanswerable command on %s: %s", messages.printable(repr(key_name)),
                        reason)  # fmt: skip
            return
        if who.note:
            reason = f"{reason} ({who.note})"
        self._reject(reason, counter, (who.source, who.id, who.encoding), key_name)

    def _may_answer(self, source: str) -> bool:
        """Refusals to sources not seen lately are answered within a budget per second
        (a flood under invented names must not become a flood of acks, one key each)."""
        if self.executor.familiar(source) or self._answers.take(self._now):
            return True
        self.rejected["unanswered"] += 1
        if self.rejected["unanswered"] >= 2 * self._unanswered_logged:
            self._unanswered_logged = self.rejected["unanswered"]
            log.warning("%d refusals to sources not seen lately left unanswered (at most "
                        "%g answered per second)", self._unanswered_logged,
                        self._answers.rate)  # fmt: skip
        return False

    def answers_first(self, source: str) -> bool:
        """Whether acks to ``source`` go before a backlog of others' (the controlling
        source, and trusted ones: a flood of others must not delay them)."""
        return source == self.executor.commander or source in self.executor.trusted

    def _claims_internal(self, source: str) -> str:
        """Why ``source`` may not be claimed by any network command, signed or not ("" when
        it may): the vehicle's own (the authority reserves more names for signed ones)."""
        if source == INTERNAL_SOURCE:
            return (f"source {source!r} is reserved for the vehicle agent's own commands: "
                    "a network command may not use it")  # fmt: skip
        return ""

    def _priority(self, priority: int, motion: bool, gcs: bool, now: float) -> int:
        """An authenticated ground station may always take over from the vehicle's own
        hold or RTL (as a pilot can leave an ArduPilot failsafe by changing mode); nobody
        else can."""
        if motion and gcs:
            holder = self.executor.holder(now)
            if holder is not None and holder.source == INTERNAL_SOURCE:
                return INTERNAL_PRIORITY + 1
        return priority

    @property
    def _gcs_names(self) -> list[str]:
        return self.config.controller_loss.gcs_sources

    def _authenticate(
        self, source: str, key_expr: str, payload: bytes, attachment: bytes | None, wall: float
    ) -> tuple[SourcePolicy | None, tuple[str, str] | None]:
        """The trusted source's policy (None: an unsigned command, allowed), or the
        refusal (counter, reason)."""
        auth = self.config.authority
        if attachment is None:
            if source in self._reserved:
                return None, ("unsigned", f"source {source!r} is reserved: its commands "
                              "must be signed (a ground station or a trusted source)")  # fmt: skip
            if not auth.anonymous:
                return None, ("unsigned", "unsigned command: this vehicle accepts only "
                              "commands signed by its trusted sources")  # fmt: skip
            return None, None
        ts_us, reason = self._ring.check(self._keys, source, signing.COMMAND, key_expr,
                                         attachment, payload)  # fmt: skip
        if reason:
            return None, ("signature", reason)
        if reason := self._guard.check(source, ts_us, wall):
            return None, ("replay", reason)
        self._guard.accept(source, ts_us)
        return auth.sources[source], None

    def _authorise(self, policy: SourcePolicy | None, cmd: messages.Command, name: str) -> str:
        """What the authority allows this source (trusted, or unsigned) to send."""
        auth = self.config.authority
        allowed = policy.commands if policy is not None else auth.anonymous_commands
        cap = policy.priority_max if policy is not None else auth.anonymous_priority_max
        who = f"source {cmd.source!r}" if policy is not None else "an unsigned source"
        if (
            "*" not in allowed
            and name not in allowed
            and messages.canonical_command(name) not in allowed
        ):
            return f"{who} may not send {name!r}"
        if cmd.priority > cap:
            return f"priority {cmd.priority} is above the cap of {who} ({cap})"
        return ""

    def _access(self, source: str, name: str) -> str:
        acl = self.config.access
        if acl.sources and source not in acl.sources:
            return f"source {source!r} is not allowed to command this vehicle"
        allowed = acl.commands.get(source)
        if allowed is not None and "*" not in allowed and name not in allowed:
            return f"source {source!r} may not send {name!r}"
        return ""

    def submit_internal(self, name: str, now: float) -> None:
        """The vehicle's own command: its source is reserved, its ids are no network
        command's business (no duplicate table), its priority above any network one."""
        spec = self.registry.get(name)
        assert spec is not None
        req = Request(f"{name}-{next(self._internal_ids)}", INTERNAL_SOURCE, name,
                      self.registry.validate(spec, {}), INTERNAL_PRIORITY, spec.kind,
                      meta={"internal": True})  # fmt: skip
        self._apply(self.executor.submit(req, now), now)

    # --- executor and flows ------------------------------------------------------------

    def _apply(self, effects: list[Any], now: float) -> None:
        cancelled: Request | None = None
        for eff in effects:
            if isinstance(eff, AckOut):
                self._ack(eff)
            elif isinstance(eff, StartFlow):
                self._start(eff.request, now)
            elif isinstance(eff, Cancel):
                runner = self.flows.pop((eff.request.source, eff.request.id), None)
                if runner is not None:
                    runner.cancel("cancelled")
                cancelled = eff.request
            elif isinstance(eff, ControllerLost):
                self._controller_lost(eff.source, eff.reason, now, cancelled, eff.leased)

    def _ack(self, eff: AckOut) -> None:
        req = eff.request
        if eff.status == "rejected" and not self._may_answer(req.source):
            return
        if req.kind == "setpoint" and eff.status == "queued":
            # only the controller's stream is watched: one entry, whatever the sources
            self._setpoint_at = {req.source: req.received_at}
        if self._fence_rtl and req.source == INTERNAL_SOURCE and req.name == "hold":
            self._fence_hold_ended(eff.status)
        ack = Ack(id=req.id, command=req.name, status=eff.status, vehicle=self.vehicle,
                  source=req.source, detail=eff.detail, result=eff.result)  # fmt: skip
        out = AckPublish(ack, req.encoding, req.meta.get("key"))  # type: ignore[arg-type]
        self._out.append(out)
        self._acks_out += 1
        if ack.terminal and not req.meta.get("internal") and not req.meta.get("auto_id"):
            self._remember_end((req.source, req.id), out, req.meta.get("fingerprint", 0))

    def _remember_end(self, ident: tuple[str, str], out: AckPublish, fingerprint: int) -> None:
        """The first terminal ack of ``ident`` (its only life), kept for re-sends."""
        if ident in self._ended:
            return  # a later refusal of another command under that id is not its answer
        self._ended[ident] = (fingerprint, out)
        if len(self._ended) > self.config.limits.remember_shared_ids:
            self._ended.popitem(last=False)

    def _start(self, req: Request, now: float) -> None:
        spec = self.registry.get(req.name)
        assert spec is not None
        recheck = req.meta.get("checked") != self._model_version
        if recheck and (reason := safety.check(req.args, self.model, self.config.safety)):
            # checked on admission against where the copter was then; it may have moved
            # or turned since (queued behind other commands)
            self._apply(self.executor.finish(req.source, req.id, False, reason, None, now), now)
            return
        ctx = Context(self.model, self.model.system_id, now, self.config, self.shared, req.source,
                      req.id)  # fmt: skip
        outbox: list[Any] = []
        emits: list[Emit] = []
        runner = FlowRunner(ctx, spec.handler(ctx, req.args), outbox, emits)
        self.flows[(req.source, req.id)] = runner
        runner.start(now)
        self._collect(req, runner, now)

    def _collect(self, req: Request, runner: FlowRunner, now: float) -> None:
        if runner.outbox:
            if runner.first_write_at is not None and not req.meta.get("executed"):
                req.meta["executed"] = True
                self._out.append(Executed(req, runner.first_write_at))
            self._out.extend(MavOut(m) for m in runner.outbox)
            runner.outbox.clear()
        self._out.extend(runner.emits)
        runner.emits.clear()
        if runner.outcome is not None:
            self.flows.pop((req.source, req.id), None)
            o = runner.outcome
            self._apply(
                self.executor.finish(req.source, req.id, o.ok, o.detail, o.result, now), now
            )

    def _poll_flows(self, now: float, msg: Any = None) -> None:
        if not self.flows:
            return
        for key, runner in list(self.flows.items()):
            req = self.executor.running.get(key[0])
            if req is None or req.id != key[1] or self.flows.get(key) is not runner:
                continue  # ended meanwhile (one flow's end can preempt another's)
            if msg is not None:
                runner.on_message(msg, now)
            else:
                runner.poll(now)
            self._collect(req, runner, now)

    # --- MAVLink -----------------------------------------------------------------------

    def handle_mavlink(self, msgs: list[Any], now: float) -> list[Effect]:
        """Messages parsed from the autopilot link (other systems' are ignored)."""
        self._now = now
        for msg in msgs:
            if not self._from_autopilot(msg):
                continue
            was_up = self.model.link_up
            self.model.apply(msg, now)
            self._model_version += 1
            kind = msg.get_type()
            if kind == "HEARTBEAT":
                self.model.check_link(now)
                if not was_up:
                    log.info("autopilot link up (system %d)", self.model.system_id)
                    self.streams.reset()
                    if self.fence_params is not None:
                        self.fence_params.reset()
            elif kind == "PARAM_VALUE" and self.fence_params is not None:
                self.fence_params.on_value(msg)
            self._poll_flows(now, msg)
        return self._drain()

    def _from_autopilot(self, msg: Any) -> bool:
        if msg.get_type() == "HEARTBEAT":
            if msg.autopilot == mav.MAV_AUTOPILOT_INVALID or msg.get_srcComponent() != 1:
                return False  # a GCS, a companion computer, a camera
            if self.model.system_id == 0:
                self.model.system_id = msg.get_srcSystem()
        return self.model.system_id != 0 and msg.get_srcSystem() == self.model.system_id

    def handle_gcs(self, msgs: list[Any], now: float) -> list[Effect]:
        """Messages a ground station sent the autopilot through the agent's router: its
        mode changes and motion commands take motion control from every agent (a ground
        station is the pilot in command), the running commands failing with the reason."""
        self._now = now
        for msg in msgs:
            reason = router.takeover(msg, self.model.system_id)
            if reason:
                self._apply(self.executor.cancel_all("failed", reason, motion_only=True), now)
                self.executor.controller = None
                # the ground station flies it now: no agent's loss, nor a pending RTL, nor
                # the fence's action, goes over its head until an agent takes control
                self.executor.commander = GCS_COMMANDER
                self._rtl_at = None
        return self._drain()

    def handle_link_down(self, now: float) -> list[Effect]:
        """The transport itself failed (socket closed, serial unplugged)."""
        self.model.heartbeat_at = self.model.heard_at = None
        self._model_version += 1
        return self.tick(now)

    # --- timers ------------------------------------------------------------------------

    def tick(self, now: float) -> list[Effect]:
        self._now = now
        if self.model.check_link(now) and not self.model.link_up:
            log.warning("autopilot link lost")
            ended = self.executor.cancel_all("failed", "autopilot link lost")
            if any(isinstance(e, AckOut) and e.request.source == INTERNAL_SOURCE
                   and e.request.name == "rtl" for e in ended):  # fmt: skip
                self._rtl_at = now  # the controller-loss RTL was cut short: again when back
            self._apply(ended, now)
            self.flows.clear()
        self._apply(self.executor.tick(now), now)
        self._poll_flows(now)
        self._check_fence(now)
        for name, why in self.absences.due(now):
            self._agent_lost(name, why, now)
        self._controller_timers(now)
        self._periodic(now)
        return self._drain()

    # --- the fence -----------------------------------------------------------------------

    def _check_fence(self, now: float) -> None:
        if self._fence_checked == self._model_version or not self.model.link_up:
            return
        self._fence_checked = self._model_version
        if reason := self.fence.check(self.model):
            self._fence_breach(reason, now)

    def _fence_breach(self, reason: str, now: float) -> None:
        """As ArduPilot's fence: whoever flies it loses control; brake and hold; RTL."""
        holder = self.executor.holder(now)
        running = self.executor.running.get(INTERNAL_SOURCE)
        if self.model.custom_mode in (mav.CopterMode.RTL, mav.CopterMode.LAND) or (
            running is not None and running.name in ("rtl", "land")
        ):
            log.warning("fence breach: %s (already returning or landing)", reason)
            return
        if holder is not None and holder.priority > INTERNAL_PRIORITY:
            log.warning("fence breach: %s (left to ground station %s, which flies it)",
                        reason, holder.source)  # fmt: skip
            return
        if holder is None and self.executor.commander == GCS_COMMANDER:
            log.warning("fence breach: %s (left to the ground station that flies it)", reason)
            return
        log.warning("fence breach: %s: brake and hold, then RTL", reason)
        if holder is not None and holder.source != INTERNAL_SOURCE:
            self._apply(self.executor.revoke(holder.source, now, f"fence breach: {reason}"), now)
        self._rtl_why = f"fence breach ({reason})"
        self._fence_rtl = True
        self.submit_internal("hold", now)

    def _fence_hold_ended(self, status: str) -> None:
        """The breach's hold ended: RTL, unless someone took over (it was superseded)."""
        if status in messages.TERMINAL:
            self._fence_rtl = False
            if status != "superseded":
                self._rtl_at = self._now  # the next tick, after the hold's flow is gone

    def _controller_timers(self, now: float) -> None:
        holder = self.executor.holder(now)
        cl = self.config.controller_loss
        on_ground = self.model.landed and not self.model.armed
        if holder is not None and on_ground and holder.source not in self.executor.running:
            self.executor.controller = None  # on the ground, disarmed: nobody flies it
            holder = None
        if on_ground and holder is None:
            self.executor.commander = ""  # nobody to lose: the next to command motion is
        if (
            holder is not None
            and holder.last_name == "set_velocity"
            and holder.source != INTERNAL_SOURCE
        ):
            last = self._setpoint_at.get(holder.source, now)
            if now - last > cl.stream_timeout_s:
                reason = f"{holder.source}'s velocity stream stopped"
                self._apply(self.executor.source_gone(holder.source, now, reason), now)
        if self._rtl_at is not None:
            self._rtl_timer(self.executor.holder(now), now)  # after the checks above

    def _rtl_timer(self, holder: Controller | None, now: float) -> None:
        """The RTL that follows a controller loss, unless someone took over meanwhile: a
        source in control again (the lost one back, or another), or a pilot or ground
        station that changed the mode the hold left (GUIDED) to anything but RTL."""
        assert self._rtl_at is not None
        taken = holder is not None and holder.source != INTERNAL_SOURCE
        piloted = self.model.custom_mode not in (mav.CopterMode.GUIDED, mav.CopterMode.RTL)
        if taken or self.model.landed:
            self._rtl_at = None
        elif now >= self._rtl_at and self.model.link_up:  # else once it is back
            self._rtl_at = None
            if piloted and not self._internal_running():
                log.warning("RTL after losing %s skipped: the mode was changed to %s",
                            self._lost_source, self.model.mode)  # fmt: skip
                return
            log.warning("%s: RTL", self._rtl_why or f"controller {self._lost_source} lost")
            self.submit_internal("rtl", now)

    def _internal_running(self) -> bool:
        return INTERNAL_SOURCE in self.executor.running or bool(
            self.executor.queues.get(INTERNAL_SOURCE)
        )

    def _controller_lost(
        self,
        source: str,
        reason: str,
        now: float,
        cancelled: Request | None = None,
        leased: bool = True,
    ) -> None:
        if self.model.landed:
            return
        if carry := self._carried_on(source, cancelled):
            log.warning("%s during a return or landing: the vehicle flies its %s on", reason, carry)
            self._lost_source = source
            self.submit_internal(carry, now)
            return
        if not leased and self.model.custom_mode != mav.CopterMode.GUIDED:
            log.info("%s; the autopilot flies on in %s", reason, self.model.mode)
            return
        log.warning("%s: hold", reason)
        self._lost_source = source
        self._rtl_why = f"controller {source} did not return"
        self.submit_internal("hold", now)
        cl = self.config.controller_loss
        gcs = source in cl.gcs_sources or (
            source in self.config.authority.sources and self.config.authority.sources[source].gcs
        )
        if not gcs and cl.rtl_after_s > 0:
            self._rtl_at = now + cl.rtl_after_s

    def _carried_on(self, source: str, cancelled: Request | None) -> str:
        """The rtl or land under way when its source vanished (an agent's last command as
        it stops, or the autopilot already in RTL or LAND): the vehicle carries it on as
        its own, with no hold first, since it needs no one to steer it ("" otherwise)."""
        name = cancelled.name if cancelled is not None and cancelled.source == source else ""
        if name in _CARRIED_MODES.values():
            return name
        return _CARRIED_MODES.get(self.model.custom_mode, "")

    def handle_conflict(self, text: str, now: float) -> list[Effect]:
        """Another vehicle agent answers for this vehicle (``text`` says who), or no longer
        (``text`` empty): the status says so at once."""
        self._now = now
        self.conflict = text
        return self._drain()

    def handle_agent(self, name: str, online: bool, now: float) -> list[Effect]:
        """Liveliness of ``agents/<name>/alive`` changed. A loss counts after
        ``controller_loss.grace_s`` (as ArduPilot's FS_GCS_TIMEOUT): a router restart or a
        short partition drops every token at once, and they come back within a second."""
        self._now = now
        if online:
            holder = self.executor.holder(now)
            in_charge = self.executor.commander == name or (
                holder is not None and holder.source == name
            )
            self.absences.back(name, now, in_charge)
        elif self.absences.lost(name, now):
            self._apply(self.executor.source_gone(name, now), now)
        return self._drain()

    def _agent_lost(self, name: str, why: str, now: float) -> None:
        """``name``'s loss counts now (``vehicles.agent.absence``): gone, or back silent."""
        grace = self.config.controller_loss.grace_s
        leased = self.executor.holder(now)
        if leased is not None and leased.source == name:
            who = f"{name} holding motion control"
        else:
            who = f"{name}, in control since its last motion command,"
        if why == SILENT:
            reason = f"{who} came back but sent nothing for {grace:g} s (a restarted agent?)"
        else:
            reason = f"{who} went offline ({grace:g} s ago)"
        self._apply(self.executor.source_gone(name, now, reason), now)

    def handle_stop(self, now: float) -> list[Effect]:
        """The agent is stopping: no command is taken from now on, every command ends,
        and an airborne copter gets the configured safe action (``vehicles.agent.stopping``);
        ``stop_settled`` tells when the autopilot has shown it."""
        self._now = now
        self.closing = True
        self._rtl_at = None
        self._apply(self.executor.cancel_all("failed", "the vehicle agent is shutting down"), now)
        self.flows.clear()
        self.executor.controller = None
        action = stopping.safe_action(self.model, self.config.on_stop)
        if isinstance(action, str):
            log.info("stopping: %s", action)
        else:
            log.warning("stopping while %s: %s", action.why, action.command)
            self.stop_action, self._stop_sent_at = action, now
            self.submit_internal(action.command, now)
        return self._drain()

    def stop_settled(self) -> bool:
        """Nothing left to wait for before exiting: no action, its mode shown, or no link."""
        action = self.stop_action
        if action is None or not self.model.link_up:
            return True
        return stopping.confirmed(self.model, action, self._stop_sent_at)

    def _periodic(self, now: float) -> None:
        if now >= self._next_heartbeat:
            self._next_heartbeat = _next_slot(self._next_heartbeat, 1.0, now)
            if self.model.system_id:
                self._out.append(MavOut(mav.message(
                    "HEARTBEAT", type=mav.MAV_TYPE_ONBOARD_CONTROLLER,
                    autopilot=mav.MAV_AUTOPILOT_INVALID, base_mode=0, custom_mode=0,
                    system_status=mav.MavState.ACTIVE, mavlink_version=3,
                )))  # fmt: skip
        if self.model.link_up:
            self._out.extend(MavOut(m) for m in self.streams.due(self.model, now))
            if self.fence_params is not None:
                self._out.extend(MavOut(m) for m in self.fence_params.due(self.model, now))
        if now >= self._next_fast:
            self._next_fast = _next_slot(self._next_fast, 1.0 / self.config.rates.fast_hz, now)
            if self.model.position_at is not None:
                self._out += [TelemetryOut("position", self.model.position()),
                              TelemetryOut("attitude", self.model.attitude()),
                              TelemetryOut("velocity", self.model.velocity())]  # fmt: skip
        m = self.model
        holder = self.executor.holder(now)
        # what a status sample is published early for; the sample itself is built only then
        key = (m.custom_mode, m.armed, m.link_up, m.landed, holder.source if holder else "",
               self.conflict, self.shared.get(MISSION_START))  # fmt: skip
        if now >= self._next_slow or key != self._last_status:
            period = 1.0 / self.config.rates.slow_hz
            self._next_slow = (
                _next_slot(self._next_slow, period, now) if now >= self._next_slow else now + period
            )
            self._last_status = key
            self._out.append(TelemetryOut("status", self.status()))
            if self.model.link_up:
                self._out += [TelemetryOut("battery", self.model.battery()),
                              TelemetryOut("gps", self.model.gps()),
                              TelemetryOut("home", self.model.home())]  # fmt: skip

    def next_deadline(self) -> float:
        times = [self._next_fast, self._next_slow, self._next_heartbeat]
        if (t := self.executor.next_deadline()) is not None:
            times.append(t)
        times += [d for r in self.flows.values() if (d := r.next_deadline()) is not None]
        if self._rtl_at is not None:
            times.append(self._rtl_at)
        if (t := self.absences.next_deadline()) is not None:
            times.append(t)
        if self.model.heard_at is not None:
            times.append(self.model.heard_at + LINK_TIMEOUT_S)
        return min(times)

    # --- state -------------------------------------------------------------------------

    def status(self) -> Status:
        m = self.model
        holder = self.executor.holder(self._now)
        texts = list(m.texts)
        start_id, start_agent = self.shared.get(MISSION_START, ("", ""))
        return Status(
            time_boot_s=m.time_boot_s, mode=m.mode if m.custom_mode >= 0 else "UNKNOWN",
            armed=m.armed, link="ok" if m.link_up else "lost", landed=m.landed,
            system_status=mav.MavState(m.system_status).name if m.system_status in
            mav.MavState._value2member_map_ else str(m.system_status),
            last_text=texts[-1].text if texts else "",
            controller=holder.source if holder else "",
            conflict=self.conflict,
            prearm_ok=m.prearm_ok,
            rejected=dict(self.rejected + self.executor.refused)
            | ({"duplicate": self.executor.duplicates} if self.executor.duplicates else {}),
            mission_start=start_id, mission_start_agent=start_agent,
        )  # fmt: skip

    def state(self, now: float) -> VehicleState:
        m = self.model
        return VehicleState(
            vehicle=self.vehicle, position=m.position(), attitude=m.attitude(),
            velocity=m.velocity(), battery=m.battery(), gps=m.gps(), status=self.status(),
            home=m.home(), queued=self.executor.queued_counts(),
            commands=self.registry.names(), updated_s=m.position_at or 0.0,
        )  # fmt: skip

    def _drain(self) -> list[Effect]:
        """The turn's effects, with only the acks of states that lasted (:mod:`.acks`)."""
        out, self._out = self._out, []
        if self._acks_out < 2:
            self._acks_out = 0
            return out
        self._acks_out = 0
        return acks.coalesce(out, _ack_ident)


def _ack_ident(eff: Effect) -> tuple[str, str] | None:
    return (eff.ack.source, eff.ack.id) if isinstance(eff, AckPublish) else None


_CARRIED_MODES: dict[int, str] = {mav.CopterMode.RTL: "rtl", mav.CopterMode.LAND: "land"}


def _executor_config(config: VehicleConfig) -> ExecutorConfig:
    lim = config.limits
    return ExecutorConfig(
        lease_s=config.lease_s, max_queue=lim.queue_per_source, remember_ids=lim.remember_ids,
        max_sources=lim.max_sources, max_queued=lim.max_queued,
        remember_shared_ids=lim.remember_shared_ids, new_sources_per_s=lim.new_sources_per_s,
        new_sources_burst=lim.new_sources_burst,
        # the authority's sources are proven (their commands signed): each its own bounds
        trusted=frozenset({INTERNAL_SOURCE, *config.authority.sources}),
    )  # fmt: skip


def _next_slot(due: float, period: float, now: float) -> float:
    """The deadline after ``due``: a period later (so the rate does not depend on how
    late the shell ticks), or a period from ``now`` after a gap (no burst to catch up)."""
    following = due + period
    return following if following > now else now + period
