"""The simulated copter: a sans-IO ArduCopter that speaks MAVLink on up to three links.

Theory of operation: the shell owns sockets and the clock; this class owns everything
else. Each call passes ``now`` (simulated seconds on the shell's clock) and returns the
bytes to write as :class:`Send` effects. On every call the physics is first advanced to
``now`` in fixed steps (``physics_dt_s``), so results depend only on the inputs and
their times, never on how often the shell calls. Each step runs, in order: boot events
(GPS fix, EKF position → home set, the 2 s mode reset), the flight controller, the
airframe, AUTO's mission runner, landing/auto-disarm, the battery and its failsafe, and
records the pose. Then the due stream messages of every connected link are built.

Links are numbered 0..2 (SITL's serial ports at base, +2, +3). Each keeps its codec
(sequence numbers), its stream intervals and whether it is active (has sent us a valid
message): broadcast messages from one active link are forwarded to the others, as
ArduPilot's MAVLink routing does. Commands are in ``vehicles.sim.commands``, guided
targets in ``vehicles.sim.guided``, message building in ``vehicles.sim.telemetry``, the
parameter protocol in ``vehicles.sim.params`` (a PARAM_SET swaps in the config built from
the parameters: :meth:`SimVehicle.set_config`), MAVLink 2 signing in
``vehicles.sim.keyring``.
"""

from __future__ import annotations

import logging
import math
import random
from dataclasses import dataclass

from vehicles.geo import LocalFrame
from vehicles.mavlink import (
    MAV_COMP_ID_ALL,
    MAV_COMP_ID_AUTOPILOT1,
    Codec,
    CopterMode,
    Message,
    MsgId,
    Severity,
    message,
    raw_bytes,
)
from vehicles.sim import commands, guided, telemetry
from vehicles.sim.auto import Current, DoCommand, Finished, MissionRunner, Note, Reached, Text
from vehicles.sim.battery import Battery
from vehicles.sim.config import VehicleConfig
from vehicles.sim.craft import Link
from vehicles.sim.keyring import Keyring
from vehicles.sim.mission import MissionStore, home_item
from vehicles.sim.modes import Event, FlightController
from vehicles.sim.params import PARAM_MESSAGES, ParamServer, ParamStore
from vehicles.sim.physics import Airframe, Limits
from vehicles.sim.pose import Pose, PoseHistory

LOG = logging.getLogger(__name__)
LINKS = 3
JOURNALED = frozenset({"COMMAND_LONG", "COMMAND_INT", "SET_MODE"})  # --command-log
STATUSTEXT_LEN = 50
_MISSION_TYPES = frozenset(
    {
        "MISSION_COUNT",
        "MISSION_ITEM",
        "MISSION_ITEM_INT",
        "MISSION_REQUEST",
        "MISSION_REQUEST_INT",
        "MISSION_REQUEST_LIST",
        "MISSION_CLEAR_ALL",
        "MISSION_SET_CURRENT",
        "MISSION_ACK",
    }
)


@dataclass(frozen=True)
class Send:
    """Effect: write ``data`` to link ``link``."""

    link: int
    data: bytes


@dataclass
class Counters:
    messages_in: int = 0
    foreign_target: int = 0
    unhandled: int = 0


