"""The vehicle agent's fence, on the position whatever the command: a table of the fence
core's decisions, then paired with the sim core (velocity streams stopped at the fence,
brake and hold, then RTL), and the push of the autopilot's own FENCE_* parameters."""

from __future__ import annotations

import logging
import math

import pytest
from pairing import Pair

from vehicles import mavlink as mav
from vehicles.agent.config import ControllerLoss, Safety, VehicleConfig
from vehicles.agent.core import MavOut, VehicleCore
from vehicles.agent.fence import BACKUP_M, Fence, FenceParams
from vehicles.agent.model import AutopilotModel
from vehicles.mavlink import CopterMode

LIMITS = Safety(ceiling_m=20.0, radius_m=50.0)


def model(
    alt: float = 5.0, north: float = 0.0, mode: int = CopterMode.GUIDED, armed: bool = True,
    landed_state: int = mav.LandedState.IN_AIR,
) -> AutopilotModel:  # fmt: skip
    m = AutopilotModel(system_id=1, armed=armed, custom_mode=mode, landed_state=landed_state)
    m.alt_rel_m, m.north_m = alt, north
    return m


# --- the fence core, by table --------------------------------------------------------------


@pytest.mark.parametrize(
    ("m", "breach"),
    [
        (model(alt=20.9, north=50.9), ""),  # a target at the limit overshooting a little
        (model(alt=21.5), "altitude 21.5 m is above the ceiling of 20 m"),
        (model(north=51.5), "52 m from home is beyond the radius of 50 m"),
        (model(alt=-1.5), "altitude -1.5 m is below the floor of 0 m"),
        (model(alt=-0.5), ""),  # barometer noise
        (model(alt=30.0, mode=CopterMode.RTL), ""),  # RTL is already the fence's action
        (model(alt=30.0, mode=CopterMode.LAND), ""),
        (model(alt=30.0, mode=CopterMode.LOITER), ""),  # a pilot flies: the autopilot's fence
        (model(alt=30.0, mode=CopterMode.AUTO), "above the ceiling"),
        (model(alt=30.0, armed=False), ""),
        (model(alt=30.0, landed_state=mav.LandedState.ON_GROUND), ""),
        (model(alt=30.0, landed_state=mav.LandedState.LANDING), ""),
    ],
)  # fmt: skip
def test_what_is_a_breach(m: AutopilotModel, breach: str) -> None:
    found = Fence(LIMITS).check(m)
    assert (breach in found) if breach else found == ""


def test_a_home_heard_before_any_position_is_no_breach() -> None:
    """An agent restarted in flight hears HOME_POSITION before GLOBAL_POSITION_INT: its
    latitude and longitude are still 0 (thousands of km from home), not a breach."""
    m = model()
    m.home_valid, m.home_lat_deg, m.home_lon_deg = True, -35.36, 149.16
    assert Fence(LIMITS).check(m) == ""
    m.lat_deg, m.lon_deg, m.position_at = -35.36, 149.16, 1.0
    assert Fence(LIMITS).check(m) == ""


def test_a_breach_is_reported_once_until_back_inside_or_past_the_backup_fence() -> None:
    fence = Fence(LIMITS)
    assert "above the ceiling" in fence.check(model(alt=22.0))
    assert fence.check(model(alt=24.0)) == ""  # the same breach
    assert fence.check(model(alt=22.0 + BACKUP_M + 1)) == (
        f"altitude {23.0 + BACKUP_M:.1f} m is above the ceiling of 20 m (and 20 m beyond the "
        "last breach)"
    )
    assert fence.check(model(alt=19.0)) == ""  # back inside: armed again
    assert "above the ceiling" in fence.check(model(alt=21.1))
    assert fence.check(model(alt=30.0, landed_state=mav.LandedState.ON_GROUND)) == ""
    assert "above the ceiling" in fence.check(model(alt=21.1))  # landed: armed again


def test_the_first_limit_breached_is_named_when_several_are() -> None:
    found = Fence(LIMITS).check(model(alt=25.0, north=60.0))
    assert found == "altitude 25.0 m is above the ceiling of 20 m"


# --- paired with the sim -------------------------------------------------------------------


def fenced(rtl_after_s: float = 30.0, **safety: object) -> Pair:
    limits = Safety(ceiling_m=20.0, radius_m=50.0, **safety)  # type: ignore[arg-type]
    cfg = VehicleConfig(id="1", system_id=1, arm_wait_s=30.0, safety=limits,
                        controller_loss=ControllerLoss(rtl_after_s=rtl_after_s))  # fmt: skip
    pair = Pair(cfg)
    pair.airborne(5.0, source="croprow")
    return pair


