"""Safety in the vehicle core, paired with the sim core: link loss, controller loss,
priority arbitration between sources, and the agent's own limits."""

from __future__ import annotations

import math

import pytest
from pairing import Pair

from fabric.arguments import Args
from vehicles import mavlink as mav
from vehicles.agent.config import ControllerLoss, Safety, VehicleConfig
from vehicles.agent.flow import Context, Flow, Sleep
from vehicles.agent.registry import REGISTRY, Registry
from vehicles.geo import offset_to_latlon
from vehicles.mavlink import CopterMode
from vehicles.sim.config import VehicleConfig as SimConfig
from vehicles.sim.vehicle import SimVehicle

LINK_LOST = "autopilot link lost"


def config(**kw: object) -> VehicleConfig:
    return VehicleConfig(id="1", system_id=1, arm_wait_s=30.0, **kw)  # type: ignore[arg-type]


def flying(alt_m: float = 5.0, cfg: VehicleConfig | None = None, **kw: object) -> Pair:
    pair = Pair(cfg or config(), SimConfig(sysid=1, ekf_delay_s=3.0))
    pair.airborne(alt_m, **kw)
    return pair


def statuses_after(pair: Pair, since: int) -> list[str]:
    return [t.sample.link for t in pair.telemetry[since:] if t.topic == "status"]  # type: ignore[attr-defined]


# --- autopilot link ----------------------------------------------------------------------


def test_link_loss_is_reported_within_2_s_and_fails_the_running_command() -> None:
    pair = flying()
    moving = pair.send("move_by", {"forward_m": 40.0})
    pair.run(1.0)
    mark = len(pair.telemetry)
    pair.link_up = False
    cut = pair.t
    pair.run_until(lambda: "lost" in statuses_after(pair, mark), 5.0)
    assert pair.t - cut <= 2.0
    assert pair.status().link == "lost"
    ack = pair.terminal(moving)
    assert ack is not None
    assert (ack.status, ack.detail) == ("failed", LINK_LOST)


@pytest.mark.parametrize("phase", [0.0, 0.3, 0.6, 0.95])
def test_link_loss_is_reported_within_2_s_wherever_the_cut_falls(phase: float) -> None:
    pair = flying()
    pair.run_until(lambda: pair.core.model.heartbeat_at == pair.t, 1.5)  # a heartbeat now
    pair.run(phase)
    pair.link_up = False
    cut = pair.t
    pair.run_until(lambda: pair.status().link == "lost", 3.0)
    assert pair.status().link == "lost"
    assert pair.t - cut <= 2.0


def test_a_missed_heartbeat_while_telemetry_flows_is_not_a_link_loss() -> None:
    pair = flying()
    mark = len(pair.telemetry)
    pair.drop_heartbeats = 2
    pair.run(4.0)
    assert "lost" not in statuses_after(pair, mark)


def test_while_the_link_is_lost_commands_are_rejected_with_that_reason() -> None:
    pair = flying()
    pair.link_up = False
    pair.run(2.5)
    for name, args in [("move_by", {"forward_m": 1.0}), ("rtl", {}), ("get_position", {})]:
        ack = pair.command(name, args, max_s=1.0)
        assert ack.status == "rejected"
        assert ack.detail.startswith(LINK_LOST)
    assert pair.core.status().rejected["link"] == 3
    for name, args in [("get_state", {}), ("log", {"record": {"x": 1}})]:
        assert pair.command(name, args, max_s=1.0).status == "done", name  # no autopilot needed


def test_after_the_link_returns_telemetry_resumes_and_commands_work_again() -> None:
    pair = flying()
    pair.link_up = False
    pair.run(3.0)
    assert pair.status().link == "lost"
    pair.link_up = True
    pair.run_until(lambda: pair.status().link == "ok", 2.0)
    assert pair.status().link == "ok"
    mark = len(pair.telemetry)
    pair.run(1.0)
    assert any(t.topic == "position" for t in pair.telemetry[mark:])
    ack = pair.command("move_by", {"forward_m": 3.0})
    assert ack.status == "done", ack
    assert pair.command("get_position").status == "done"