class SimVehicle:
    """One simulated ArduCopter; see the module docstring."""

    def __init__(self, cfg: VehicleConfig, now: float) -> None:
        self.cfg = cfg
        self.sysid = cfg.sysid
        self.boot_time = now
        self.sim_time = now
        self.frame = LocalFrame(cfg.home.lat_deg, cfg.home.lon_deg, cfg.home.alt_m)
        self.home = (cfg.home.lat_deg, cfg.home.lon_deg, cfg.home.alt_m)
        self.home_set = False
        self.airframe = Airframe(
            _limits(cfg),
            random.Random(cfg.seed * 1000 + cfg.sysid),
            (cfg.wind_n_m_s, cfg.wind_e_m_s),
            cfg.gust_m_s,
            cfg.gps_noise_m,
        )
        self.ctl = FlightController(cfg)
        self.mission = MissionStore(home_item(*self.home))
        self.runner = MissionRunner(self.mission, self.frame, cfg.home.alt_m)
        self.battery = Battery(cfg)
        self.armed = False
        self.auto_armed = False
        self.failsafe = False
        self.servos = [0] * 16
        self.sprayer_on = False
        self.gimbal_pitch_deg = 0.0
        self.gimbal_yaw_deg = 0.0
        self.links = [Link(Codec(cfg.sysid, MAV_COMP_ID_AUTOPILOT1)) for _ in range(LINKS)]
        self.params = ParamServer(ParamStore(cfg))
        self.keyring = Keyring(self.links)
        if cfg.mavlink_key is not None:
            self.keyring.install(cfg.mavlink_key, 0)
        self.counters = Counters()
        # what the autopilot was told (COMMAND_LONG/INT, SET_MODE), when the shell keeps a
        # command log (``uav sim --command-log``): it drains this after every call
        self.journal: list[Message] | None = None
        self.history = PoseHistory()
        self._mode_set_early = False
        self._disarm_since: float | None = None
        self._announced: set[str] = set()
        self._out: list[Send] = []
        self.history.append(self._pose(now))

    # ---- time ---------------------------------------------------------------------

    @property
    def boot_s(self) -> float:
        return self.sim_time - self.boot_time

    @property
    def time_boot_ms(self) -> int:
        return int(self.boot_s * 1000.0) & 0xFFFFFFFF

    @property
    def gps_fix(self) -> bool:
        return self.boot_s >= self.cfg.gps_fix_delay_s

    @property
    def position_ok(self) -> bool:
        """The EKF has an absolute position (ArduCopter's ``position_ok()``)."""
        return self.home_set

    @property
    def ahrs_ready(self) -> bool:
        # "PreArm: AHRS: waiting for home" in every mode until the EKF has an origin
        return self.boot_s >= self.cfg.boot_settle_s and self.gps_fix and self.home_set

    def next_deadline(self) -> float:
        """The simulated time at which :meth:`tick` next has work to do."""
        deadlines = [link.streams.next_deadline() for link in self.links if link.connected]
        deadlines.append(self.mission.next_deadline())
        deadlines.append(self.params.next_deadline())
        if self.busy:
            deadlines.append(self.sim_time + self.cfg.physics_dt_s)
        for at in self._boot_deadlines():
            deadlines.append(self.boot_time + at)
        return min(deadlines)

    @property
    def busy(self) -> bool:
        """Whether the physics has anything to integrate (else steps are skipped)."""
        return self.armed or not self.airframe.on_ground

    def _boot_deadlines(self) -> list[float]:
        pending = {"gps": self.cfg.gps_fix_delay_s, "ekf": self.cfg.ekf_delay_s}
        out = [at for key, at in pending.items() if key not in self._announced]
        if self._mode_set_early:
            out.append(self.cfg.boot_settle_s)
        return out

    # ---- shell entry points --------------------------------------------------------

    def connect(self, link: int, now: float) -> list[Send]:
        """A client arrived on ``link``: it gets HEARTBEAT at once and what was set."""
        self._advance(now)
        self.links[link].connected = True
        self.links[link].streams.start(now)
        return self.tick(now)

    def disconnect(self, link: int, now: float) -> None:
        """The client left; the link's stream settings stay, as a serial port's do."""
        self._advance(now)
        self.links[link].connected = False
        self.links[link].active = False
        self.params.drop(link)

    def handle_bytes(self, link: int, data: bytes, now: float) -> list[Send]:
        """Bytes arrived on ``link``; garbage is counted by the codec and dropped."""
        self._advance(now)
        for msg in self.links[link].codec.parse(data):
            self._dispatch(link, msg, now)
        return self._drain()

    def handle_message(self, link: int, msg: Message, now: float) -> list[Send]:
        """An already-decoded message arrived on ``link`` (in-memory pairing, tests)."""
        self._advance(now)
        self._dispatch(link, msg, now)
        return self._drain()

    def tick(self, now: float) -> list[Send]:
        """Advance to ``now`` and emit whatever is due."""
        self._advance(now)
        for reply in self.mission.tick(now):
            self.send(reply[0], reply[1])
        for param_link, value in self.params.due(now):
            if param_link is not None:
                self.send(param_link, value)
        built: dict[int, Message | None] = {}
        for index, link in enumerate(self.links):
            if not link.connected:
                continue
            for msgid in link.streams.due(now):
                if msgid not in built:
                    built[msgid] = telemetry.build(self, msgid)
                msg = built[msgid]
                if msg is not None:
                    self.send(index, msg)
        return self._drain()

    def pose_at(self, t: float) -> Pose:
        """The true pose at ``t`` simulated seconds since boot (the renderer's seam).

        Interpolated within the last ``PoseHistory.span_s`` seconds; clamped outside.
        A renderer matches frames to ``time_boot_ms / 1000`` of the telemetry.
        """
        pose = self.history.at(t)
        return pose if pose is not None else self._pose(self.sim_time)

    # ---- effects -------------------------------------------------------------------

    def send(self, link: int, msg: Message) -> None:
        if self.links[link].connected:
            self._out.append(Send(link, self.links[link].codec.encode(msg)))

    def broadcast(self, msg: Message) -> None:
        for index in range(LINKS):
            self.send(index, msg)

    def text(self, severity: Severity, text: str) -> None:
        """STATUSTEXT to every link (ArduPilot sends them to all channels)."""
        LOG.info("vehicle %d: %s", self.sysid, text)
        encoded = text.encode("utf-8")[:STATUSTEXT_LEN]
        self.broadcast(message("STATUSTEXT", severity=severity, text=encoded))

    def _drain(self) -> list[Send]:
        out, self._out = self._out, []
        return out

    # ---- messages in ---------------------------------------------------------------

    def _dispatch(self, link: int, msg: Message, now: float) -> None:
        self.counters.messages_in += 1
        self.links[link].active = True
        target = getattr(msg, "target_system", None)
        if target in (None, 0) or target != self.sysid:
            self._forward(link, msg)
        if target not in (None, 0, self.sysid):
            self.counters.foreign_target += 1
            return
        component = getattr(msg, "target_component", MAV_COMP_ID_ALL)
        if component not in (MAV_COMP_ID_ALL, MAV_COMP_ID_AUTOPILOT1):
            return
        self._handle(link, msg, now)

    def _forward(self, link: int, msg: Message) -> None:
        frame = raw_bytes(msg)
        for index, other in enumerate(self.links):
            if index != link and other.connected and other.active:
                self._out.append(Send(index, frame))

    def _handle(self, link: int, msg: Message, now: float) -> None:
        kind = msg.get_type()
        if self.journal is not None and kind in JOURNALED:
            self.journal.append(msg)
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            commands.handle_command(self, link, msg, now)
        elif kind == "SET_MODE":
            commands.handle_set_mode(self, link, msg, now)
        elif kind.startswith("SET_POSITION_TARGET_"):
            guided.handle_target(self, msg, now)
        elif kind == "REQUEST_DATA_STREAM":
            rate = float(msg.req_message_rate) if msg.start_stop else 0.0
            self.links[link].streams.set_stream(msg.req_stream_id, rate, now)
        elif kind in _MISSION_TYPES:
            self._handle_mission(link, msg, now)
        elif kind in PARAM_MESSAGES:
            self._handle_param(link, msg, now)
        elif kind == "SETUP_SIGNING":
            self.keyring.setup_signing(link, msg.secret_key, msg.initial_timestamp)
        elif kind != "HEARTBEAT":
            self.counters.unhandled += 1

    def _handle_mission(self, link: int, msg: Message, now: float) -> None:
        before = (self.mission.version, self.mission.current_seq)
        for reply_link, reply in self.mission.handle(link, msg, now):
            self.send(reply_link, reply)
        if (self.mission.version, self.mission.current_seq) != before:
            self.broadcast(telemetry.mission_current(self))
            if self.runner.running and msg.get_type() == "MISSION_SET_CURRENT":
                self._notes(self.runner.start(self.ctl, self.airframe))

    def _handle_param(self, link: int, msg: Message, now: float) -> None:
        replies, changed = self.params.handle(link, msg, now)
        if changed:
            self.set_config(self.params.store.config(self.cfg))
        for reply_link, reply in replies:
            if reply_link is not None:
                self.send(reply_link, reply)
                continue
            for index, other in enumerate(self.links):  # to every active channel
                if other.active or index == link:
                    self.send(index, reply)

    def set_config(self, cfg: VehicleConfig) -> None:
        """New settings (from parameters): the parts that read them are told."""
        self.cfg = cfg
        self.ctl.reconfigure(cfg)
        self.battery.cfg = cfg
        self.airframe.limits = _limits(cfg)

    # ---- state changes used by the command handlers ---------------------------------

    def arm(self, now: float) -> None:
        self.armed = True
        self.auto_armed = False
        self._disarm_since = None
        n, e, d = self.airframe.est_ned
        lat, lon, _ = self.frame.to_global(n, e, d)
        self.home = (lat, lon, self.frame.alt_m)
        self.ctl.home_ne = (n, e)  # RTL returns to the new home, not the EKF origin
        self.mission.set_home(home_item(*self.home))
        self.broadcast(telemetry.home_position(self))

    def disarm(self, reason: str) -> None:
        LOG.info("vehicle %d: disarmed (%s)", self.sysid, reason)
        self.armed = False
        self.auto_armed = False
        self._disarm_since = None
        self.ctl.set_task(None)
        self.runner.stop()

    def enter_mode(self, mode: CopterMode) -> None:
        """Switch mode (already checked by ``commands.set_mode``)."""
        was_auto = self.ctl.mode == CopterMode.AUTO
        if self.boot_s < self.cfg.boot_settle_s:
            self._mode_set_early = True
        self.ctl.enter(mode, self.airframe)
        if was_auto and mode != CopterMode.AUTO:
            self.runner.stop()
        if mode == CopterMode.AUTO and (self.auto_armed or not self.ctl.land_complete):
            self.start_mission()

    def start_mission(self) -> None:
        self.auto_armed = self.auto_armed or self.armed
        self._notes(self.runner.start(self.ctl, self.airframe))

    # ---- physics -------------------------------------------------------------------

    def _advance(self, now: float) -> None:
        dt = self.cfg.physics_dt_s
        while self.sim_time + dt <= now + 1e-9:
            self._boot_events()
            if not self.busy:
                self.sim_time = self._idle_until(now)
                continue
            self.sim_time += dt
            self._step(dt)

    def _idle_until(self, now: float) -> float:
        """Skip to the next boot event or ``now``: nothing moves while disarmed."""
        dt = self.cfg.physics_dt_s
        pending = [self.boot_time + at for at in self._boot_deadlines()]
        target = min([now, *(at for at in pending if at > self.sim_time)])
        steps = max(1, math.floor((target - self.sim_time) / dt + 1e-9))
        return self.sim_time + steps * dt

    def _boot_events(self) -> None:
        if self.gps_fix and "gps" not in self._announced:
            self._announced.add("gps")
            self.keyring.gps_time(self.cfg.epoch_s + self.boot_s)
            self.text(Severity.INFO, "GPS 1: detected u-blox")
        if self.boot_s >= self.cfg.ekf_delay_s and "ekf" not in self._announced:
            self._announced.add("ekf")
            self.home_set = True
            self.text(Severity.INFO, "EKF3 IMU0 is using GPS")
            self.broadcast(telemetry.home_position(self))
        if self._mode_set_early and self.boot_s >= self.cfg.boot_settle_s:
            self._mode_set_early = False
            if self.ctl.mode != CopterMode.STABILIZE and not self.armed:
                self.ctl.enter(CopterMode.STABILIZE, self.airframe)

    def _step(self, dt: float) -> None:
        demand, events = self.ctl.step(self.sim_time, self.airframe, self.armed)
        self.airframe.step(demand, dt)
        if self.ctl.mode == CopterMode.AUTO:
            self._notes(self.runner.on_events(events, self.ctl, self.airframe))
        landing_modes = (CopterMode.LAND, CopterMode.RTL, CopterMode.AUTO)
        landed_here = Event.LANDED in events and self.ctl.mode in landing_modes
        if landed_here or (
            self.armed and self.ctl.land_complete and self.ctl.mode == CopterMode.LAND
        ):
            self.disarm("landed")
        self._auto_disarm()
        flying = self.armed and not self.ctl.land_complete
        level = self.battery.step(dt, self.armed, flying, self.airframe.throttle)
        if level is not None:
            commands.battery_failsafe(self, level)
        self._update_servos(flying)
        self.history.append(self._pose(self.sim_time))

    def _auto_disarm(self) -> None:
        """DISARM_DELAY: armed, on the ground and not taking off → disarm."""
        if (
            not self.armed
            or not self.ctl.land_complete
            or self.ctl.taking_off
            or self.cfg.disarm_delay_s <= 0
        ):
            self._disarm_since = None
            return
        if self._disarm_since is None:
            self._disarm_since = self.sim_time
        elif self.sim_time - self._disarm_since >= self.cfg.disarm_delay_s:
            self.disarm("auto disarm: landed")

    def _update_servos(self, flying: bool) -> None:
        motor = 1000
        if self.armed:
            motor = int(1100 + 800 * self.airframe.throttle) if flying else 1100
        self.servos[0:4] = [motor] * 4

    def _notes(self, notes: list[Note]) -> None:
        for note in notes:
            if isinstance(note, Text):
                self.text(note.severity, note.text)
            elif isinstance(note, Reached):
                self.broadcast(message("MISSION_ITEM_REACHED", seq=note.seq))
            elif isinstance(note, Current):
                self.broadcast(telemetry.mission_current(self))
            elif isinstance(note, DoCommand):
                commands.run_mission_do(self, note.item)
            elif isinstance(note, Finished) and note.on_ground and self.armed:
                self.disarm("mission complete")

    def _pose(self, t: float) -> Pose:
        af = self.airframe
        n, e, d = af.true_ned
        lat, lon, alt = self.frame.to_global(n, e, d)
        return Pose(
            time_s=t - self.boot_time,
            north_m=n,
            east_m=e,
            down_m=d,
            lat_deg=lat,
            lon_deg=lon,
            alt_msl_m=alt,
            alt_rel_m=alt - self.home[2],
            roll_rad=af.roll_rad,
            pitch_rad=af.pitch_rad,
            yaw_rad=af.yaw_rad,
            vel_ned_m_s=af.vel_ned,
            gimbal_pitch_rad=math.radians(self.gimbal_pitch_deg),
            gimbal_yaw_rad=math.radians(self.gimbal_yaw_deg),
            armed=self.armed,
            sprayer_on=self.sprayer_on,
        )


def _limits(cfg: VehicleConfig) -> Limits:
    return Limits(
        cfg.accel_xy_m_s2, cfg.accel_z_m_s2, cfg.response_s, math.radians(cfg.yaw_rate_max_deg_s)
    )


__all__ = ["LINKS", "MsgId", "Send", "SimVehicle"]