def stream(pair: Pair, seconds: float, track: list[tuple[float, float]], **velocity: float) -> None:
    """set_velocity at 5 Hz for ``seconds`` (``math.inf``: until the fence acts, at most
    30 s), recording (altitude, distance from home) as it flies."""
    for _ in range(round(min(seconds, 30.0) * 5)):
        pair.send("set_velocity", velocity, source="croprow")
        if seconds == math.inf and pair.of("vehicle"):
            return  # until the fence acts
        for _ in range(10):
            pair.step()
            n, e, d = pair.sim.airframe.true_ned
            track.append((-d, math.hypot(n, e)))


def test_a_climbing_velocity_stream_is_stopped_at_the_ceiling_then_rtl() -> None:
    pair = fenced()
    track: list[tuple[float, float]] = []
    stream(pair, 12.0, track, north_m_s=7.0, down_m_s=-3.0)
    assert max(alt for alt, _ in track) < 24.0  # not 100 m up
    assert max(dist for _, dist in track) < 50.0  # nor 267 m out
    hold = next(a for a in pair.of("vehicle") if a.command == "hold")
    assert pair.terminal(hold.id) is not None
    failed = [a for a in pair.of("croprow") if a.status == "failed"]
    assert failed
    assert failed[0].detail.startswith("fence breach: altitude 21.")
    refused = [a for a in pair.of("croprow") if a.status == "rejected"]
    assert refused  # the rest of the stream: the vehicle holds motion control
    assert all("held by vehicle" in a.detail for a in refused)
    pair.run_until(lambda: pair.sim.ctl.mode == CopterMode.RTL, 10.0)
    rtl = next(a for a in pair.of("vehicle") if a.command == "rtl")
    assert pair.wait_terminal(rtl.id, 120.0).status == "done"
    assert not pair.sim.armed
    assert math.hypot(*pair.sim.airframe.true_ned[:2]) < 1.0


def test_a_level_velocity_stream_is_stopped_at_the_radius() -> None:
    pair = fenced()
    track: list[tuple[float, float]] = []
    stream(pair, 12.0, track, north_m_s=7.0)
    assert max(dist for _, dist in track) < 60.0  # its braking distance at 7 m/s beyond
    pair.run_until(lambda: pair.sim.ctl.mode == CopterMode.RTL, 10.0)
    assert pair.sim.ctl.mode == CopterMode.RTL


def test_an_agents_land_during_the_breachs_hold_is_flown_not_overridden() -> None:
    pair = fenced()
    stream(pair, math.inf, [], north_m_s=7.0, down_m_s=-3.0)
    hold = next(a for a in pair.of("vehicle") if a.command == "hold")
    assert pair.terminal(hold.id) is None  # still braking
    ack = pair.command("land", source="ndvi", max_s=120.0)  # a safety action: accepted
    assert ack.status == "done", ack
    assert pair.statuses(hold.id)[-1] == "superseded"
    assert not any(a.command == "rtl" for a in pair.of("vehicle"))


def test_the_fence_does_not_fight_a_ground_station_that_took_over() -> None:
    pair = fenced()
    stream(pair, math.inf, [], north_m_s=7.0, down_m_s=-3.0)
    ack = pair.command("hold", source="operator", max_s=20.0)  # the GCS takes over
    assert ack.status == "done", ack
    ack = pair.command("set_position", {"north_m": 10.0, "down_m": -24.0}, source="operator")
    assert ack.status == "rejected"  # its targets are still checked on admission
    pair.run(5.0)
    assert not any(a.command == "rtl" for a in pair.of("vehicle"))
    assert pair.sim.ctl.mode == CopterMode.GUIDED


def test_the_fence_does_not_fight_a_routed_ground_station_either() -> None:
    pair = fenced()
    pair.routed("SET_POSITION_TARGET_LOCAL_NED", target_system=1, target_component=1,
                coordinate_frame=1, type_mask=mav.MASK_POSITION_ONLY, z=-25.0)  # fmt: skip
    pair.run_until(lambda: pair.alt > 22.0, 30.0)
    pair.run(2.0)
    assert pair.alt > 22.0
    assert pair.of("vehicle") == []  # the pilot flies it above the ceiling: its call


def test_limits_within_the_fence_fly_as_before() -> None:
    pair = fenced()
    track: list[tuple[float, float]] = []
    stream(pair, 3.0, track, north_m_s=5.0, down_m_s=-2.0)
    assert pair.of("vehicle") == []
    assert max(alt for alt, _ in track) < 20.0


# --- the autopilot's own fence -------------------------------------------------------------


def param_value(name: str, value: float) -> object:
    return mav.message(
        "PARAM_VALUE", param_id=name.encode(), param_value=value,
        param_type=mav.MavParamType.REAL32, param_count=1, param_index=0,
    )  # fmt: skip


