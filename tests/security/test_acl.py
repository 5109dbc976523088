"""The access rules as data: what each role may do, judged the way a zenoh 1.x router
judges them (default deny; allowed when an allow rule's key expression includes the
message's), and the generated router configs that zenoh accepts."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import zenoh
from hypothesis import given
from hypothesis import strategies as st
from support import ROOT, free_port

from fabric import acl, keys
from fabric.acl import Node
from fabric.authority import DEFAULT_AGENT_COMMANDS, make_node

DEPLOY = ROOT / "deploy"
TOPICS = keys.TELEMETRY_TOPICS


def allowed(node: Node, message: str, flow: acl.Flow, key: str) -> bool:
    rules = acl.policy_of(node).get((message, flow), [])
    return any(zenoh.KeyExpr(rule).includes(zenoh.KeyExpr(key)) for rule in rules)


VEHICLE_1 = Node("vehicle-1", "vehicle", vehicle="1")
CROPROW = Node("croprow-1", "agent", vehicles=("1",), commands=("move_by", "hold"))
FLEET_AGENT = Node("survey", "agent", commands=("rtl",))
OPERATOR = Node("operator", "operator")
VIEWER = Node("viewer", "viewer")


@pytest.mark.parametrize(
    ("node", "message", "flow", "key", "verdict"),
    [
        # a vehicle: its own commands in, its own telemetry/acks/state out
        (VEHICLE_1, "declare_subscriber", "ingress", "uav/1/cmd/*", True),
        (VEHICLE_1, "declare_subscriber", "ingress", "uav/2/cmd/*", False),
        (VEHICLE_1, "declare_subscriber", "ingress", "uav/*/cmd/*", False),
        (VEHICLE_1, "put", "egress", "uav/1/cmd/arm", True),
        (VEHICLE_1, "put", "egress", "uav/*/cmd/rtl", True),  # fleet commands reach it
        (VEHICLE_1, "put", "ingress", "uav/1/telemetry/position", True),
        (VEHICLE_1, "put", "ingress", "uav/2/telemetry/position", False),
        (VEHICLE_1, "put", "ingress", "uav/1/ack/croprow-1", True),
        (VEHICLE_1, "put", "ingress", "uav/1/cmd/arm", False),  # it does not command
        (VEHICLE_1, "put", "ingress", "uav/1/data/croprow/rows", False),
        (VEHICLE_1, "put", "ingress", "uav/1/data/vehicle/control", True),
        (VEHICLE_1, "declare_queryable", "ingress", "uav/1/state", True),
        (VEHICLE_1, "declare_queryable", "ingress", "uav/2/state", False),
        (VEHICLE_1, "reply", "ingress", "uav/2/state", False),
        (VEHICLE_1, "liveliness_token", "ingress", "uav/1/alive", True),
        (VEHICLE_1, "liveliness_token", "ingress", "agents/croprow-1/alive", False),
        (VEHICLE_1, "delete", "ingress", "uav/1/telemetry/position", False),
        # its MAVLink stream: from it out, ground stations' frames to it in
        (VEHICLE_1, "put", "ingress", "uav/1/mavlink/from", True),
        (VEHICLE_1, "put", "ingress", "uav/2/mavlink/from", False),
        (VEHICLE_1, "put", "ingress", "uav/1/mavlink/to", False),
        (VEHICLE_1, "declare_subscriber", "ingress", "uav/1/mavlink/to", True),
        (VEHICLE_1, "declare_subscriber", "ingress", "uav/2/mavlink/to", False),
        (VEHICLE_1, "put", "egress", "uav/1/mavlink/to", True),
        (VEHICLE_1, "put", "egress", "uav/2/mavlink/to", False),
        # a vision agent: its grant only
        (CROPROW, "put", "ingress", "uav/1/cmd/move_by", True),
        (CROPROW, "put", "ingress", "uav/1/cmd/arm", False),
        (CROPROW, "put", "ingress", "uav/2/cmd/move_by", False),
        (CROPROW, "put", "ingress", "uav/*/cmd/move_by", False),  # not fleet-wide
        (CROPROW, "put", "ingress", "uav/1/data/croprow/rows", True),  # <kind>-<vehicle>
        (CROPROW, "put", "ingress", "uav/1/data/croprow-1/rows", True),
        (CROPROW, "put", "ingress", "uav/1/data/ndvi/readings", False),
        (CROPROW, "put", "ingress", "uav/1/telemetry/status", False),
        (CROPROW, "declare_subscriber", "ingress", "uav/*/ack/croprow-1", True),
        (CROPROW, "declare_subscriber", "ingress", "uav/*/ack/operator", False),
        (CROPROW, "declare_subscriber", "ingress", "uav/1/cmd/*", False),
        (CROPROW, "declare_subscriber", "ingress", "uav/1/camera/front", True),
        (CROPROW, "query", "ingress", "uav/*/state", True),
        (CROPROW, "liveliness_token", "ingress", "agents/croprow-1/alive", True),
        (CROPROW, "liveliness_token", "ingress", "agents/operator/alive", False),
        (CROPROW, "query", "ingress", "@/**", False),  # the admin space
        (CROPROW, "declare_subscriber", "ingress", "uav/*/mavlink/from", True),  # telemetry
        (CROPROW, "put", "egress", "uav/1/mavlink/from", True),
        (CROPROW, "put", "ingress", "uav/1/mavlink/to", False),  # a command path
        (CROPROW, "declare_subscriber", "ingress", "uav/*/mavlink/to", False),
        (FLEET_AGENT, "put", "ingress", "uav/*/cmd/rtl", True),
        (FLEET_AGENT, "put", "ingress", "uav/7/cmd/rtl", True),
        (FLEET_AGENT, "put", "ingress", "uav/7/mavlink/to", False),
        # the operator commands everything, publishes no telemetry
        (OPERATOR, "put", "ingress", "uav/*/cmd/arm", True),
        (OPERATOR, "put", "ingress", "uav/3/cmd/takeoff", True),
        (OPERATOR, "put", "ingress", "uav/3/telemetry/gps", False),
        (OPERATOR, "declare_subscriber", "ingress", "uav/**", True),
        (OPERATOR, "declare_subscriber", "ingress", "**", False),
        (OPERATOR, "put", "ingress", "uav/2/mavlink/to", True),  # the ground station
        (OPERATOR, "put", "ingress", "uav/2/mavlink/from", False),
        (OPERATOR, "declare_subscriber", "ingress", "uav/*/mavlink/from", True),
        # a viewer reads
        (VIEWER, "declare_subscriber", "ingress", "uav/*/telemetry/*", True),
        (VIEWER, "put", "egress", "uav/1/telemetry/position", True),
        (VIEWER, "put", "ingress", "uav/1/cmd/get_state", False),
        (VIEWER, "liveliness_query", "ingress", "uav/*/alive", True),
        (VIEWER, "liveliness_token", "ingress", "agents/viewer/alive", False),
        (VIEWER, "declare_subscriber", "ingress", "uav/*/mavlink/from", True),
        (VIEWER, "put", "ingress", "uav/1/mavlink/to", False),
    ],
)
def test_role_rules(node: Node, message: str, flow: acl.Flow, key: str, verdict: bool) -> None:
    assert allowed(node, message, flow, key) is verdict


def test_the_agent_default_grant_cannot_arm_or_take_off() -> None:
    node = make_node("croprow-1", "agent")
    assert node.commands == DEFAULT_AGENT_COMMANDS
    for name in ("arm", "disarm", "takeoff", "set_mode", "mission_start", "stop_agents",
                 "start_mission"):  # fmt: skip
        assert not allowed(node, "put", "ingress", keys.cmd("1", name)), name
    assert make_node("vehicle-7", "vehicle").vehicle == "7"


ids = st.from_regex(r"[a-z0-9][a-z0-9-]{0,6}", fullmatch=True)
names = st.from_regex(r"[a-z][a-z_]{0,8}", fullmatch=True)
nodes = st.one_of(
    st.builds(lambda n, v: Node(f"v-{n}", "vehicle", vehicle=v), ids, ids),
    st.builds(
        lambda n, vs, cs: Node(f"a-{n}", "agent", vehicles=tuple(vs), commands=tuple(cs)),
        ids,
        st.lists(ids | st.just("*"), min_size=1, max_size=3),
        st.lists(names, max_size=4),
    ),
    st.builds(lambda n: Node(f"o-{n}", "operator"), ids),
    st.builds(lambda n: Node(f"w-{n}", "viewer"), ids),
)


@given(node=nodes, vehicle=ids, topic=st.sampled_from(TOPICS), message=names)
def test_only_vehicle_k_writes_its_telemetry_acks_and_state(
    node: Node, vehicle: str, topic: str, message: str
) -> None:
    mine = node.role == "vehicle" and node.vehicle == vehicle
    for key in (keys.telemetry(vehicle, topic), keys.ack(vehicle, "operator")):
        assert allowed(node, "put", "ingress", key) is mine
    assert allowed(node, "declare_queryable", "ingress", keys.state(vehicle)) is mine
    assert allowed(node, "reply", "ingress", keys.state(vehicle)) is mine
    assert allowed(node, "liveliness_token", "ingress", keys.vehicle_alive(vehicle)) is mine
    granted = node.role == "operator" or (
        node.role == "agent"
        and message in node.commands
        and bool({vehicle, "*"} & set(node.vehicles))
    )
    assert allowed(node, "put", "ingress", keys.cmd(vehicle, message)) is granted
    assert not allowed(node, "delete", "ingress", keys.telemetry(vehicle, topic))


def _strip_comments(text: str) -> str:
    return "\n".join(line for line in text.splitlines() if not line.lstrip().startswith("//"))


def test_a_router_opens_with_the_generated_rules() -> None:
    nodes_ = [VEHICLE_1, CROPROW, FLEET_AGENT, OPERATOR, VIEWER, Node("router", "router")]
    config = acl.router_config(nodes_, [f"tcp/127.0.0.1:{free_port()}"], 800)
    config["transport"]["link"]["protocols"] = ["tcp"]  # no certificate in this test
    del config["transport"]["link"]["tls"]
    conf = zenoh.Config.from_json5(json.dumps(config))
    with zenoh.open(conf) as router:
        assert str(router.zid())
    rule_ids = [r["id"] for r in config["access_control"]["rules"]]
    assert len(rule_ids) == len(set(rule_ids))
    for policy in config["access_control"]["policies"]:
        assert set(policy["rules"]) <= set(rule_ids)


def test_deploy_secure_json5_is_what_uav_certs_generates_for_the_example_fleet() -> None:
    text = (DEPLOY / "router" / "secure.json5").read_text()
    example = [make_node(*spec[:2], **spec[2]) for spec in EXAMPLE_FLEET]  # type: ignore[arg-type]
    expected = acl.router_config([Node("router", "router"), *example], ["tls/0.0.0.0:7447"], 800)
    assert json.loads(_strip_comments(text)) == expected
    zenoh.Config.from_file(str(DEPLOY / "router" / "secure.json5"))


def test_deploy_open_json5_is_a_plain_router() -> None:
    conf = zenoh.Config.from_file(str(DEPLOY / "router" / "open.json5"))
    assert json.loads(conf.get_json("mode")) == "router"
    assert json.loads(conf.get_json("access_control/enabled")) is False
    assert re.search(r"tcp/", conf.get_json("listen/endpoints"))


CROPROW_COMMANDS = [
    "takeoff",
    "move_by",
    "set_velocity",
    "set_yaw",
    "set_speed",
    "hold",
    "rtl",
    "log",
    "get_position",
    "get_state",
]  # the thesis mission: no arm/disarm
# deploy/README.md's example fleet; when it or the rules change, regenerate the file with
# `PYTHONPATH=tests .venv/bin/python tests/security/test_acl.py`
EXAMPLE_FLEET: list[tuple[str, str, dict[str, object]]] = [
    ("vehicle-1", "vehicle", {}),
    ("vehicle-2", "vehicle", {}),
    ("croprow-1", "agent", {"vehicles": ["1"], "commands": CROPROW_COMMANDS}),
    (
        "ndvi-1",
        "agent",
        {"vehicles": ["1"], "commands": ["spray", "log", "get_position", "get_state"]},
    ),
    ("operator", "operator", {}),
    ("viewer", "viewer", {}),
]
HEADER = """\
// Secure zenoh router for uav-fabric: TLS only, mutual authentication, default deny.
// This is the config `uav certs` generates for deploy/README.md's example fleet
// (vehicle-1, vehicle-2, croprow-1, ndvi-1, operator, viewer); yours is written to
// <certs dir>/secure.json5 whenever you issue or remove a node.
// Run: uav router --zenoh-config secure.json5 --credentials <certs dir>/nodes/router
"""


def write_example(path: Path) -> None:
    example = [make_node(*spec[:2], **spec[2]) for spec in EXAMPLE_FLEET]  # type: ignore[arg-type]
    config = acl.router_config([Node("router", "router"), *example], ["tls/0.0.0.0:7447"], 800)
    path.write_text(HEADER + json.dumps(config, indent=2) + "\n")


if __name__ == "__main__":
    write_example(DEPLOY / "router" / "secure.json5")
