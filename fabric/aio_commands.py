"""Typed asyncio methods, one per built-in vehicle command (generated: do not edit).

Written by ``python -m vehicles.agent.apigen`` from the command registry's argument
schemas (``fabric/arguments.py``); :mod:`fabric.aio` gives them to a vehicle (``R``: the
command's result) and to the fleet (``R``: the result of each vehicle).
"""

from __future__ import annotations

from typing import Any, Generic, Literal, TypeVar

from fabric import arguments as a

R = TypeVar("R")

SCHEMAS: dict[str, type[a.Args]] = {
    "arm": a.ArmArgs,
    "disarm": a.NoArgs,
    "get_param": a.GetParamArgs,
    "get_position": a.NoArgs,
    "get_state": a.NoArgs,
    "gimbal": a.GimbalArgs,
    "goto": a.GotoArgs,
    "hold": a.NoArgs,
    "land": a.NoArgs,
    "log": a.LogArgs,
    "mission": a.MissionArgs,
    "mission_start": a.MissionStartArgs,
    "move_by": a.MoveByArgs,
    "rtl": a.NoArgs,
    "set_mode": a.SetModeArgs,
    "set_param": a.SetParamArgs,
    "set_position": a.SetPositionArgs,
    "set_servo": a.SetServoArgs,
    "set_speed": a.SetSpeedArgs,
    "set_velocity": a.SetVelocityArgs,
    "set_yaw": a.SetYawArgs,
    "spray": a.SprayArgs,
    "start_mission": a.StartMissionArgs,
    "stop_agents": a.StopAgentsArgs,
    "takeoff": a.TakeoffArgs,
}


