"""A fleet's router rules on a real zenoh router: they hold for its nodes in its namespace,
and deny the same identities outside it; a vehicle may ask who else answers for its id.

The router runs in this process with logins (user/password over TCP) standing in for the
certificates, so that the test needs no CA: the rules are the ones ``uav certs`` writes,
with each subject matched by user name instead of certificate name.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh
from support import endpoint, free_port, run_uav

from fabric import acl, keys, messages, presence
from fabric.credentials import Credentials
from fabric.messages import VehicleState
from fabric.session import Profile, open_session

pytestmark = pytest.mark.integration
FLEET = "field"
NODES = [acl.Node("vehicle-1", "vehicle", vehicle="1"), acl.Node("operator", "operator")]


@pytest.fixture
def fleet_router(tmp_path: Path) -> Iterator[str]:
    ep = endpoint(free_port())
    config = acl.router_config(NODES, [ep], 800, FLEET)
    config["transport"]["link"]["protocols"] = ["tcp"]
    del config["transport"]["link"]["tls"]
    for subject in config["access_control"]["subjects"]:
        subject["usernames"] = subject.pop("cert_common_names")
    passwords = tmp_path / "passwords"
    passwords.write_text("".join(f"{n.name}:pw-{n.name}\n" for n in NODES))
    config["transport"]["auth"] = {"usrpwd": {"dictionary_file": str(passwords)}}
    with zenoh.open(zenoh.Config.from_json5(json.dumps(config))):
        yield ep


def _node(router: str, name: str, fleet: str = FLEET) -> zenoh.Session:
    login = Credentials(user=name, password=f"pw-{name}")
    return open_session(Profile(mode="client", connect=(router,), multicast=False,
                                credentials=login, fleet=fleet))  # fmt: skip


def _heard(vehicle: zenoh.Session) -> tuple[list[bytes], threading.Event, zenoh.Subscriber]:
    got: list[bytes] = []
    new = threading.Event()

    def on(sample: zenoh.Sample) -> None:
        got.append(sample.payload.to_bytes())
        new.set()

    return got, new, vehicle.declare_subscriber(keys.cmd_subscription("1"), on)


def test_a_fleets_rules_admit_its_nodes_and_nobody_outside_it(fleet_router: str) -> None:
    with (
        _node(fleet_router, "vehicle-1") as vehicle,
        _node(fleet_router, "operator") as operator,
        _node(fleet_router, "operator", fleet="default") as outsider,
    ):
        got, new, sub = _heard(vehicle)
        for _ in range(100):  # until the subscription has reached the router
            operator.put(keys.cmd("1", "log"), b"sync")
            if new.wait(0.1):
                break
        assert got
        outsider.put(keys.cmd("1", "log"), b"outside")  # same identity, no namespace
        new.clear()
        operator.put(keys.cmd("1", "log"), b"inside")
        assert new.wait(5)
        while got[-1] != b"inside":
            new.clear()
            assert new.wait(5)
        assert b"outside" not in got
        sub.undeclare()


def test_a_vehicle_may_ask_who_else_answers_for_its_id(fleet_router: str) -> None:
    with _node(fleet_router, "vehicle-1") as first, _node(fleet_router, "vehicle-1") as second:
        state = VehicleState(vehicle="1")
        state.agent.host, state.agent.pid = "pi-1", 41
        answer = (keys.state("1"), messages.encode(state))
        queryable = first.declare_queryable(keys.state("1"), lambda q: q.reply(*answer))
        found: list[presence.Answer] = []
        for _ in range(50):  # until the queryable has reached the router
            found = presence.answers(second, "1", timeout_s=0.5, remote_only=True)
            if found:
                break
        assert [(a.identity.host, a.identity.zid) for a in found] == [("pi-1", str(first.zid()))]
        queryable.undeclare()


def test_uav_certs_init_fleet_writes_that_fleets_rules(tmp_path: Path) -> None:
    d = str(tmp_path / "certs")
    bad = run_uav("certs", "--dir", d, "init", "--fleet", "Field A")
    assert bad.returncode == 2
    assert bad.stderr.startswith("uav: error: invalid fleet name 'Field A'")
    assert run_uav("certs", "--dir", d, "init", "--fleet", FLEET).returncode == 0
    assert run_uav("certs", "--dir", d, "issue", "vehicle-1", "--role", "vehicle").returncode == 0
    text = (tmp_path / "certs" / "secure.json5").read_text()
    body = json.loads("\n".join(ln for ln in text.splitlines() if not ln.startswith("//")))
    rules = {r["id"]: r["key_exprs"] for r in body["access_control"]["rules"]}
    assert rules["vehicle-1:ingress:liveliness_token"] == [f"fleet/{FLEET}/uav/1/alive"]
    assert rules["router:ingress:put"] == ["**"]
    assert all(k.startswith(f"fleet/{FLEET}/") for i, ks in rules.items()
               if not i.startswith("router:") for k in ks)  # fmt: skip
