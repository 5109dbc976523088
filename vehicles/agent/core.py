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

The class is in three modules: admission (:mod:`vehicles.agent.admission`) and the fence
and controller loss (:mod:`vehicles.agent.guardian`) are mixins over the state set up in
``__init__`` here; the effects are in :mod:`vehicles.agent.effects`.
"""

from __future__ import annotations

import itertools
import logging
from collections import Counter, OrderedDict
from typing import Any

from fabric import keys, signing
from fabric.messages import Ack, Status, VehicleState
from vehicles import mavlink as mav
from vehicles.agent import acks, router, safety, stopping
from vehicles.agent.absence import Absences
from vehicles.agent.admission import Admission
from vehicles.agent.commands.start import SHARED_KEY as MISSION_START
from vehicles.agent.config import VehicleConfig
from vehicles.agent.effects import (
    GCS_COMMANDER,
    INTERNAL_PRIORITY,
    INTERNAL_SOURCE,
    AckPublish,
    Effect,
    Executed,
    MavOut,
    TelemetryOut,
)
from vehicles.agent.executor import (
    AckOut,
    Cancel,
    ControllerLost,
    Executor,
    ExecutorConfig,
    Request,
    TokenBucket,
)
from vehicles.agent.executor import Start as StartFlow
from vehicles.agent.fence import Fence, FenceParams
from vehicles.agent.flow import Context, Emit, FlowRunner
from vehicles.agent.guardian import Guardian
from vehicles.agent.model import LINK_TIMEOUT_S, AutopilotModel
from vehicles.agent.registry import REGISTRY, Registry
from vehicles.agent.streams import StreamRequests

__all__ = ["AckPublish", "Effect", "Emit", "Executed", "MavOut", "TelemetryOut", "VehicleCore"]

log = logging.getLogger(__name__)


class VehicleCore(Admission, Guardian):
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

    def handle_conflict(self, text: str, now: float) -> list[Effect]:
        """Another vehicle agent answers for this vehicle (``text`` says who), or no longer
        (``text`` empty): the status says so at once."""
        self._now = now
        self.conflict = text
        return self._drain()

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