def test_a_transport_failure_is_a_link_loss_at_once() -> None:
    pair = flying()
    moving = pair.send("move_by", {"forward_m": 40.0})
    pair.link_up = False
    pair._effects(pair.core.handle_link_down(pair.t))
    assert pair.status().link == "lost"
    ack = pair.terminal(moving)
    assert ack is not None
    assert ack.status == "failed"


# --- controller loss ---------------------------------------------------------------------


def loss_config(rtl_after_s: float = 4.0) -> VehicleConfig:
    return config(controller_loss=ControllerLoss(rtl_after_s=rtl_after_s))


def test_the_vanished_controller_is_replaced_by_hold_then_rtl() -> None:
    pair = flying(cfg=loss_config(4.0), source="vision", priority=10)
    moving = pair.send("move_by", {"forward_m": 40.0}, source="vision", priority=10)
    pair.run(2.0)
    assert pair.status().controller == "vision"
    gone = pair.t
    pair._effects(pair.core.handle_agent("vision", False, pair.t))
    ack = pair.terminal(moving)
    assert ack is not None
    assert ack.status == "failed"
    assert "vision holding motion control went offline" in ack.detail
    hold = next(a for a in pair.acks if a.command == "hold" and a.source == "vehicle")
    assert pair.wait_terminal(hold.id, 15.0).status == "done"
    assert math.hypot(*pair.sim.airframe.vel_ned) < 0.3
    assert pair.sim.ctl.mode == CopterMode.GUIDED
    pair.run_until(lambda: pair.sim.ctl.mode == CopterMode.RTL, 10.0)
    assert pair.sim.ctl.mode == CopterMode.RTL
    assert pair.t - gone == pytest.approx(4.0, abs=0.1)
    rtl = next(a for a in pair.acks if a.command == "rtl" and a.source == "vehicle")
    assert pair.wait_terminal(rtl.id, 120.0).status == "done"
    assert not pair.sim.armed


def test_a_gcs_source_that_vanishes_gets_a_hold_but_no_rtl() -> None:
    pair = flying(cfg=loss_config(2.0), source="operator")
    pair.send("move_by", {"forward_m": 40.0}, source="operator")
    pair.run(1.0)
    pair._effects(pair.core.handle_agent("operator", False, pair.t))
    pair.run(10.0)
    assert [a.command for a in pair.issued("vehicle")] == ["hold"]
    assert pair.sim.ctl.mode == CopterMode.GUIDED
    assert pair.sim.armed


def test_a_source_that_never_commanded_motion_vanishing_changes_nothing() -> None:
    pair = flying(cfg=loss_config(1.0), source="vision")
    assert pair.command("get_position", source="ndvi").status == "done"
    pair._effects(pair.core.handle_agent("ndvi", False, pair.t))
    pair._effects(pair.core.handle_agent("stranger", False, pair.t))
    pair.run(3.0)
    assert pair.of("vehicle") == []


def test_the_controller_vanishing_after_its_lease_is_still_a_controller_loss() -> None:
    """As PX4's offboard loss: whenever it stops, not only within the 3 s lease."""
    pair = flying(cfg=loss_config(2.0), source="vision")
    assert pair.command("set_position", {"north_m": 3.0, "down_m": -5.0},
                        source="vision").status == "done"  # fmt: skip
    pair.run(5.0)  # 5 s after its last set_position finished: the lease is long over
    assert pair.core.executor.holder(pair.t) is None
    gone = pair.t
    pair._effects(pair.core.handle_agent("vision", False, pair.t))
    hold = next(a for a in pair.of("vehicle") if a.command == "hold")
    assert pair.wait_terminal(hold.id, 15.0).status == "done"
    pair.run_until(lambda: pair.sim.ctl.mode == CopterMode.RTL, 10.0)
    assert pair.sim.ctl.mode == CopterMode.RTL
    assert pair.t - gone == pytest.approx(2.0, abs=0.1)


