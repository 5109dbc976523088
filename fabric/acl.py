"""Access-control rules: who may do what on the fabric, as a zenoh router config section.

Theory of operation. A zenoh router filters every message that crosses one of its faces
(one face per connected node) by the remote node's *subject* — here the common name of
its TLS certificate, and its user name when it also logs in with a password — and by the
message type, direction and key expression. For each face it checks *ingress* (what the
node sends: its publications, its subscriptions, its queries) and *egress* (what the
router forwards to it). With ``default_permission: deny`` a message passes only if an
``allow`` rule of the node's policy has a key expression that *includes* the message's
key expression (zenoh 1.x ``nodes_including``): an allow on ``uav/1/cmd/**`` admits a
subscription on ``uav/1/cmd/*`` but not one on ``uav/*/cmd/*``, and an egress allow on
``uav/*/cmd/*`` is what lets a fleet put on ``uav/*/cmd/rtl`` reach each vehicle.

Roles (DESIGN's key table):

- **vehicle** ``k``: subscribes only to ``uav/k/cmd/*`` and ``uav/k/mavlink/to``;
  publishes only its own acks, telemetry, camera frames, ``uav/k/data/vehicle/*`` and
  its MAVLink stream ``uav/k/mavlink/from``; answers ``uav/k/state``; holds
  ``uav/k/alive``; watches who is alive (controller loss).
- **agent** ``a`` (vision agent): publishes its granted commands (never ``arm`` /
  ``disarm`` unless granted) to its granted vehicles, its products on
  ``uav/<v>/data/a/*`` (and ``uav/<v>/data/<kind>/*``) and its token
  ``agents/a/alive``; reads telemetry (the vehicles' MAVLink streams
  ``uav/*/mavlink/from`` too), camera frames, products, its own acks and state.
- **operator** (the ground station): commands everything (``uav/*/cmd/*``), and it alone
  writes MAVLink to the autopilots (``uav/*/mavlink/to``, a command path: ``uav gcs``);
  reads everything under ``uav/``.
- **viewer**: reads everything under ``uav/``; sends nothing.
- **router**: another router (a backbone link): everything.

Nothing else passes: not telemetry from anyone but its vehicle, not deletes, not the
admin space ``@/**``.

Fleets. A node of fleet ``f`` sends and receives its keys in the zenoh namespace
``fleet/f`` (:mod:`fabric.keys`), so that is what the router sees: the rules of an
authority made with ``uav certs init --fleet f`` carry that prefix (a backbone router's
``**`` excepted), and its nodes can do nothing in another fleet.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

from fabric import keys

Role = Literal["router", "vehicle", "agent", "operator", "viewer"]
ROLES: tuple[Role, ...] = ("router", "vehicle", "agent", "operator", "viewer")
Flow = Literal["ingress", "egress"]

# zenoh 1.x AclMessage names (checked against eclipse-zenoh 1.10.2)
MESSAGES = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
)
ALIVE = (keys.vehicle_alive(), keys.agent_alive())  # uav/*/alive, agents/*/alive
STATE = keys.state(keys.ALL)  # uav/*/state
ALL_UNDER_ROOT = f"{keys.ROOT}/**"
ALL_COMMANDS = keys.cmd(keys.ALL, keys.ALL)  # uav/*/cmd/*
MAVLINK_TO = keys.mavlink_to(keys.ALL)  # uav/*/mavlink/to: ground stations only


@dataclass(frozen=True)
class Node:
    """One identity the router admits: certificate CN ``name`` (also the user name when
    the node logs in with a password)."""

    name: str
    role: Role
    vehicle: str = ""  # role vehicle: its id
    agent: str = ""  # role agent/operator: its agent and source name (default: name)
    kind: str = ""  # role agent: it publishes products on uav/<v>/data/<kind>/* (default below)
    vehicles: tuple[str, ...] = (keys.ALL,)  # role agent: the vehicles it may command
    commands: tuple[str, ...] = ()  # role agent: the commands it may send
    password: bool = False  # the subject also requires user name == name

    @property
    def source(self) -> str:
        return self.agent or self.name

    @property
    def product_kinds(self) -> tuple[str, ...]:
        """Where its products go: ``uav/<v>/data/<source>/*`` and ``.../<kind>/*``; an
        agent named ``croprow-1`` (the runtime's ``<kind>-<vehicle>``) is of kind
        ``croprow`` unless told otherwise."""
        base, _, suffix = self.source.rpartition("-")
        kind = self.kind or (base if base and suffix.isdigit() else self.source)
        return tuple(dict.fromkeys((self.source, kind)))


@dataclass
class _Policy:
    """The rules of one node: (message, flow) -> allowed key expressions."""

    allow: dict[tuple[str, Flow], list[str]] = field(default_factory=dict)

    def add(self, messages: Iterable[str], flow: Flow, *key_exprs: str) -> None:
        for message in messages:
            bucket = self.allow.setdefault((message, flow), [])
            bucket.extend(k for k in key_exprs if k not in bucket)


def _publisher(pol: _Policy) -> None:
    """Learn who subscribes under ``uav/``: a declared zenoh publisher sends nothing until
    the router forwards it a matching subscriber's declaration (a plain ``put`` does)."""
    pol.add(["declare_subscriber"], "egress", ALL_UNDER_ROOT)


def _reader(pol: _Policy, subscriptions: Sequence[str]) -> None:
    """Subscribe to ``subscriptions`` (and receive what they match), query state, watch
    liveliness."""
    pol.add(["declare_subscriber"], "ingress", *subscriptions)
    pol.add(["put"], "egress", *subscriptions)
    pol.add(["query"], "ingress", STATE)
    pol.add(["reply"], "egress", STATE)
    pol.add(["declare_queryable"], "egress", STATE)  # for a declared querier's matching
    pol.add(["declare_liveliness_subscriber", "liveliness_query"], "ingress", *ALIVE)
    pol.add(["liveliness_token"], "egress", *ALIVE)


def _vehicle(pol: _Policy, vid: str) -> None:
    keys.validate_id(vid)
    pol.add(["declare_subscriber"], "ingress", keys.cmd_subscription(vid), keys.mavlink_to(vid))
    # fleet puts uav/*/cmd/<name> too; ground stations' MAVLink for it
    pol.add(["put"], "egress", ALL_COMMANDS, keys.mavlink_to(vid))
    pol.add(
        ["put"],
        "ingress",
        keys.ack(vid, keys.ALL),
        keys.telemetry(vid),
        keys.camera(vid, keys.ALL),
        keys.data(vid, "vehicle", keys.ALL),
        keys.mavlink_from(vid),
    )
    pol.add(["declare_queryable"], "ingress", keys.state(vid))
    pol.add(["query"], "egress", STATE)
    pol.add(["reply"], "ingress", keys.state(vid))
    # who else answers for its id (fabric.presence: one vehicle, one agent)
    pol.add(["query"], "ingress", keys.state(vid))
    pol.add(["reply"], "egress", keys.state(vid))
    pol.add(["liveliness_token"], "ingress", keys.vehicle_alive(vid))
    _publisher(pol)
    pol.add(["declare_liveliness_subscriber", "liveliness_query"], "ingress", *ALIVE)
    pol.add(["liveliness_token"], "egress", *ALIVE)


