"""ArduCopter's flight modes as a state machine over navigation tasks.

Theory of operation: :class:`FlightController` holds the mode and the current task
(``vehicles.sim.tasks``). Each physics step it resolves yaw, asks the task for a demand,
moves on when the task is done (takeoff → hold; go-to → hold; RTL's climb → return →
loiter → land) and runs the land detector: on the ground, not taking off, for
LAND_DETECTOR_TRIGGER_SEC, ``land_complete`` becomes true and a LANDED event is
reported so the vehicle can disarm (LAND and RTL do so at once, as ArduCopter does).
Modes that fly themselves while landed do nothing until a takeoff, like ArduCopter's
``is_disarmed_or_landed()`` guard. AUTO's items are fed in by ``vehicles.sim.auto``.
"""

from __future__ import annotations

import math
from collections import deque
from enum import Enum

from vehicles.mavlink import CopterMode
from vehicles.sim.config import VehicleConfig
from vehicles.sim.physics import Airframe, Demand
from vehicles.sim.tasks import (
    HOLD_YAW,
    GoTo,
    Hold,
    Land,
    Loiter,
    NavContext,
    Speeds,
    Task,
    Velocity,
    Yaw,
)

GPS_MODES = frozenset(
    {CopterMode.GUIDED, CopterMode.LOITER, CopterMode.AUTO, CopterMode.RTL, CopterMode.BRAKE}
)
SIMULATED_MODES = GPS_MODES | {CopterMode.STABILIZE, CopterMode.LAND}
_SETTLED_M_S = 0.1


class Event(Enum):
    LANDED = "landed"
    TASK_DONE = "task_done"  # one leg done
    LEGS_DONE = "legs_done"  # the last leg of the task sequence done


