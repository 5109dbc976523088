"""One-line CLI errors: zenoh endpoints in the MAVLink spelling, zenoh config files and
sessions (no Rust source places), and `uav --version`."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest
from support import free_port, run_uav

from fabric.cli import build_parser
from fabric.errors import ConfigError
from fabric.session import Profile, check_endpoint, make_config, zenoh_message

RUST = "/root/.cargo/git/checkouts/zenoh-9c599d5ef3e0480e/cc83980/commons/zenoh-config/src/lib.rs"


def _one_line_error(done: object) -> str:
    stderr = done.stderr  # type: ignore[attr-defined]
    assert done.returncode == 2, stderr  # type: ignore[attr-defined]
    assert stderr.count("\n") == 1, stderr
    assert stderr.startswith("uav: error: "), stderr
    assert ".rs:" not in stderr, stderr
    assert ".cargo" not in stderr, stderr
    return str(stderr)


def test_the_version_names_the_fabric_and_its_dependencies() -> None:
    done = run_uav("--version")
    assert done.returncode == 0
    assert done.stdout.startswith("uav-fabric ")
    assert "eclipse-zenoh " in done.stdout
    assert "Python " in done.stdout
    assert done.stdout.count("\n") == 1


@pytest.mark.parametrize(
    ("given", "meant"),
    [
        ("tcp:127.0.0.1:7447", "tcp/127.0.0.1:7447"),
        ("udp:10.0.0.2:7447", "udp/10.0.0.2:7447"),
        ("udpout:router.local:7447", "udp/router.local:7447"),
        ("tls:router:7447", "tls/router:7447"),
    ],
)
def test_the_mavlink_spelling_of_an_endpoint_gets_the_zenoh_one(given: str, meant: str) -> None:
    with pytest.raises(ConfigError, match=rf"did you mean {meant}\?"):
        check_endpoint(given)
    with pytest.raises(ConfigError, match=rf"did you mean {meant}\?"):
        make_config(Profile(mode="client", connect=(given,)))


@pytest.mark.parametrize("good", ["tcp/127.0.0.1:7447", "tls/[::1]:7447", "udp/host:1"])
def test_zenoh_endpoints_pass(good: str) -> None:
    assert check_endpoint(good) == good


def test_connect_in_the_mavlink_spelling_is_one_line() -> None:
    err = _one_line_error(run_uav("ls", "--connect", "tcp:127.0.0.1:7447", "--no-multicast"))
    assert "did you mean tcp/127.0.0.1:7447?" in err


def test_a_listen_endpoint_in_the_mavlink_spelling_too() -> None:
    err = _one_line_error(run_uav("router", "--listen", "tcp:0.0.0.0:7447", "--no-multicast"))
    assert "did you mean tcp/0.0.0.0:7447?" in err


@pytest.mark.parametrize(
    ("body", "says"),
    [
        ('{mode: "bogus"}', "line 1, column 8: unknown variant `bogus`"),
        ('{connect: {endpoints: ["foo"]}}', "Endpoints must be of the form"),
        ("{connect: ", "line 2, column 1: expected array"),
    ],
)
def test_a_bad_zenoh_config_file_is_one_line(tmp_path: Path, body: str, says: str) -> None:
    path = tmp_path / "zenoh.json5"
    path.write_text(body + "\n")
    err = _one_line_error(run_uav("ls", "--zenoh-config", str(path), "--no-multicast"))
    assert f"cannot load zenoh config {path}: " in err
    assert says in err


def test_a_session_that_cannot_connect_is_one_line() -> None:
    port = free_port()
    err = _one_line_error(run_uav("ls", "--connect", f"tcp/127.0.0.1:{port}"))
    assert f"Unable to connect to any of [tcp/127.0.0.1:{port}]" in err


@pytest.mark.parametrize(
    ("raw", "clean"),
    [
        (
            'Json5Err(Message { msg: "Endpoints must be of the form <protocol>/<address>: '
            f'tcp:1.2.3.4:5 at {RUST}:615.", location: Some(Location {{ line: 1, column: 2 }}) '
            f"}}) at {RUST}:86.",
            "Endpoints must be of the form <protocol>/<address>: tcp:1.2.3.4:5",
        ),
        (f'Str("unknown key") at {RUST}:86.', "unknown key"),
        (
            f"Unable to connect to any of [Single(tcp/127.0.0.1:1)]!  at {RUST}:447.",
            "Unable to connect to any of [tcp/127.0.0.1:1]",
        ),
        (
            f" --> 2:1\n  |\n2 | \n  | ^---\n  |\n  = expected array, or string at {RUST}:1486.",
            "expected array, or string",
        ),
    ],
)
def test_zenoh_errors_lose_their_rust_places(raw: str, clean: str) -> None:
    assert zenoh_message(RuntimeError(raw)) == clean


def test_a_command_builds_only_its_own_parser() -> None:
    def names(parser: argparse.ArgumentParser) -> set[str]:
        (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        return set(sub.choices)

    assert names(build_parser("send")) == {"send"}
    assert names(build_parser("bench")) == {"bench"}
    assert {"send", "top", "vehicle", "bench"} <= names(build_parser("nosuch"))
    assert names(build_parser()) == names(build_parser("nosuch"))
