"""`uav gcs`'s core on bytes: each vehicle's systems learned from its stream, ground
stations' messages routed by target system (broadcast to all, heartbeats to all), frames
forwarded as they came, and two vehicles on one system id reported."""

from __future__ import annotations

from typing import Any

from vehicles.gcs.hub import Hub
from vehicles.mavlink import MAV_AUTOPILOT_INVALID, Codec

QGC = Codec(255, 190)


def autopilot(system: int) -> bytes:
    return Codec(system, 1).pack("HEARTBEAT", autopilot=3, type=2)


def from_gcs(name: str, **fields: Any) -> list[Any]:
    return Codec(0, 0).parse(QGC.pack(name, **fields))


def hub_of(*fleet: tuple[str, int]) -> Hub:
    hub = Hub()
    for vehicle, system in fleet:
        hub.add(vehicle)
        hub.from_vehicle(vehicle, autopilot(system))
    return hub


def test_a_vehicles_stream_is_parsed_in_order_and_its_system_learned() -> None:
    hub = Hub()
    hub.add("a")
    codec = Codec(7, 1)
    payload = codec.pack("HEARTBEAT", autopilot=3) + codec.pack("ATTITUDE", roll=0.5)
    msgs, notices = hub.from_vehicle("a", payload)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT", "ATTITUDE"]
    assert notices == ["vehicle a is MAVLink system 7"]
    assert hub.systems("a") == {7}
    assert hub.from_vehicle("a", codec.pack("HEARTBEAT", autopilot=3))[1] == []  # once


def test_a_frame_split_across_two_puts_still_parses() -> None:
    hub = Hub()
    hub.add("a")
    frame = Codec(7, 1).pack("ATTITUDE", roll=0.5)
    assert hub.from_vehicle("a", frame[:9])[0] == []
    (msg,) = hub.from_vehicle("a", frame[9:])[0]
    assert msg.get_type() == "ATTITUDE"


def test_a_targeted_message_goes_to_its_vehicle_only_as_it_came() -> None:
    hub = hub_of(("1", 1), ("2", 2), ("3", 3))
    (msg,) = from_gcs("COMMAND_LONG", target_system=2, target_component=1, command=400)
    assert hub.to_vehicles([msg]) == [("2", bytes(msg.get_msgbuf()))]


def test_heartbeats_and_broadcasts_go_to_every_vehicle_once() -> None:
    hub = hub_of(("1", 1), ("2", 2), ("3", 3))
    msgs = from_gcs("HEARTBEAT", autopilot=MAV_AUTOPILOT_INVALID, type=6)
    msgs += from_gcs("COMMAND_LONG", target_system=0, command=512)
    routed = hub.to_vehicles(msgs)
    assert sorted(v for v, _ in routed) == ["1", "1", "2", "2", "3", "3"]
    assert len(set(routed)) == len(routed)  # nothing twice


def test_a_message_for_a_system_nobody_showed_is_dropped() -> None:
    hub = hub_of(("1", 1))
    assert hub.to_vehicles(from_gcs("PARAM_REQUEST_LIST", target_system=9)) == []
    assert hub.dropped == 1


def test_a_vehicle_that_left_gets_nothing_more() -> None:
    hub = hub_of(("1", 1), ("2", 2))
    hub.remove("2")
    assert [v for v, _ in hub.to_vehicles(from_gcs("HEARTBEAT"))] == ["1"]
    assert hub.from_vehicle("2", autopilot(2)) == ([], [])


def test_two_vehicles_on_one_system_id_are_reported_once_and_both_reached() -> None:
    hub = Hub()
    for vehicle in ("a", "b"):
        hub.add(vehicle)
    hub.from_vehicle("a", autopilot(1))
    _, notices = hub.from_vehicle("b", autopilot(1))
    assert any("vehicles a and b both speak as MAVLink system 1" in n for n in notices)
    assert hub.from_vehicle("b", autopilot(1))[1] == []
    routed = hub.to_vehicles(from_gcs("COMMAND_LONG", target_system=1, command=400))
    assert sorted(v for v, _ in routed) == ["a", "b"]


def test_a_ground_stations_heartbeat_on_a_vehicle_stream_is_no_vehicle() -> None:
    hub = Hub()
    hub.add("a")
    gcs_beat = Codec(255, 190).pack("HEARTBEAT", autopilot=MAV_AUTOPILOT_INVALID)
    assert hub.from_vehicle("a", gcs_beat)[1] == []
    assert hub.systems("a") == set()