class FlightController:
    """Mode, current task, speeds and land detector of one copter."""

    def __init__(self, cfg: VehicleConfig) -> None:
        self.cfg = cfg
        self.mode = CopterMode.STABILIZE
        self.task: Task | None = None
        self.land_complete = True
        self.speeds = self.default_speeds()
        self._legs: deque[Task] = deque()
        self._land_since: float | None = None
        self._yaw_target: float | None = None
        self.home_ne = (0.0, 0.0)  # home in the local frame; arming moves it (ArduCopter)

    def default_speeds(self) -> Speeds:
        c = self.cfg
        return Speeds(c.speed_xy_m_s, c.speed_up_m_s, c.speed_down_m_s)

    def rtl_speeds(self) -> Speeds:
        """RTL returns at RTL_SPEED_MS, or WP_SPD when that is 0."""
        c = self.cfg
        xy = c.rtl_speed_m_s if c.rtl_speed_m_s > 0 else c.speed_xy_m_s
        return Speeds(xy, c.speed_up_m_s, c.speed_down_m_s)

    def reconfigure(self, cfg: VehicleConfig) -> None:
        """New parameters: speeds follow them unless a DO_CHANGE_SPEED set others (as
        AC_WPNav picks up a changed WP_SPD in flight)."""
        was = (self.default_speeds(), self.rtl_speeds())
        self.cfg = cfg
        rtl = self.mode == CopterMode.RTL
        if self.speeds == was[0] or (rtl and self.speeds == was[1]):
            self.speeds = self.rtl_speeds() if rtl else self.default_speeds()

    @property
    def taking_off(self) -> bool:
        return self.task is not None and self.task.taking_off

    @property
    def landing(self) -> bool:
        return self.task is not None and self.task.landing

    def set_task(self, task: Task | None, legs: list[Task] | None = None) -> None:
        """Replace what the copter is doing; ``legs`` follow ``task`` in order."""
        if task is not None and task.taking_off:
            self.land_complete = False
        self.task = task
        self._legs = deque(legs or [])
        self._yaw_target = None

    def enter(self, mode: CopterMode, airframe: Airframe) -> None:
        """Switch to ``mode`` (the caller has checked that it may)."""
        self.mode = mode
        if mode in (CopterMode.GUIDED, CopterMode.AUTO):
            self.speeds = self.default_speeds()
        elif mode == CopterMode.RTL:
            self.speeds = self.rtl_speeds()
        if self.land_complete:
            self.set_task(None)
            return
        if mode == CopterMode.RTL:
            first, *legs = self.rtl_legs(airframe)
            self.set_task(first, legs)
        elif mode == CopterMode.LAND:
            n, e, _ = airframe.est_ned
            self.set_task(Land(north_m=n, east_m=e))
        elif mode == CopterMode.STABILIZE:
            self.set_task(None)
        else:
            self.set_task(Hold(point=self.stopping_point(airframe, mode == CopterMode.BRAKE)))

    def stopping_point(self, airframe: Airframe, brake: bool = False) -> tuple[float, float, float]:
        """Where the copter would come to rest decelerating from its current velocity."""
        n, e, d = airframe.est_ned
        vn, ve, _ = airframe.vel_ned
        accel = self.cfg.accel_xy_m_s2 * (2.0 if brake else 1.0)
        k = math.hypot(vn, ve) / (2.0 * accel)
        return (n + vn * k, e + ve * k, d)

    def rtl_legs(self, airframe: Airframe) -> list[Task]:
        """RTL: climb to RTL_ALT_M, at least RTL_CLIMB_MIN_M (or stay higher), return
        home, loiter RTL_LOIT_TIME, land."""
        n, e, d = airframe.est_ned
        down = min(d - self.cfg.rtl_climb_min_m, -self.cfg.rtl_alt_m)
        hn, he = self.home_ne
        legs: list[Task] = [
            GoTo(point=(n, e, down), radius_m=0.3),
            GoTo(point=(hn, he, down), radius_m=self.cfg.wp_radius_m),
            Loiter(point=(hn, he, down), seconds=self.cfg.rtl_loiter_s),
            Land(north_m=hn, east_m=he),
        ]
        return legs

    def set_yaw(self, yaw: Yaw) -> None:
        """CONDITION_YAW and friends: steer the current task with ``yaw``."""
        if self.task is not None:
            self.task.yaw = yaw
            self._yaw_target = None

    def context(self, now: float, airframe: Airframe) -> NavContext:
        return NavContext(
            now=now,
            est_ned=airframe.est_ned,
            speeds=self.speeds,
            land_alt_low_m=self.cfg.land_alt_low_m,
            land_speed_m_s=self.cfg.land_speed_m_s,
        )

    def step(
        self, now: float, airframe: Airframe, armed: bool
    ) -> tuple[Demand | None, list[Event]]:
        """The demand for the next physics step and what happened in this one."""
        if not armed:
            self._land_since = None
            return None, []
        events: list[Event] = []
        ctx = self.context(now, airframe)
        if self.task is not None and self.task.done(ctx):
            events.append(Event.TASK_DONE if self._legs else Event.LEGS_DONE)
            self._advance(airframe)
        self._expire_velocity(now, airframe)
        if self._land_detected(now, airframe):
            self.land_complete = True
            self.set_task(None)
            events.append(Event.LANDED)
        if self.task is None:
            # no task: on the ground the motors idle; in the air (STABILIZE with the
            # throttle stick at its minimum, as SITL has without RC) the copter falls
            return None, events
        demand = self.task.demand(self.context(now, airframe))
        return self._with_yaw(demand, self.task.yaw, airframe), events

    def _advance(self, airframe: Airframe) -> None:
        assert self.task is not None
        done = self.task
        if self._legs:
            self.task = self._legs.popleft()
            self._yaw_target = None
            return
        point = done.target()
        if point is None or self.mode == CopterMode.AUTO:
            point = airframe.est_ned
        self.task = Hold(point=point, yaw=done.yaw if done.yaw.kind == "fixed" else HOLD_YAW)

    def _expire_velocity(self, now: float, airframe: Airframe) -> None:
        """GUID_TIMEOUT: a stale velocity target stops the copter, then it holds."""
        task = self.task
        if isinstance(task, Velocity) and task.expired(now):
            speed = math.hypot(*airframe.vel_ned)
            if speed < _SETTLED_M_S:
                self.set_task(Hold(point=airframe.est_ned))

    def _land_detected(self, now: float, airframe: Airframe) -> bool:
        if self.land_complete or self.taking_off or not airframe.on_ground:
            self._land_since = None
            return False
        if self._land_since is None:
            self._land_since = now
        return now - self._land_since >= self.cfg.land_detect_s

    def _with_yaw(self, demand: Demand, yaw: Yaw, airframe: Airframe) -> Demand:
        slew = math.radians(self.cfg.yaw_slew_deg_s) if yaw.slew_rad_s is None else yaw.slew_rad_s
        if yaw.kind == "rate":
            return _replace_yaw(demand, None, yaw.value, slew)
        if yaw.kind == "fixed":
            return _replace_yaw(demand, yaw.value, 0.0, slew)
        if yaw.kind == "travel":
            vn, ve, _ = airframe.vel_ned
            if math.hypot(vn, ve) > 0.05 * self.speeds.xy_m_s:
                self._yaw_target = math.atan2(ve, vn)
        if self._yaw_target is None:
            self._yaw_target = airframe.yaw_rad
        return _replace_yaw(demand, self._yaw_target, 0.0, slew)


def _replace_yaw(demand: Demand, yaw: float | None, rate: float, slew: float) -> Demand:
    return Demand(
        pos_ne=demand.pos_ne,
        down_m=demand.down_m,
        vel=demand.vel,
        yaw_rad=yaw,
        yaw_rate_rad_s=rate,
        speed_xy_m_s=demand.speed_xy_m_s,
        speed_up_m_s=demand.speed_up_m_s,
        speed_down_m_s=demand.speed_down_m_s,
        yaw_slew_rad_s=slew,
    )
