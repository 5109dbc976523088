"""The vehicle agent's geofence: its limits checked on the vehicle's position, continuously.

Theory of operation. The admission checks of :mod:`vehicles.agent.safety` look at a
command's target; a velocity stream, or a position drifting after a command, has none.
:class:`Fence` therefore watches the position itself, whatever flies the vehicle, the
way ArduPilot's AC_Fence does: a *breach* is the altitude above ``ceiling_m``, the
distance from home beyond ``radius_m``, or the altitude below ``min_alt_m``, each by more
than ``MARGIN_M`` (a target at a limit, which admission allows, overshoots it a little;
the barometer drifts). A new breach is reported once (the core brakes, holds, then
returns to launch); it stays breached until the vehicle is back inside that limit. A
breach re-arms the fence ``BACKUP_M`` beyond where it happened, as ArduPilot's backup
fence does: a ground station that took over and flies further out meets it again.

Only the modes the agent flies in are fenced (GUIDED, AUTO): in a pilot's mode the pilot
flies, and the autopilot's own fence applies. RTL and LAND are already the fence's
action. Landed, or disarmed, nothing is breached.

:class:`FenceParams` sets the autopilot's own fence to the same limits (``FENCE_TYPE``
altitude and circle, ``FENCE_ALT_MAX``, ``FENCE_RADIUS``, ``FENCE_ACTION`` RTL or land,
then ``FENCE_ENABLE``) with PARAM_SET at link-up, each confirmed by the PARAM_VALUE that
echoes it; an autopilot that does not answer is logged and left as it is.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any

from vehicles import mavlink as mav
from vehicles.agent.config import Safety
from vehicles.agent.model import AutopilotModel
from vehicles.geo import latlon_to_offset

log = logging.getLogger(__name__)

BACKUP_M = 20.0  # ArduPilot's AC_FENCE_ALT_MAX_BACKUP_DISTANCE and circle backup
MARGIN_M = 1.0  # beyond a limit by less: a target at the limit overshooting, baro noise
FENCED_MODES = frozenset({mav.CopterMode.GUIDED, mav.CopterMode.AUTO})


def distance_from_home(m: AutopilotModel) -> float:
    # no global position yet (an agent restarted in flight hears HOME_POSITION first):
    # its latitude 0, longitude 0 is no place to measure from
    if not m.home_valid or m.position_at is None:
        return math.hypot(m.north_m, m.east_m)
    return math.hypot(*latlon_to_offset(m.home_lat_deg, m.home_lon_deg, m.lat_deg, m.lon_deg))


@dataclass
class Fence:
    limits: Safety
    breached: dict[str, float] = field(default_factory=dict)  # kind -> backup fence

    def check(self, m: AutopilotModel) -> str:
        """The sentence of a new breach, or "" (nothing new)."""
        if not m.armed or m.landed or m.landed_state == mav.LandedState.LANDING:
            self.breached.clear()
            return ""
        if m.custom_mode not in FENCED_MODES:
            return ""
        found = ""
        for kind, value, limit, sentence in self._measures(m):
            backup = self.breached.get(kind)
            if value <= limit:
                self.breached.pop(kind, None)  # back inside: armed again
            elif backup is None or value > backup:
                self.breached[kind] = value + BACKUP_M
                again = "" if backup is None else f" (and {BACKUP_M:g} m beyond the last breach)"
                found = found or sentence + again
        return found

    def _measures(self, m: AutopilotModel) -> list[tuple[str, float, float, str]]:
        """(kind, value, limit, sentence): beyond the limit when ``value > limit``."""
        lim = self.limits
        radius = distance_from_home(m)
        return [
            ("ceiling", m.alt_rel_m, lim.ceiling_m + MARGIN_M,
             f"altitude {m.alt_rel_m:.1f} m is above the ceiling of {lim.ceiling_m:g} m"),
            ("radius", radius, lim.radius_m + MARGIN_M,
             f"{radius:.0f} m from home is beyond the radius of {lim.radius_m:g} m"),
            ("floor", -m.alt_rel_m, MARGIN_M - lim.min_alt_m,
             f"altitude {m.alt_rel_m:.1f} m is below the floor of {lim.min_alt_m:g} m"),
        ]  # fmt: skip


# --- the autopilot's own fence -----------------------------------------------------------

FENCE_TYPE_ALT_MAX = 1
FENCE_TYPE_CIRCLE = 2
FENCE_ACTION_RTL_OR_LAND = 1  # ArduCopter FENCE_ACTION 1: RTL, or LAND if RTL is impossible
RETRY_S = 1.0
TRIES = 3


@dataclass
class _Param:
    name: str
    value: float
    kind: int  # MAV_PARAM_TYPE of ArduCopter's parameter
    tries: int = 0
    confirmed: bool = False


def fence_params(limits: Safety) -> list[_Param]:
    int8, real32 = mav.MavParamType.INT8, mav.MavParamType.REAL32
    return [
        _Param("FENCE_TYPE", FENCE_TYPE_ALT_MAX | FENCE_TYPE_CIRCLE, int8),
        _Param("FENCE_ALT_MAX", limits.ceiling_m, real32),
        _Param("FENCE_RADIUS", limits.radius_m, real32),
        _Param("FENCE_ACTION", FENCE_ACTION_RTL_OR_LAND, int8),
        _Param("FENCE_ENABLE", 1, int8),  # last: enabled once its limits are in place
    ]


class FenceParams:
    """Pushes the FENCE_* parameters once per link-up; ``due`` and ``on_value`` drive it."""

    def __init__(self, limits: Safety) -> None:
        self.limits = limits
        self.params = fence_params(limits)
        self._sent_at: float | None = None
        self.done = False

    def reset(self) -> None:
        """The link (re)connected: push them again (an autopilot may have rebooted)."""
        self.params = fence_params(self.limits)
        self._sent_at = None
        self.done = False

    def due(self, m: AutopilotModel, now: float) -> list[Any]:
        if self.done or (self._sent_at is not None and now - self._sent_at < RETRY_S):
            return []
        waiting = [p for p in self.params if not p.confirmed]
        if not waiting:
            return []
        if waiting[0].name != "FENCE_ENABLE":
            waiting = [p for p in waiting if p.name != "FENCE_ENABLE"]
        if any(p.tries >= TRIES for p in waiting):
            self._give_up(waiting)
            return []
        self._sent_at = now
        for p in waiting:
            p.tries += 1
        return [mav.message("PARAM_SET", target_system=m.system_id,
                            target_component=mav.MAV_COMP_ID_AUTOPILOT1,
                            param_id=p.name.encode(), param_value=float(p.value),
                            param_type=p.kind) for p in waiting]  # fmt: skip

    def on_value(self, msg: Any) -> None:
        """A PARAM_VALUE from the autopilot (the echo of a PARAM_SET, or any other)."""
        name = mav.text_of(msg.param_id)
        for p in self.params:
            if p.name == name and not p.confirmed:
                if math.isclose(float(msg.param_value), p.value, rel_tol=1e-4, abs_tol=1e-3):
                    p.confirmed = True
                    self._sent_at = None  # the next one at once
                else:
                    log.warning("autopilot answered %s = %g, not %g", name, msg.param_value,
                                p.value)  # fmt: skip
        if not self.done and all(p.confirmed for p in self.params):
            self.done = True
            log.info("autopilot fence set: ceiling %g m, radius %g m, action RTL or land",
                     self.limits.ceiling_m, self.limits.radius_m)  # fmt: skip

    def _give_up(self, waiting: list[_Param]) -> None:
        self.done = True
        log.warning(
            "the autopilot did not confirm %s after %d PARAM_SET each (no PARAM_VALUE): its "
            "own fence is left as it was; the vehicle agent's fence still applies",
            ", ".join(p.name for p in waiting), TRIES,
        )  # fmt: skip
