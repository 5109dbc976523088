"""Fleets as data: names, the zenoh namespace a profile gets, where the fleet comes from
(flag, environment, vehicle config, run config), fail-closed sessions with credentials,
the conflict report, and the access rules of a fleet's router."""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pairing import Pair

from fabric import acl, keys, node_config, presence, session
from fabric.cli import build_parser
from fabric.cli_ls import conflicts
from fabric.credentials import Credentials
from fabric.errors import ConfigError, InvalidKeyError
from fabric.messages import AgentIdentity, Status
from fabric.session import Profile, make_config, open_session
from vehicles.agent import cli as vehicle_cli

LOGIN = Credentials(user="vehicle-1", password="s3cret")


@pytest.mark.parametrize("name", ["default", "a", "0", "bench-2", "site-north-field-7", "x" * 32])
def test_valid_fleet_names(name: str) -> None:
    assert keys.validate_fleet(name) == name


@pytest.mark.parametrize(
    "name", ["", "A", "Field", "-a", "a_b", "a/b", "a*", "**", "a b", "é", "x" * 33, "a\n"]
)
def test_invalid_fleet_names_are_one_line_errors(name: str) -> None:
    with pytest.raises(InvalidKeyError, match=r"^invalid fleet name .*\[a-z0-9-\]") as err:
        keys.validate_fleet(name)
    assert "\n" not in str(err.value).replace(repr(name), "")


@given(st.text(max_size=40))
def test_a_fleet_name_is_valid_exactly_when_it_matches_the_pattern(name: str) -> None:
    expected = re.fullmatch(r"[a-z0-9][a-z0-9-]{0,31}", name) is not None
    try:
        keys.validate_fleet(name)
    except InvalidKeyError:
        assert not expected
    else:
        assert expected


def test_the_default_fleet_has_no_namespace_and_others_have_their_own() -> None:
    assert keys.fleet_namespace("default") == ""
    assert keys.fleet_namespace("bench-2") == "fleet/bench-2"
    assert json.loads(make_config(Profile()).get_json("namespace")) is None
    conf = make_config(Profile(fleet="bench-2"))
    assert json.loads(conf.get_json("namespace")) == "fleet/bench-2"


def test_a_bad_fleet_in_a_profile_is_refused() -> None:
    with pytest.raises(InvalidKeyError, match="invalid fleet name 'Bench'"):
        make_config(Profile(fleet="Bench"))


def test_a_zenoh_config_file_cannot_set_the_namespace(tmp_path: Path) -> None:
    path = tmp_path / "z.json5"
    path.write_text('{ namespace: "mine", mode: "peer" }')
    with pytest.raises(ConfigError, match="choose the fleet with --fleet"):
        make_config(Profile(config_file=str(path)))


def _args(argv: list[str], *, router: bool = False) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    session.add_arguments(parser, router=router)
    return parser.parse_args(argv)


