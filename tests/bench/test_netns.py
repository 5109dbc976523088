"""Hosts as network namespaces: made and taken down, a cable pulled and put back, two
hosts partitioned, stale namespaces swept; skipped (saying why) without root."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator

import pytest

from vehicles.bench import netns
from vehicles.bench.netns import NetnsError, Network

REASON = netns.available()
needs_netns = pytest.mark.skipif(bool(REASON), reason=REASON or "namespaces available")

SERVER = """
import socket
s = socket.create_server(("0.0.0.0", 9000))
print("up", flush=True)
while True:
    c, _ = s.accept(); c.sendall(b"hi"); c.close()
"""
CLIENT = """
import socket, sys
try:
    s = socket.create_connection((sys.argv[1], 9000), timeout=1.0)
    print(s.recv(2).decode())
except OSError as exc:
    print("no:", exc)
"""


def reach(net: Network, host: str, address: str) -> bool:
    done = subprocess.run(net.argv(host, [sys.executable, "-c", CLIENT, address]),
                          capture_output=True, text=True, timeout=30, check=False)  # fmt: skip
    return done.stdout.strip() == "hi"


@pytest.fixture
def net() -> Iterator[Network]:
    network = Network(["a", "b", "c"]).create()
    server = subprocess.Popen(network.argv("b", [sys.executable, "-c", SERVER]),
                              stdout=subprocess.PIPE, text=True)  # fmt: skip
    try:
        assert server.stdout is not None
        assert server.stdout.readline().strip() == "up"
        yield network
    finally:
        network.destroy()  # kills the server too
        server.wait(timeout=10)
        assert server.stdout is not None
        server.stdout.close()


@needs_netns
def test_hosts_reach_each_other_until_a_cable_is_pulled_and_again_once_it_is_back(
    net: Network,
) -> None:
    b = net.address("b")
    assert reach(net, "a", b)
    net.link("a", False)
    assert not reach(net, "a", b)
    assert reach(net, "c", b)  # the others' cables are in
    net.link("a", True)
    assert reach(net, "a", b)


@needs_netns
def test_a_partition_cuts_two_hosts_apart_and_no_one_else(net: Network) -> None:
    b = net.address("b")
    net.block("a", "b")
    assert not reach(net, "a", b)
    assert reach(net, "c", b)
    net.block("a", "b")  # again: nothing to add
    net.block("a", "b", blocked=False)
    assert reach(net, "a", b)


@needs_netns
def test_destroy_kills_what_runs_inside_and_deletes_every_namespace(net: Network) -> None:
    assert net.pids("b")
    mine = [n for n in netns.namespaces() if n.startswith(net.run)]
    assert len(mine) == 4  # three hosts and the switch
    net.destroy()
    assert not [n for n in netns.namespaces() if n.startswith(net.run)]
    net.destroy()  # idempotent


@needs_netns
def test_a_sweep_deletes_namespaces_of_runs_whose_creator_is_gone() -> None:
    stale = f"{netns.PREFIX}-4194303-dead00-a"  # a pid above any pid_max in use here
    subprocess.run(["ip", "netns", "add", stale], check=True)
    live = Network(["x"]).create()
    try:
        swept = netns.sweep()
        assert stale in swept
        assert all(not n.startswith(live.run) for n in swept)
        assert stale not in netns.namespaces()
        assert [n for n in netns.namespaces() if n.startswith(live.run)]
    finally:
        live.destroy()
        subprocess.run(["ip", "netns", "del", stale], check=False, capture_output=True)


def test_hosts_must_be_distinct_names() -> None:
    with pytest.raises(NetnsError, match="distinct"):
        Network(["a", "a"])
    with pytest.raises(NetnsError, match="distinct"):
        Network(["sw"])


def test_without_root_the_reason_is_said(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(netns.os, "geteuid", lambda: 1000)
    assert "root" in netns.available()