def test_after_its_lease_the_controller_vanishing_outside_guided_changes_nothing() -> None:
    pair = flying(cfg=loss_config(1.0), source="vision")
    pair.pilot_mode(CopterMode.LOITER)  # a pilot flies it now (or AUTO: the autopilot)
    pair.run_until(lambda: pair.core.model.custom_mode == CopterMode.LOITER, 3.0)
    pair.run(4.0)
    pair._effects(pair.core.handle_agent("vision", False, pair.t))
    pair.run(3.0)
    assert pair.of("vehicle") == []


def test_a_routed_ground_station_taking_over_ends_the_agents_responsibility() -> None:
    """Its setpoint in GUIDED took control: the agent that flew before vanishing later is
    no controller loss, and a pending controller-loss RTL does not fly over its head."""
    pair = flying(cfg=loss_config(3.0), source="vision")
    pair.run(4.0)  # vision's lease over: it stays the controlling source
    pair.routed("SET_POSITION_TARGET_LOCAL_NED", target_system=1, target_component=1,
                coordinate_frame=1, type_mask=mav.MASK_POSITION_ONLY, z=-5.0)  # fmt: skip
    pair._effects(pair.core.handle_agent("vision", False, pair.t))
    pair.run(5.0)
    assert pair.of("vehicle") == []
    assert pair.sim.ctl.mode == CopterMode.GUIDED


def test_landing_ends_the_controllers_responsibility() -> None:
    pair = flying(cfg=loss_config(1.0), source="vision")
    assert pair.command("land", source="vision").status == "done"
    pair.run(4.0)
    assert pair.core.executor.commander == ""
    pair._effects(pair.core.handle_agent("vision", False, pair.t))
    pair.run(2.0)
    assert pair.of("vehicle") == []


def test_another_source_taking_control_cancels_the_pending_rtl() -> None:
    pair = flying(cfg=loss_config(6.0), source="vision")
    pair.send("move_by", {"forward_m": 20.0}, source="vision")
    pair.run(1.0)
    pair._effects(pair.core.handle_agent("vision", False, pair.t))
    pair.run_until(lambda: pair.core.executor.holder(pair.t) is None, 5.0)  # hold's lease over
    ack = pair.command("move_by", {"right_m": 2.0}, source="operator")
    assert ack.status == "done", ack
    pair.run(8.0)
    assert not any(a.command == "rtl" for a in pair.of("vehicle"))
    assert pair.sim.ctl.mode == CopterMode.GUIDED


def test_the_lost_controller_coming_back_in_time_cancels_the_pending_rtl() -> None:
    pair = flying(cfg=loss_config(8.0), source="vision")
    pair.send("move_by", {"forward_m": 20.0}, source="vision")
    pair.run(1.0)
    pair._effects(pair.core.handle_agent("vision", False, pair.t))
    pair.run_until(lambda: pair.core.executor.holder(pair.t) is None, 5.0)  # hold's lease over
    pair._effects(pair.core.handle_agent("vision", True, pair.t))
    ack = pair.command("move_by", {"right_m": 2.0}, source="vision")
    assert ack.status == "done", ack
    pair.run(8.0)
    assert not any(a.command == "rtl" for a in pair.of("vehicle"))


def test_a_velocity_stream_that_stops_is_replaced_by_hold() -> None:
    pair = flying(cfg=loss_config(30.0), source="croprow")
    for _ in range(8):
        pair.send("set_velocity", {"north_m_s": 2.0}, source="croprow")
        pair.run(0.5)
    assert pair.sim.airframe.vel_ned[0] == pytest.approx(2.0, abs=0.3)
    assert pair.of("vehicle") == []  # streaming at 2 Hz: no hold
    stopped = pair.t
    pair.run_until(lambda: bool(pair.of("vehicle")), 5.0)
    assert pair.t - stopped == pytest.approx(1.5, abs=0.6)  # stream_timeout_s
    hold = pair.of("vehicle")[0]
    assert hold.command == "hold"
    assert pair.wait_terminal(hold.id, 15.0).status == "done"
    assert math.hypot(*pair.sim.airframe.vel_ned) < 0.3
    superseded = [a for a in pair.of("croprow") if a.status == "superseded"]
    assert superseded  # the stream coalesced: each new setpoint replaced the running one