def test_the_fleet_comes_from_the_flag_else_the_environment(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv(session.ENV_FLEET, raising=False)
    assert session.profile_from_args(_args([])).fleet == "default"
    assert session.fleet_from_args(_args([])) is None
    assert session.profile_from_args(_args(["--fleet", "a"])).fleet == "a"
    monkeypatch.setenv(session.ENV_FLEET, "b")
    assert session.profile_from_args(_args([])).fleet == "b"
    assert session.profile_from_args(_args(["--fleet", "a"])).fleet == "a"
    monkeypatch.setenv(session.ENV_FLEET, "")
    assert session.profile_from_args(_args([])).fleet == "default"
    monkeypatch.setenv(session.ENV_FLEET, "No Such")
    with pytest.raises(InvalidKeyError, match="invalid fleet name"):
        session.profile_from_args(_args([]))


def test_a_router_serves_every_fleet(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(session.ENV_FLEET, "b")
    args = _args([], router=True)
    assert not hasattr(args, "fleet")
    assert session.profile_from_args(args, router=True).fleet == "default"


def _subcommands(parser: argparse.ArgumentParser, prefix: str = "") -> dict[str, set[str]]:
    """Every leaf subcommand -> its option strings."""
    out: dict[str, set[str]] = {}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                out |= _subcommands(sub, f"{prefix}{name} ")
    if not out and prefix:
        out[prefix.strip()] = {s for a in parser._actions for s in a.option_strings}
    return out


def test_every_subcommand_that_opens_a_session_takes_the_fleet() -> None:
    with_session = {n: o for n, o in _subcommands(build_parser()).items() if "--connect" in o}
    assert {"ls", "send", "telemetry", "vehicle", "sim", "router"} <= set(with_session)
    assert [n for n, o in with_session.items() if "--fleet" not in o] == ["router"]


def test_an_open_session_tells_its_fleet() -> None:
    with open_session(Profile(multicast=False, fleet="bench-2")) as zs:
        assert session.fleet_of(zs) == "bench-2"
    with open_session(Profile(multicast=False)) as zs:
        assert session.fleet_of(zs) == "default"


# --- fail closed ----------------------------------------------------------------------


def test_credentials_without_a_router_are_refused() -> None:
    with pytest.raises(ConfigError) as err:
        make_config(Profile(credentials=LOGIN))
    message = str(err.value)
    assert "credentials given (user vehicle-1) but no router to connect to" in message
    assert "UAV_CONNECT" in message
    assert "\n" not in message


@pytest.mark.parametrize(
    "profile",
    [
        Profile(mode="client", connect=("tls/127.0.0.1:7447",), credentials=LOGIN),
        Profile(mode="peer", connect=("tls/127.0.0.1:7447",), credentials=LOGIN),
        Profile(mode="peer", listen=("tls/127.0.0.1:7447",), credentials=LOGIN),  # dialled
        Profile(mode="router", credentials=LOGIN),
        Profile(),  # no credentials: an open fabric, peer mode is its default
    ],
)
def test_sessions_with_somewhere_to_go_are_allowed(profile: Profile) -> None:
    make_config(profile)


def test_a_zenoh_config_file_may_name_the_router(tmp_path: Path) -> None:
    path = tmp_path / "z.json5"
    path.write_text('{ connect: { endpoints: ["tls/127.0.0.1:7447"] } }')
    make_config(Profile(config_file=str(path), credentials=LOGIN))
    path.write_text('{ connect: { endpoints: { peer: ["tls/127.0.0.1:7447"] } } }')
    make_config(Profile(config_file=str(path), credentials=LOGIN))
    path.write_text('{ connect: { endpoints: { client: ["tls/127.0.0.1:7447"] } } }')
    with pytest.raises(ConfigError, match="no router"):
        make_config(Profile(config_file=str(path), credentials=LOGIN))


def _run_config(tmp_path: Path, body: str) -> node_config.NodeConfig:
    path = tmp_path / "pi.toml"
    path.write_text(body)
    return node_config.load(str(path))


def test_a_run_config_gives_its_fleet_to_every_program(tmp_path: Path) -> None:
    config = _run_config(
        tmp_path,
        """
[session]
fleet = "field-a"
[vehicle]
id = "1"
[[agents]]
name = "ls"
command = ["uav", "ls"]
""",
    )
    programs = node_config.programs(config, tmp_path)
    assert {p.env["UAV_FLEET"] for p in programs} == {"field-a"}
    with pytest.raises(InvalidKeyError, match="invalid fleet name"):
        _run_config(tmp_path, '[session]\nfleet = "Field A"\n[vehicle]\nid = "1"\n')


def test_a_run_config_with_credentials_and_no_router_is_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv(session.ENV_CONNECT, raising=False)
    monkeypatch.delenv("UAV_CREDENTIALS", raising=False)
    body = '[vehicle]\nid = "1"\ncredentials = "/etc/uav/certs/vehicle-1"\n'
    config = _run_config(tmp_path, body)
    with pytest.raises(ConfigError, match="vehicle is given credentials but no router"):
        node_config.programs(config, tmp_path)
    ok = _run_config(tmp_path, '[session]\nconnect = ["tls/h:7447"]\n' + body)
    assert node_config.programs(ok, tmp_path)[0].env["UAV_CONNECT"] == "tls/h:7447"
    own = _run_config(tmp_path, body + 'args = ["--connect", "tls/h:7447"]\n')
    assert node_config.programs(own, tmp_path)
    monkeypatch.setenv(session.ENV_CONNECT, "tls/h:7447")  # `uav run`'s own environment
    assert node_config.programs(config, tmp_path)


# --- the vehicle agent's fleet --------------------------------------------------------


def _vehicle_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    vehicle_cli.add_parser(parser.add_subparsers())
    return parser.parse_args(["vehicle", *argv])


@pytest.mark.parametrize(
    ("flag", "env", "configured", "fleet"),
    [
        (None, None, "", "default"),
        (None, None, "site", "site"),
        ("site", None, "", "site"),
        (None, "site", "", "site"),
        ("site", None, "site", "site"),
        (None, "site", "site", "site"),
    ],
)
def test_the_vehicle_agent_takes_its_fleet_from_flag_environment_or_config(
    flag: str | None, env: str | None, configured: str, fleet: str,
    monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    monkeypatch.delenv(session.ENV_FLEET, raising=False)
    if env:
        monkeypatch.setenv(session.ENV_FLEET, env)
    args = _vehicle_args(["--fleet", flag] if flag else [])
    assert vehicle_cli._fleet(args, configured) == fleet


@pytest.mark.parametrize("by", ["flag", "env"])
def test_the_vehicle_agent_refuses_two_different_fleets(
    by: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv(session.ENV_FLEET, raising=False)
    if by == "env":
        monkeypatch.setenv(session.ENV_FLEET, "bench")
    args = _vehicle_args(["--config", "v.toml", *(["--fleet", "bench"] if by == "flag" else [])])
    with pytest.raises(ConfigError, match=r"fleet 'bench' .* differs from fleet 'site' in v.toml"):
        vehicle_cli._fleet(args, "site")
    with pytest.raises(InvalidKeyError, match="invalid fleet name"):
        vehicle_cli._fleet(_vehicle_args([]), "Site")


# --- conflicts --------------------------------------------------------------------------


def _who(host: str, zid: str, pid: int = 7) -> AgentIdentity:
    return AgentIdentity(host=host, pid=pid, zid=zid, fleet="default")


def test_conflicts_name_every_agent_of_a_vehicle_id() -> None:
    assert presence.conflict_text("1", []) == ""
    text = presence.conflict_text("1", [_who("pi-2", "ab12")])
    assert text == "vehicle 1 is also run by host pi-2 pid 7 (zenoh id ab12)"
    assert presence.describe(AgentIdentity()) == "an unknown host (zenoh id unknown)"
    found = [
        presence.Answer("1", _who("pi-1", "aa")),
        presence.Answer("1", _who("pi-2", "bb")),
        presence.Answer("2", _who("pi-3", "cc")),
        presence.Answer("3", _who("pi-4", "dd"), conflict="vehicle 3 is also run by ..."),
    ]
    assert conflicts(found) == {
        "1": "2 vehicle agents answer: host pi-1 pid 7 (zenoh id aa), "
        "host pi-2 pid 7 (zenoh id bb)",
        "3": "vehicle 3 is also run by ...",
    }


def test_the_core_publishes_a_conflict_at_once_and_its_end() -> None:
    pair = Pair()
    pair.run(1.5)

    def last_status() -> Status:
        (*_, last) = (t.sample for t in pair.telemetry if t.topic == "status")
        assert isinstance(last, Status)
        return last

    assert last_status().conflict == ""
    mark = len(pair.telemetry)
    pair._effects(pair.core.handle_conflict("vehicle 1 is also run by host b", pair.t))
    pair.run(0.05)  # one tick: well inside the 1 s status period
    assert any(t.topic == "status" for t in pair.telemetry[mark:])
    assert last_status().conflict == "vehicle 1 is also run by host b"
    assert pair.core.state(pair.t).status.conflict == "vehicle 1 is also run by host b"
    pair._effects(pair.core.handle_conflict("", pair.t))
    pair.run(0.05)
    assert last_status().conflict == ""


# --- a fleet's router rules -------------------------------------------------------------


def test_a_fleets_rules_live_in_its_namespace() -> None:
    nodes = [acl.Node("vehicle-1", "vehicle", vehicle="1"), acl.Node("operator", "operator"),
             acl.Node("router", "router")]  # fmt: skip
    plain = acl.access_control(nodes)
    field = acl.access_control(nodes, "field")
    for bare, prefixed in zip(plain["rules"], field["rules"], strict=True):
        if bare["id"].startswith("router:"):
            assert prefixed["key_exprs"] == bare["key_exprs"] == ["**"]
        else:
            assert prefixed["key_exprs"] == [f"fleet/field/{k}" for k in bare["key_exprs"]]


def test_a_vehicle_may_ask_who_else_answers_for_its_id_only() -> None:
    rules = acl.policy_of(acl.Node("vehicle-1", "vehicle", vehicle="1"))
    assert rules[("query", "ingress")] == ["uav/1/state"]
    assert "uav/1/state" in rules[("reply", "egress")]