def test_the_fence_parameters_are_set_in_order_and_confirmed() -> None:
    push = FenceParams(LIMITS)
    m = model()
    first = push.due(m, 0.0)
    assert [mav.text_of(p.param_id) for p in first] == [
        "FENCE_TYPE", "FENCE_ALT_MAX", "FENCE_RADIUS", "FENCE_ACTION"]  # fmt: skip
    assert [p.param_value for p in first] == [3.0, 20.0, 50.0, 1.0]
    assert push.due(m, 0.5) == []  # waits for the echoes
    for p in first:
        push.on_value(param_value(mav.text_of(p.param_id), p.param_value))
    (enable,) = push.due(m, 0.6)  # the fence is enabled once its limits are in place
    assert (mav.text_of(enable.param_id), enable.param_value) == ("FENCE_ENABLE", 1.0)
    push.on_value(param_value("FENCE_ENABLE", 1.0))
    assert push.done
    assert push.due(m, 5.0) == []
    push.reset()  # the link came back (the autopilot may have rebooted): again
    assert len(push.due(m, 6.0)) == 4


def heartbeat(autopilot: mav.Codec) -> bytes:
    return autopilot.pack(
        "HEARTBEAT", type=mav.MAV_TYPE_QUADROTOR, autopilot=mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode=0, custom_mode=CopterMode.GUIDED, system_status=3, mavlink_version=3,
    )  # fmt: skip


def test_an_autopilot_that_does_not_answer_param_set_is_logged_and_left(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """An autopilot without parameters (as `uav sim` was): the push gives up after its
    tries, says so, and the agent goes on."""
    cfg = VehicleConfig(id="1", system_id=1, safety=Safety(autopilot_fence=True))
    core = VehicleCore(cfg, 0.0)
    autopilot = mav.Codec(1, 1)
    beat = heartbeat(autopilot)
    sent: list[object] = []
    with caplog.at_level(logging.WARNING):
        for step in range(120):  # 6 s, a heartbeat every 0.05 s, nothing else answered
            now = step * 0.05
            effects = core.handle_mavlink(autopilot.parse(beat), now) + core.tick(now)
            sent += [e.msg for e in effects if isinstance(e, MavOut)]
    sets = [m for m in sent if m.get_type() == "PARAM_SET"]  # type: ignore[attr-defined]
    assert len(sets) == 3 * 4  # three tries of the four limits; never FENCE_ENABLE
    assert "the autopilot did not confirm FENCE_TYPE, FENCE_ALT_MAX" in caplog.text
    assert "the vehicle agent's fence still applies" in caplog.text
    assert core.model.link_up


def test_the_fence_parameters_are_pushed_to_an_autopilot_that_echoes_them() -> None:
    limits = Safety(autopilot_fence=True, ceiling_m=40.0, radius_m=80.0)
    cfg = VehicleConfig(id="1", system_id=1, safety=limits)
    core = VehicleCore(cfg, 0.0)
    autopilot = mav.Codec(1, 1)
    beat = heartbeat(autopilot)
    echoed: dict[str, float] = {}
    for step in range(60):
        now = step * 0.05
        effects = core.handle_mavlink(autopilot.parse(beat), now) + core.tick(now)
        for msg in [e.msg for e in effects if isinstance(e, MavOut)]:
            if msg.get_type() == "PARAM_SET":
                name = mav.text_of(msg.param_id)
                echoed[name] = msg.param_value
                echo = autopilot.pack("PARAM_VALUE", param_id=name.encode(),
                                      param_value=msg.param_value, param_type=msg.param_type,
                                      param_count=1, param_index=0)  # fmt: skip
                core.handle_mavlink(autopilot.parse(echo), now)
    assert echoed == {"FENCE_TYPE": 3.0, "FENCE_ALT_MAX": 40.0, "FENCE_RADIUS": 80.0,
                      "FENCE_ACTION": 1.0, "FENCE_ENABLE": 1.0}  # fmt: skip
    assert core.fence_params is not None
    assert core.fence_params.done


def test_the_fence_is_pushed_to_an_autopilot_that_answers() -> None:
    """`uav sim` keeps ArduCopter's FENCE_* parameters: the push completes, enable last."""
    cfg = VehicleConfig(id="1", system_id=1, safety=Safety(autopilot_fence=True))
    pair = Pair(cfg)
    pair.run(6.0)
    values = pair.sim.params.store.values
    assert values["FENCE_ENABLE"] == 1.0
    sets = [mav.text_of(m.param_id) for m in pair.to_autopilot if m.get_type() == "PARAM_SET"]
    assert sets[-1] == "FENCE_ENABLE"
    assert sets.count("FENCE_ENABLE") == 1