class Commands(Generic[R]):
    """The built-in commands; ``_run(name, args, ack_timeout_s)`` sends one."""

    async def _run(self, name: str, args: dict[str, Any], ack_timeout_s: float | None) -> R:
        raise NotImplementedError

    async def arm(
        self,
        *,
        wait_ready_s: float | None = None,
        force: bool = False,
        ack_timeout_s: float | None = None,
    ) -> R:
        """Arm the motors (GUIDED first when on the ground in another mode, as the thesis
        did).

        ``wait_ready_s``: > 0, <= 3600.
        """
        return await self._run("arm", {"wait_ready_s": wait_ready_s, "force": force}, ack_timeout_s)

    async def disarm(
        self,
        *,
        ack_timeout_s: float | None = None,
    ) -> R:
        """Disarm the motors (refused by the autopilot while flying)."""
        return await self._run("disarm", {}, ack_timeout_s)

    async def get_param(
        self,
        *,
        name: str,
        ack_timeout_s: float | None = None,
    ) -> R:
        """Read an autopilot parameter (PARAM_REQUEST_READ); name, value and type in result.

        ``name``: matching '^[A-Z][A-Z0-9_]{0,15}$'.
        """
        return await self._run("get_param", {"name": name}, ack_timeout_s)

    async def get_position(
        self,
        *,
        ack_timeout_s: float | None = None,
    ) -> R:
        """The current position (thesis getPosition) in the ack's result."""
        return await self._run("get_position", {}, ack_timeout_s)

    async def get_state(
        self,
        *,
        ack_timeout_s: float | None = None,
    ) -> R:
        """The full vehicle state in the ack's result (also queryable on uav/<id>/state)."""
        return await self._run("get_state", {}, ack_timeout_s)

    async def gimbal(
        self,
        *,
        pitch_deg: float = 0.0,
        yaw_deg: float = 0.0,
        ack_timeout_s: float | None = None,
    ) -> R:
        """Point the gimbal (gimbal manager v2; DO_MOUNT_CONTROL on older firmware).

        ``pitch_deg``: >= -135, <= 45.
        ``yaw_deg``: >= -180, <= 180.
        """
        return await self._run(
            "gimbal", {"pitch_deg": pitch_deg, "yaw_deg": yaw_deg}, ack_timeout_s
        )

    async def goto(
        self,
        *,
        lat_deg: float,
        lon_deg: float,
        alt_m: float,
        timeout_s: float | None = None,
        ack_timeout_s: float | None = None,
    ) -> R:
        """Fly to a latitude, longitude and altitude above home; done when there.

        ``lat_deg``: >= -90, <= 90.
        ``lon_deg``: >= -180, <= 180.
        ``alt_m``: >= 0.5, <= 1000.
        ``timeout_s``: > 0, <= 3600.
        """
        return await self._run(
            "goto",
            {"lat_deg": lat_deg, "lon_deg": lon_deg, "alt_m": alt_m, "timeout_s": timeout_s},
            ack_timeout_s,
        )

    async def hold(
        self,
        *,
        ack_timeout_s: float | None = None,
    ) -> R:
        """Stop and hold the current position (GUIDED); done when stopped."""
        return await self._run("hold", {}, ack_timeout_s)

    async def land(
        self,
        *,
        ack_timeout_s: float | None = None,
    ) -> R:
        """Land where it is; done when on the ground and disarmed."""
        return await self._run("land", {}, ack_timeout_s)

    async def log(
        self,
        *,
        record: dict[str, Any],
        ack_timeout_s: float | None = None,
    ) -> R:
        """Append a record to the vehicle's flight log (JSON lines, with the position).

        ``record``: length <= 64.
        """
        return await self._run("log", {"record": record}, ack_timeout_s)

    async def mission(
        self,
        *,
        waypoints: list[a.Waypoint],
        takeoff_alt_m: float | None = None,
        rtl: bool = True,
        ack_timeout_s: float | None = None,
    ) -> R:
        """Upload a waypoint mission; done when the autopilot accepted every item.

        ``waypoints``: length >= 1, length <= 700.
        ``takeoff_alt_m``: >= 0.5, <= 1000.
        """
        return await self._run(
            "mission",
            {"waypoints": waypoints, "takeoff_alt_m": takeoff_alt_m, "rtl": rtl},
            ack_timeout_s,
        )

    async def mission_start(
        self,
        *,
        first_item: int = 0,
        wait: bool = False,
        timeout_s: float | None = None,
        ack_timeout_s: float | None = None,
    ) -> R:
        """Fly the uploaded mission in AUTO (arming and taking off first when on the
        ground).

        ``first_item``: >= 0, <= 700.
        ``timeout_s``: > 0, <= 3600.
        """
        return await self._run(
            "mission_start",
            {"first_item": first_item, "wait": wait, "timeout_s": timeout_s},
            ack_timeout_s,
        )

    async def move_by(
        self,
        *,
        forward_m: float = 0.0,
        right_m: float = 0.0,
        down_m: float = 0.0,
        yaw_deg: float = 0.0,
        timeout_s: float | None = None,
        tolerance_m: float | None = None,
        ack_timeout_s: float | None = None,
    ) -> R:
        """Move by a body-frame offset (forward, right, down), turning by ``yaw_deg``.

        ``forward_m``: >= -10000, <= 10000.
        ``right_m``: >= -10000, <= 10000.
        ``down_m``: >= -10000, <= 10000.
        ``yaw_deg``: >= -360, <= 360.
        ``timeout_s``: > 0, <= 3600.
        ``tolerance_m``: >= 0.03, <= 50.
        """
        return await self._run(
            "move_by",
            {
                "forward_m": forward_m,
                "right_m": right_m,
                "down_m": down_m,
                "yaw_deg": yaw_deg,
                "timeout_s": timeout_s,
                "tolerance_m": tolerance_m,
            },
            ack_timeout_s,
        )

    async def rtl(
        self,
        *,
        ack_timeout_s: float | None = None,
    ) -> R:
        """Return to launch and land; done when landed and disarmed at home."""
        return await self._run("rtl", {}, ack_timeout_s)

    async def set_mode(
        self,
        *,
        mode: str,
        ack_timeout_s: float | None = None,
    ) -> R:
        """Change the flight mode; done when the heartbeat shows it.

        ``mode``: length >= 1, length <= 24.
        """
        return await self._run("set_mode", {"mode": mode}, ack_timeout_s)

    async def set_param(
        self,
        *,
        name: str,
        value: float,
        ack_timeout_s: float | None = None,
    ) -> R:
        """Set an autopilot parameter (PARAM_SET), done when its PARAM_VALUE echoes the
        value.

        ``name``: matching '^[A-Z][A-Z0-9_]{0,15}$'.
        ``value``: >= -3.4e+38, <= 3.4e+38.
        """
        return await self._run("set_param", {"name": name, "value": value}, ack_timeout_s)

    async def set_position(
        self,
        *,
        north_m: float = 0.0,
        east_m: float = 0.0,
        down_m: float = 0.0,
        frame: Literal["local", "body_offset"] = "local",
        yaw_deg: float | None = None,
        timeout_s: float | None = None,
        tolerance_m: float | None = None,
        ack_timeout_s: float | None = None,
    ) -> R:
        """Fly to a LOCAL_NED position (or an offset in the body frame); done when there.

        ``north_m``: >= -10000, <= 10000.
        ``east_m``: >= -10000, <= 10000.
        ``down_m``: >= -10000, <= 10000.
        ``yaw_deg``: >= -360, <= 360.
        ``timeout_s``: > 0, <= 3600.
        ``tolerance_m``: >= 0.03, <= 50.
        """
        return await self._run(
            "set_position",
            {
                "north_m": north_m,
                "east_m": east_m,
                "down_m": down_m,
                "frame": frame,
                "yaw_deg": yaw_deg,
                "timeout_s": timeout_s,
                "tolerance_m": tolerance_m,
            },
            ack_timeout_s,
        )

    async def set_servo(
        self,
        *,
        channel: int,
        pwm: int,
        ack_timeout_s: float | None = None,
    ) -> R:
        """Set a servo output to a PWM value (DO_SET_SERVO).

        ``channel``: >= 1, <= 32.
        ``pwm``: >= 500, <= 2500.
        """
        return await self._run("set_servo", {"channel": channel, "pwm": pwm}, ack_timeout_s)

    async def set_speed(
        self,
        *,
        ground_m_s: float | None = None,
        air_m_s: float | None = None,
        ack_timeout_s: float | None = None,
    ) -> R:
        """Set the horizontal speed of position targets (DO_CHANGE_SPEED); done on its ack.

        ``ground_m_s``: > 0, <= 50.
        ``air_m_s``: > 0, <= 50.
        """
        return await self._run(
            "set_speed", {"ground_m_s": ground_m_s, "air_m_s": air_m_s}, ack_timeout_s
        )

    async def set_velocity(
        self,
        *,
        north_m_s: float = 0.0,
        east_m_s: float = 0.0,
        down_m_s: float = 0.0,
        yaw_rate_deg_s: float = 0.0,
        frame: Literal["local", "body"] = "local",
        hold_heading: bool = True,
        ack_timeout_s: float | None = None,
    ) -> R:
        """Fly at a velocity (local NED or body frame); done when the velocity is reached.

        ``north_m_s``: >= -50, <= 50.
        ``east_m_s``: >= -50, <= 50.
        ``down_m_s``: >= -50, <= 50.
        ``yaw_rate_deg_s``: >= -180, <= 180.
        """
        return await self._run(
            "set_velocity",
            {
                "north_m_s": north_m_s,
                "east_m_s": east_m_s,
                "down_m_s": down_m_s,
                "yaw_rate_deg_s": yaw_rate_deg_s,
                "frame": frame,
                "hold_heading": hold_heading,
            },
            ack_timeout_s,
        )

    async def set_yaw(
        self,
        *,
        heading_deg: float,
        relative: bool = False,
        rate_deg_s: float = 30.0,
        ack_timeout_s: float | None = None,
    ) -> R:
        """Turn to a heading (or by an angle, ``relative``); done when the heading is
        reached.

        ``heading_deg``: >= -360, <= 360.
        ``rate_deg_s``: > 0, <= 360.
        """
        return await self._run(
            "set_yaw",
            {"heading_deg": heading_deg, "relative": relative, "rate_deg_s": rate_deg_s},
            ack_timeout_s,
        )

    async def spray(
        self,
        *,
        on: bool = True,
        rate: float | None = None,
        ack_timeout_s: float | None = None,
    ) -> R:
        """Sprayer on/off (DO_SPRAYER); ``rate`` drives the pump servo channel configured.

        ``rate``: >= 0, <= 1.
        """
        return await self._run("spray", {"on": on, "rate": rate}, ack_timeout_s)

    async def start_mission(
        self,
        *,
        agent: str = "",
        ack_timeout_s: float | None = None,
    ) -> R:
        """Start a waiting mission agent (``agent``: its name or kind; "" any), via the
        status.

        ``agent``: matching '^([a-z0-9][a-z0-9-]{0,31})?$'.
        """
        return await self._run("start_mission", {"agent": agent}, ack_timeout_s)

    async def stop_agents(
        self,
        *,
        reason: str = "",
        ack_timeout_s: float | None = None,
    ) -> R:
        """Tell every agent of this vehicle to stop (thesis: end of the mission).

        ``reason``: length <= 200.
        """
        return await self._run("stop_agents", {"reason": reason}, ack_timeout_s)

    async def takeoff(
        self,
        *,
        alt_m: float = 10.0,
        ack_timeout_s: float | None = None,
    ) -> R:
        """Take off in GUIDED to ``alt_m`` above home; done when the altitude is reached.

        ``alt_m``: >= 0.5, <= 1000.
        """
        return await self._run("takeoff", {"alt_m": alt_m}, ack_timeout_s)
