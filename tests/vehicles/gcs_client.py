"""A pymavlink ground station for the integration tests: what QGroundControl does at its
simplest (heartbeats out, modes, arm, takeoff, land), with a duplicate counter."""

from __future__ import annotations

import time
from collections import defaultdict, deque
from typing import Any

from pymavlink import mavutil

from vehicles.mavlink import CopterMode, MavCmd

WINDOW = 64  # a (sysid, compid)'s sequence number seen again within its last 64: a duplicate


class Gcs:
    def __init__(self, url: str) -> None:
        self.conn: Any = mavutil.mavlink_connection(url, source_system=255, source_component=190)
        self.recent: dict[tuple[int, int], deque[int]] = defaultdict(lambda: deque(maxlen=WINDOW))
        self.duplicates = 0
        self.systems: set[int] = set()
        self.modes: dict[int, int] = {}
        self.alt: dict[int, float] = {}
        self.armed: dict[int, bool] = {}
        self._beat_at = 0.0

    def recv(self, timeout_s: float = 0.2) -> Any:
        if time.monotonic() - self._beat_at > 0.5:  # a GCS heartbeat, as QGC sends at 1 Hz
            self._beat_at = time.monotonic()
            self.conn.mav.heartbeat_send(6, 8, 0, 0, 0)
        msg = self.conn.recv_match(blocking=True, timeout=timeout_s)
        if msg is None or msg.get_type() == "BAD_DATA":
            return None
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        seq = msg.get_seq()
        if seq in self.recent[src]:
            self.duplicates += 1
        self.recent[src].append(seq)
        if msg.get_type() == "HEARTBEAT" and src[1] == 1:
            self.systems.add(src[0])
            self.modes[src[0]] = msg.custom_mode
            self.armed[src[0]] = bool(msg.base_mode & 128)
        elif msg.get_type() == "GLOBAL_POSITION_INT":
            self.alt[src[0]] = msg.relative_alt / 1000
        return msg

    def until(self, pred: Any, timeout_s: float, what: str) -> Any:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            msg = self.recv()
            if pred(msg):
                return msg
        raise AssertionError(f"the ground station never saw {what}")

    def command(self, sysid: int, command: int, *params: float) -> None:
        p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
        self.conn.mav.command_long_send(sysid, 1, command, 0, *p)

    def command_acked(self, sysid: int, command: int, *params: float, tries: int = 30) -> None:
        """Send until the autopilot accepts it (arming waits on the EKF)."""
        for _ in range(tries):
            self.command(sysid, command, *params)
            ack = self.until(lambda m: m is not None and m.get_type() == "COMMAND_ACK"
                             and m.command == command and m.get_srcSystem() == sysid,
                             5, f"COMMAND_ACK of {command}")  # fmt: skip
            if ack.result == 0:
                return
            time.sleep(0.3)
        raise AssertionError(f"command {command} never accepted")

    def mode(self, sysid: int, mode: int) -> None:
        self.command(sysid, MavCmd.DO_SET_MODE, 1, mode)
        self.until(lambda _m: self.modes.get(sysid) == mode, 10, f"mode {mode}")

    def fly(self, sysid: int, alt_m: float = 5.0) -> None:
        """GUIDED, arm, take off to ``alt_m``."""
        self.mode(sysid, CopterMode.GUIDED)
        self.command_acked(sysid, MavCmd.COMPONENT_ARM_DISARM, 1)
        self.command_acked(sysid, MavCmd.NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m)
        self.until(lambda _m: self.alt.get(sysid, 0) > alt_m - 0.5, 60, f"{alt_m} m up")

    def load_params(self, sysid: int, timeout_s: float = 30.0) -> dict[str, float]:
        """Every parameter, as QGroundControl loads them at connect: PARAM_REQUEST_LIST,
        then each index missing asked again with PARAM_REQUEST_READ."""
        values: dict[str, float] = {}
        indices: set[int] = set()
        count = -1
        end = time.monotonic() + timeout_s
        self.conn.mav.param_request_list_send(sysid, 1)
        while count < 0 or len(indices) < count:
            if time.monotonic() > end:
                raise AssertionError(f"parameters of {sysid}: {len(indices)} of {count}")
            msg = self.recv()
            if msg is None:
                for index in set(range(max(count, 0))) - indices:
                    self.conn.mav.param_request_read_send(sysid, 1, b"", index)
                continue
            if msg.get_type() == "PARAM_VALUE" and msg.get_srcSystem() == sysid:
                count = msg.param_count
                indices.add(msg.param_index)
                values[msg.param_id] = msg.param_value
        return values

    def land(self, sysid: int) -> None:
        self.mode(sysid, CopterMode.LAND)
        self.until(lambda _m: self.armed.get(sysid) is False, 90, "the landing (disarmed)")

    def close(self) -> None:
        self.conn.close()


def fly_beside_fabric_commands(gcs: Gcs, client: Any, note: str) -> None:
    """The ground station takes off (GUIDED) while fabric commands run on the same vehicle;
    its mode change then takes over from an agent's running command, which fails saying
    so; it lands. ``client``: a ``fabric.client.Client`` on the vehicle's fleet."""
    gcs.fly(1, 5.0)
    assert client.send("1", "get_position").wait(10).status == "done"
    assert client.send("1", "log", {"record": {"note": note}}).wait(10).status == "done"
    # an agent's command running: the ground station's mode change takes over
    moving = client.send("1", "set_position", {"north_m": 300.0, "down_m": -5.0})
    gcs.until(lambda m: m is not None and m.get_type() == "GLOBAL_POSITION_INT"
              and m.vx > 100, 20, "the agent's command moving it north")  # fmt: skip
    gcs.mode(1, CopterMode.LOITER)
    ack = moving.wait(10)
    assert (ack.status, ack.detail) == ("failed", "a ground station changed the mode to LOITER")
    gcs.land(1)