def _agent(pol: _Policy, node: Node) -> None:
    source = keys.validate_id(node.source, "agent name")
    vehicles = [v if v == keys.ALL else keys.validate_id(v) for v in node.vehicles]
    commands = [keys.validate_name(c, "command name") for c in node.commands]
    pol.add(["put"], "ingress", *(keys.cmd(v, c) for v in vehicles for c in commands))
    products = [keys.validate_id(k, "agent kind") for k in node.product_kinds]
    pol.add(["put"], "ingress", *(keys.data(v, k, keys.ALL) for v in vehicles for k in products))
    pol.add(["liveliness_token"], "ingress", keys.agent_alive(source))
    _publisher(pol)
    _reader(
        pol,
        [
            keys.telemetry(keys.ALL),
            keys.mavlink_from(keys.ALL),
            keys.camera(keys.ALL, keys.ALL),
            f"{keys.ROOT}/*/data/**",
            keys.ack(keys.ALL, source),
        ],
    )


def _operator(pol: _Policy, node: Node) -> None:
    source = keys.validate_id(node.source, "operator name")
    pol.add(["put"], "ingress", ALL_COMMANDS, MAVLINK_TO, keys.data(keys.ALL, source, keys.ALL))
    pol.add(["liveliness_token"], "ingress", keys.agent_alive(source))
    _publisher(pol)
    _reader(pol, [ALL_UNDER_ROOT])


def policy_of(node: Node) -> dict[tuple[str, Flow], list[str]]:
    """What ``node`` may do: (message, flow) -> key expressions allowed."""
    pol = _Policy()
    if node.role == "router":
        pol.add(MESSAGES, "ingress", "**")
        pol.add(MESSAGES, "egress", "**")
    elif node.role == "vehicle":
        _vehicle(pol, node.vehicle)
    elif node.role == "agent":
        _agent(pol, node)
    elif node.role == "operator":
        _operator(pol, node)
    else:
        _reader(pol, [ALL_UNDER_ROOT])
    return pol.allow


def _subject(node: Node) -> dict[str, Any]:
    subject: dict[str, Any] = {"id": node.name, "cert_common_names": [node.name]}
    if node.password:
        subject["usernames"] = [node.name]
    return subject


def access_control(nodes: Iterable[Node], fleet: str = keys.DEFAULT_FLEET) -> dict[str, Any]:
    """The ``access_control`` section of a router config: default deny, one subject and
    one policy per node, one rule per (node, message, flow); keys in ``fleet``'s
    namespace."""
    namespace = keys.fleet_namespace(fleet)
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for node in sorted(nodes, key=lambda n: n.name):
        ids: list[str] = []
        for (message, flow), key_exprs in sorted(policy_of(node).items()):
            rule_id = f"{node.name}:{flow}:{message}"
            rules.append(
                {
                    "id": rule_id,
                    "messages": [message],
                    "flows": [flow],
                    "permission": "allow",
                    "key_exprs": [
                        f"{namespace}/{k}" if namespace and node.role != "router" else k
                        for k in key_exprs
                    ],
                }
            )
            ids.append(rule_id)
        subjects.append(_subject(node))
        policies.append({"id": node.name, "subjects": [node.name], "rules": ids})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def router_config(
    nodes: Iterable[Node], listen: Sequence[str], lease_ms: int, fleet: str = keys.DEFAULT_FLEET
) -> dict[str, Any]:
    """A whole secure router config: TLS only, mutual authentication, the rules above.

    It holds no file paths or secrets: ``uav router --credentials DIR`` adds the router's
    certificate, key, CA and password dictionary.
    """
    return {
        "mode": "router",
        "listen": {"endpoints": list(listen)},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "timestamping": {"enabled": True},
        "transport": {
            "link": {
                "protocols": ["tls"],  # no plain tcp/udp/ws listener can be opened by mistake
                "tls": {
                    "enable_mtls": True,
                    "verify_name_on_connect": True,
                    "close_link_on_expiration": True,
                },
                "tx": {"lease": lease_ms, "keep_alive": 4},
            },
        },
        "adminspace": {"enabled": False},
        "access_control": access_control(nodes, fleet),
    }