def test_no_controller_loss_on_the_ground() -> None:
    pair = Pair(loss_config(1.0))
    assert pair.command("arm", source="vision").status == "done"
    pair._effects(pair.core.handle_agent("vision", False, pair.t))
    pair.run(3.0)
    assert not any(a.command == "rtl" for a in pair.of("vehicle"))


# --- priority arbitration ----------------------------------------------------------------


def test_lower_priority_motion_is_rejected_while_a_higher_one_holds_control() -> None:
    pair = flying(source="operator", priority=100)
    moving = pair.send("move_by", {"forward_m": 10.0}, source="operator", priority=100)
    refused = pair.command("move_by", {"right_m": 1.0}, source="croprow", priority=1)
    assert refused.status == "rejected"
    assert "held by operator" in refused.detail
    assert pair.command("get_position", source="croprow", priority=1).status == "done"
    assert pair.wait_terminal(moving, 30.0).status == "done"
    pair.run(2.0)
    again = pair.command("move_by", {"right_m": 1.0}, source="croprow", priority=1)
    assert again.status == "rejected"  # the lease (3 s after its last motion) still runs
    pair.run(1.5)
    assert pair.command("move_by", {"right_m": 1.0}, source="croprow", priority=1).status == "done"
    assert pair.status().controller == "croprow"


def test_higher_priority_preempts_and_takes_control() -> None:
    pair = flying(source="croprow", priority=1)
    moving = pair.send("move_by", {"forward_m": 30.0}, source="croprow", priority=1)
    pair.run(2.0)
    ack = pair.command("hold", source="operator", priority=100)
    assert ack.status == "done", ack
    lost = pair.terminal(moving)
    assert lost is not None
    assert lost.status == "superseded"
    assert "preempted by operator's hold" in lost.detail
    here = pair.sim.airframe.true_ned
    pair.run(3.0)
    assert math.dist(here, pair.sim.airframe.true_ned) < 0.5  # croprow's target is gone


def test_the_internal_safety_source_outranks_every_network_priority() -> None:
    pair = flying(cfg=loss_config(30.0), source="vision", priority=255)
    pair.send("move_by", {"forward_m": 30.0}, source="vision", priority=255)
    pair.run(1.0)
    pair._effects(pair.core.handle_agent("vision", False, pair.t))
    ack = pair.command("move_by", {"right_m": 1.0}, source="other", priority=255, max_s=1.0)
    assert ack.status == "rejected"
    assert "held by vehicle" in ack.detail


def test_rtl_from_any_source_is_accepted_during_the_vehicles_own_hold() -> None:
    """As ArduPilot takes RTL from any ground station at any time: a safety action is
    never refused for arbitration."""
    pair = flying(cfg=loss_config(30.0), source="vision", priority=200)
    pair.send("move_by", {"forward_m": 30.0}, source="vision", priority=200)
    pair.run(1.0)
    pair._effects(pair.core.handle_agent("vision", False, pair.t))
    hold = next(a for a in pair.of("vehicle") if a.command == "hold")
    assert pair.terminal(hold.id) is None  # still braking
    ack = pair.command("rtl", source="ndvi", max_s=120.0)
    assert ack.status == "done", ack
    assert pair.statuses(hold.id)[-1] == "superseded"
    assert not pair.sim.armed
    assert not any(a.command == "rtl" for a in pair.of("vehicle"))  # no second RTL


def test_land_from_a_low_priority_source_preempts_a_higher_ones_motion() -> None:
    pair = flying(source="operator", priority=100)
    moving = pair.send("move_by", {"forward_m": 30.0}, source="operator", priority=100)
    pair.run(1.0)
    assert pair.command("move_by", {"right_m": 1.0}, source="ndvi").status == "rejected"
    ack = pair.command("land", source="ndvi", max_s=120.0)
    assert ack.status == "done", ack
    assert pair.statuses(moving)[-1] == "superseded"
    assert pair.sim.ctl.mode == CopterMode.LAND


# --- the agent's own limits --------------------------------------------------------------

LIMITS = Safety(ceiling_m=30.0, radius_m=50.0, speed_cap_m_s=5.0)


def limited() -> Pair:
    return flying(cfg=config(safety=LIMITS))


