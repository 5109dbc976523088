"""Hosts as Linux network namespaces, joined by veth pairs and a bridge (needs root).

A :class:`Network` makes one namespace per host and one for the switch: the switch holds a
bridge, and each host a ``eth0`` whose veth peer is a port of that bridge. Nothing is made
in the caller's own namespace, so the addresses (``10.17.0.0/24`` by default) exist only
inside the network's namespaces and two networks never meet, whatever their addresses.
Names are unique per network: ``uavnet-<pid>-<token>-<host>``, the pid being the
creator's, so :func:`sweep` can delete what a killed run left behind (its creator gone)
without touching a live run's.

Faults at this level: :meth:`Network.link` takes a host's cable out of the switch (its
port down: packets are lost both ways, as when a radio link drops) and puts it back;
:meth:`Network.block` blackholes the routes between two hosts (each silently drops what
it sends to the other), a partition between them that leaves their other links alone.
Processes run in a host with ``ip netns exec`` (:meth:`Network.argv`); :meth:`destroy`
kills whatever still runs in the namespaces and deletes them.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import signal
import subprocess
from collections.abc import Sequence

from fabric.errors import FabricError

PREFIX = "uavnet"
SWITCH = "sw"
BRIDGE = "br0"


class NetnsError(FabricError):
    """A namespace, link or route could not be made (the message names the command)."""


def _ip(*args: str, check: bool = True) -> str:
    try:
        done = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20,
                              check=False)  # fmt: skip
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise NetnsError(f"ip {' '.join(args)}: {exc}") from None
    if check and done.returncode != 0:
        raise NetnsError(f"ip {' '.join(args)}: {done.stderr.strip() or done.returncode}")
    return done.stdout


def available() -> str:
    """ "" when namespaces can be made here, else why not (for a test's skip reason)."""
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2) on this machine"
    if os.geteuid() != 0:
        return "network namespaces need root (run the network tests as root, as CI does)"
    probe = f"{PREFIX}-{os.getpid()}-probe{secrets.token_hex(2)}"
    try:
        _ip("netns", "add", probe)
    except NetnsError as exc:
        return f"cannot make a network namespace: {exc}"
    _ip("netns", "del", probe, check=False)
    return ""


def _owner(name: str) -> int | None:
    parts = name.split("-")
    if len(parts) < 3 or parts[0] != PREFIX or not parts[1].isdigit():
        return None
    return int(parts[1])


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def namespaces() -> list[str]:
    """Every namespace of this module's prefix on the machine."""
    out = _ip("netns", "list", check=False)
    names = [line.split()[0] for line in out.splitlines() if line.strip()]
    return [n for n in names if _owner(n) is not None]


def sweep() -> list[str]:
    """Delete the namespaces (and the processes in them) of runs whose creator is gone."""
    stale = [n for n in namespaces() if not _alive(_owner(n) or 0)]
    for name in stale:
        _kill_all(name)
        _ip("netns", "del", name, check=False)
    return stale


def _kill_all(namespace: str) -> None:
    for pid in _pids(namespace):
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)


def _pids(namespace: str) -> list[int]:
    out = _ip("netns", "pids", namespace, check=False)
    return [int(p) for p in out.split() if p.isdigit()]


class Network:
    """Hosts on one switch; ``create()`` makes it, ``destroy()`` takes it all away."""

    def __init__(self, hosts: Sequence[str], subnet: str = "10.17.0") -> None:
        if len(set(hosts)) != len(hosts) or SWITCH in hosts or not 0 < len(hosts) < 250:
            raise NetnsError(f"hosts must be distinct names other than {SWITCH!r}: {hosts}")
        self.hosts = list(hosts)
        self.run = f"{PREFIX}-{os.getpid()}-{secrets.token_hex(3)}"
        self.subnet = subnet
        self._made: list[str] = []
        self._blocked: set[tuple[str, str]] = set()

    def ns(self, host: str) -> str:
        """The namespace of ``host`` (or of the switch)."""
        if host != SWITCH and host not in self.hosts:
            raise NetnsError(f"no host {host!r} in this network ({', '.join(self.hosts)})")
        return f"{self.run}-{host}"

    def address(self, host: str) -> str:
        return f"{self.subnet}.{self.hosts.index(host) + 1}"

    def _port(self, host: str) -> str:
        return f"p{self.hosts.index(host) + 1}"

    def create(self) -> Network:
        sw = self.ns(SWITCH)
        try:
            self._add(sw)
            _ip("-n", sw, "link", "add", BRIDGE, "type", "bridge")
            _ip("-n", sw, "link", "set", BRIDGE, "up")
            for host in self.hosts:
                self._add_host(host)
        except NetnsError:
            self.destroy()
            raise
        return self

    def _add(self, namespace: str) -> None:
        _ip("netns", "add", namespace)
        self._made.append(namespace)
        _ip("-n", namespace, "link", "set", "lo", "up")

    def _add_host(self, host: str) -> None:
        sw, ns, port = self.ns(SWITCH), self.ns(host), self._port(host)
        self._add(ns)
        _ip("-n", sw, "link", "add", port, "type", "veth", "peer", "name", "eth0", "netns", ns)
        _ip("-n", sw, "link", "set", port, "master", BRIDGE)
        _ip("-n", sw, "link", "set", port, "up")
        _ip("-n", ns, "addr", "add", f"{self.address(host)}/24", "dev", "eth0")
        _ip("-n", ns, "link", "set", "eth0", "up")

    def argv(self, host: str, argv: Sequence[str]) -> list[str]:
        """``argv`` run inside ``host``."""
        return ["ip", "netns", "exec", self.ns(host), *argv]

    def link(self, host: str, up: bool) -> None:
        """Plug ``host``'s cable into the switch (``up``) or pull it out."""
        _ip("-n", self.ns(SWITCH), "link", "set", self._port(host), "up" if up else "down")

    def block(self, a: str, b: str, blocked: bool = True) -> None:
        """Blackhole the routes between ``a`` and ``b`` (``blocked=False``: restore them)."""
        pair = (min(a, b), max(a, b))
        if blocked == (pair in self._blocked):
            return
        verb = "add" if blocked else "del"
        for src, dst in ((a, b), (b, a)):
            _ip("-n", self.ns(src), "route", verb, "blackhole", f"{self.address(dst)}/32")
        (self._blocked.add if blocked else self._blocked.discard)(pair)

    def pids(self, host: str) -> list[int]:
        """Processes running in ``host`` now."""
        return _pids(self.ns(host))

    def destroy(self) -> None:
        """Kill what still runs in the namespaces, then delete them (idempotent)."""
        for namespace in reversed(self._made):
            _kill_all(namespace)
        for namespace in reversed(self._made):
            _ip("netns", "del", namespace, check=False)
        self._made.clear()
        self._blocked.clear()

    def __enter__(self) -> Network:
        return self.create()

    def __exit__(self, *exc: object) -> None:
        self.destroy()
