"""Guardian: the fence and controller loss (a mixin of
:class:`~vehicles.agent.core.VehicleCore`, sans-IO like it).

Theory of operation. The :class:`~vehicles.agent.fence.Fence` is checked on every new
position: a breach takes control from whoever flies (as ArduPilot's fence does), brakes
and holds, then RTLs. The controlling source's loss (its liveliness gone past
``controller_loss.grace_s``, its velocity stream stopped, or back but silent) makes the
vehicle hold, then RTL after ``controller_loss.rtl_after_s`` unless someone takes over or
a pilot changes the mode; an RTL or landing under way is carried on as the vehicle's own.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from fabric import messages
from vehicles import mavlink as mav
from vehicles.agent.absence import SILENT, Absences
from vehicles.agent.config import VehicleConfig
from vehicles.agent.effects import GCS_COMMANDER, INTERNAL_PRIORITY, INTERNAL_SOURCE, Effect
from vehicles.agent.executor import Controller, Executor, Request
from vehicles.agent.fence import Fence
from vehicles.agent.model import AutopilotModel

log = logging.getLogger("vehicles.agent.core")
_CARRIED_MODES: dict[int, str] = {mav.CopterMode.RTL: "rtl", mav.CopterMode.LAND: "land"}


class Guardian:
    """The core's fence and controller-loss failsafes (its state is the core's)."""

    config: VehicleConfig
    model: AutopilotModel
    executor: Executor
    fence: Fence
    absences: Absences
    _now: float
    _model_version: int
    _fence_checked: int
    _fence_rtl: bool
    _rtl_at: float | None
    _rtl_why: str
    _lost_source: str
    _setpoint_at: dict[str, float]
    submit_internal: Callable[[str, float], None]
    _apply: Callable[[list[Any], float], None]
    _drain: Callable[[], list[Effect]]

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