@pytest.mark.parametrize(
    ("name", "args", "reason"),
    [
        ("takeoff", {"alt_m": 31.0}, "takeoff: altitude 31.0 m is above the ceiling of 30 m"),
        ("set_position", {"down_m": -40.0}, "above the ceiling of 30 m"),
        ("set_position", {"north_m": 60.0, "down_m": -5.0}, "beyond the radius of 50 m"),
        ("set_position", {"down_m": 2.0}, "below the floor of 0 m"),
        ("set_position", {"north_m": 60.0, "frame": "body_offset"}, "beyond the radius of 50 m"),
        ("set_position", {"down_m": 6.0, "frame": "body_offset"}, "below the floor"),
        ("move_by", {"forward_m": 55.0}, "move_by: 55 m from home is beyond the radius of 50 m"),
        ("move_by", {"down_m": -30.0}, "above the ceiling of 30 m"),
        ("move_by", {"down_m": 6.0}, "below the floor"),
        ("set_velocity", {"north_m_s": 4.0, "east_m_s": 4.0}, "exceeds the speed cap of 5 m/s"),
        ("set_speed", {"ground_m_s": 6.0}, "6.0 m/s exceeds the speed cap of 5 m/s"),
    ],
)
def test_commands_beyond_the_limits_are_rejected_naming_the_limit(
    name: str, args: dict[str, object], reason: str
) -> None:
    pair = limited()
    ack = pair.command(name, args, max_s=1.0)
    assert ack.status == "rejected"
    assert reason in ack.detail
    assert pair.core.status().rejected == {"safety": 1}


def test_goto_and_mission_beyond_the_radius_are_rejected() -> None:
    pair = limited()
    home = pair.sim.cfg.home
    far = offset_to_latlon(home.lat_deg, home.lon_deg, 0.0, 80.0)
    ack = pair.command("goto", {"lat_deg": far[0], "lon_deg": far[1], "alt_m": 10.0})
    assert ack.status == "rejected"
    assert "goto: 80 m from home is beyond the radius of 50 m" in ack.detail
    near = offset_to_latlon(home.lat_deg, home.lon_deg, 10.0, 0.0)
    wps = [{"lat_deg": near[0], "lon_deg": near[1], "alt_m": 10.0},
           {"lat_deg": far[0], "lon_deg": far[1], "alt_m": 10.0}]  # fmt: skip
    ack = pair.command("mission", {"waypoints": wps})
    assert ack.status == "rejected"
    assert "mission waypoint 1" in ack.detail
    ack = pair.command("goto", {"lat_deg": near[0], "lon_deg": near[1], "alt_m": 35.0})
    assert "above the ceiling" in ack.detail


def test_commands_within_the_limits_pass() -> None:
    pair = limited()
    assert pair.command("set_velocity", {"north_m_s": 3.0, "east_m_s": 3.0}).status == "done"
    assert pair.command("move_by", {"forward_m": 20.0}).status == "done"
    assert pair.core.status().rejected == {}


def test_a_ground_station_can_take_over_from_the_vehicles_own_rtl() -> None:
    pair = flying(cfg=loss_config(1.0), source="vision", priority=200)
    pair.send("move_by", {"forward_m": 30.0}, source="vision", priority=200)
    pair.run(1.0)
    pair._effects(pair.core.handle_agent("vision", False, pair.t))
    pair.run_until(lambda: pair.sim.ctl.mode == CopterMode.RTL, 20.0)
    rtl = next(a for a in pair.of("vehicle") if a.command == "rtl")
    refused = pair.command("hold", source="croprow", priority=255, max_s=1.0)
    assert refused.status == "rejected"
    assert "held by vehicle" in refused.detail
    ack = pair.command("hold", source="operator", max_s=20.0)  # the GCS, at priority 0
    assert ack.status == "done", ack
    ended = pair.terminal(rtl.id)
    assert ended is not None
    assert ended.status == "superseded"
    assert "preempted by operator's hold" in ended.detail
    assert pair.sim.ctl.mode == CopterMode.GUIDED
    assert pair.sim.armed


def test_limits_are_checked_again_when_a_queued_command_starts() -> None:
    """Admission checks against where the copter is now; a queued move starts later,
    from wherever the moves before it went."""
    pair = limited()
    assert pair.command("move_by", {"forward_m": 40.0}).status == "done"
    assert pair.command("set_yaw", {"heading_deg": 180.0}).status == "done"
    turn = pair.send("set_yaw", {"heading_deg": 0.0})
    move = pair.send("move_by", {"forward_m": 20.0})  # facing south now: back towards home
    assert pair.wait_terminal(turn, 30.0).status == "done"
    ack = pair.wait_terminal(move, 1.0)  # facing north by then: 60 m out
    assert ack.status == "failed"
    assert "move_by: 60 m from home is beyond the radius of 50 m" in ack.detail
    n, e, _ = pair.sim.airframe.true_ned
    assert math.hypot(n, e) < 45.0


class SlowArgs(Args, frozen=True):
    seconds: float = 4.0


def slow_registry() -> Registry:
    registry = Registry()
    for name in REGISTRY.names():
        spec = REGISTRY.get(name)
        assert spec is not None
        registry.command(name, spec.args_type, kind=spec.kind,
                         needs_link=spec.needs_link)(spec.handler)  # fmt: skip

    @registry.command("slow", SlowArgs)
    def slow(ctx: Context, args: SlowArgs) -> Flow:
        yield Sleep(args.seconds)
        return {"slept": args.seconds}

    @registry.command("crash", SlowArgs, kind="motion")
    def crash(ctx: Context, args: SlowArgs) -> Flow:
        yield Sleep(args.seconds)
        return {"ratio": 1 / 0}

    return registry


def test_a_plugin_command_that_crashes_fails_and_the_vehicle_agent_goes_on() -> None:
    pair = Pair(config(), SimConfig(sysid=1, ekf_delay_s=3.0), registry=slow_registry())
    pair.airborne(3.0)
    ack = pair.command("crash", {"seconds": 0.5})
    assert ack.status == "failed"
    assert ack.detail == "internal error: ZeroDivisionError: division by zero"
    assert pair.command("move_by", {"forward_m": 2.0}).status == "done"


def test_a_preemption_from_the_queue_does_not_end_the_next_command_of_the_loser() -> None:
    pair = Pair(config(), SimConfig(sysid=1, ekf_delay_s=3.0), registry=slow_registry())
    pair.airborne(5.0, source="b")
    pair.run(3.5)
    slow_a = pair.send("slow", {"seconds": 4.0}, source="a", priority=10)
    move_a = pair.send("move_by", {"right_m": 2.0}, source="a", priority=10)
    pair.run(3.5)  # a's lease (taken when move_a was queued) lapses while slow_a runs
    move_b = pair.send("move_by", {"forward_m": 30.0}, source="b")
    slow_b = pair.send("slow", {"seconds": 2.0}, source="b")
    assert pair.statuses(move_b) == ["executing"]
    pair.wait_terminal(slow_a, 2.0)
    assert pair.terminal(move_b).status == "superseded"  # type: ignore[union-attr]
    assert pair.statuses(move_a)[:2] == ["queued", "executing"]  # it waited behind slow_a
    assert pair.wait_terminal(slow_b, 5.0).status == "done"
    assert pair.wait_terminal(move_a, 30.0).status == "done"


def reboot(pair: Pair) -> None:
    """The autopilot restarts: a fresh sim that knows nothing of our stream requests."""
    pair.sim = SimVehicle(pair.sim.cfg, pair.t)
    pair._to_core(pair.sim.connect(0, pair.t))
    pair.sim.connect(1, pair.t)


@pytest.mark.parametrize("outage_s", [0.5, 4.0])
def test_after_an_autopilot_reboot_streams_are_requested_again(outage_s: float) -> None:
    pair = Pair()
    pair.run(4.0)
    pair.link_up = False
    pair.run(outage_s)
    reboot(pair)
    pair.link_up = True
    mark = len(pair.telemetry)
    pair.run(8.0)
    assert pair.status().link == "ok"
    fresh = [t.sample for t in pair.telemetry[mark:] if t.topic == "position"]
    assert fresh
    assert fresh[-1].time_boot_s == pytest.approx(8.0, abs=0.5)  # type: ignore[attr-defined]
    assert pair.core.model.home_valid
    ack = pair.command("takeoff", {"alt_m": 3.0})
    assert ack.status == "done", ack


def test_a_controller_loss_rtl_due_while_the_link_is_down_happens_when_it_returns() -> None:
    pair = flying(cfg=loss_config(3.0), source="vision")
    pair.send("move_by", {"forward_m": 10.0}, source="vision")
    pair.run(1.0)
    pair._effects(pair.core.handle_agent("vision", False, pair.t))
    pair.run(0.2)
    pair.link_up = False
    pair.run(5.0)  # the RTL came due after the loss was noticed
    assert not any(a.command == "rtl" for a in pair.of("vehicle"))
    pair.link_up = True
    pair.run_until(lambda: pair.sim.ctl.mode == CopterMode.RTL, 5.0)
    rtl = next(a for a in pair.of("vehicle") if a.command == "rtl")
    assert pair.wait_terminal(rtl.id, 120.0).status == "done"


def test_a_controller_loss_rtl_cut_short_by_a_link_loss_is_flown_when_it_returns() -> None:
    pair = flying(cfg=loss_config(1.0), source="vision")
    pair.send("move_by", {"forward_m": 10.0}, source="vision")
    pair.run(1.0)
    pair._effects(pair.core.handle_agent("vision", False, pair.t))
    pair.run_until(lambda: pair.sim.ctl.mode == CopterMode.RTL, 10.0)
    pair.link_up = False
    pair.run(3.0)
    first = next(a for a in pair.issued("vehicle") if a.command == "rtl")
    assert pair.terminal(first.id).status == "failed"  # type: ignore[union-attr]
    pair.link_up = True
    pair.run_until(lambda: len([a for a in pair.issued("vehicle") if a.command == "rtl"]) > 1, 5)
    second = [a for a in pair.issued("vehicle") if a.command == "rtl"][-1]
    assert second.id != first.id  # tracked again (and holding motion control) until landed
    assert pair.wait_terminal(second.id, 120.0).status == "done"
    assert not pair.sim.armed


def test_a_pilot_changing_mode_during_the_hold_cancels_the_controller_loss_rtl() -> None:
    pair = flying(cfg=loss_config(4.0), source="vision")
    pair.send("move_by", {"forward_m": 10.0}, source="vision")
    pair.run(1.0)
    pair._effects(pair.core.handle_agent("vision", False, pair.t))
    hold = next(a for a in pair.of("vehicle") if a.command == "hold")
    assert pair.wait_terminal(hold.id, 15.0).status == "done"
    pair.pilot_mode(CopterMode.LOITER)
    pair.run(8.0)
    assert not any(a.command == "rtl" for a in pair.of("vehicle"))
    assert pair.sim.ctl.mode == CopterMode.LOITER


def test_a_stream_that_stops_while_its_setpoint_still_runs_ends_that_setpoint() -> None:
    pair = flying(cfg=loss_config(30.0), source="croprow")
    fast = pair.send("set_velocity", {"north_m_s": 10.0}, source="croprow")  # ~4 s to reach
    pair.run_until(lambda: bool(pair.of("vehicle")), 3.0)
    ack = pair.terminal(fast)
    assert ack is not None
    assert ack.status == "failed"
    assert ack.detail == "croprow's velocity stream stopped"
    hold = pair.of("vehicle")[0]
    assert pair.wait_terminal(hold.id, 15.0).status == "done"


def test_a_stopped_stream_is_followed_by_rtl_like_a_vanished_controller() -> None:
    pair = flying(cfg=loss_config(3.0), source="croprow")
    pair.send("set_velocity", {"north_m_s": 2.0}, source="croprow")
    pair.run_until(lambda: bool(pair.of("vehicle")), 3.0)
    held = pair.t
    pair.run_until(lambda: pair.sim.ctl.mode == CopterMode.RTL, 10.0)
    assert pair.sim.ctl.mode == CopterMode.RTL
    assert pair.t - held == pytest.approx(3.0, abs=0.1)
