"""A secure fleet on loopback: a CA, a TLS-only router process with access control and
logins, `uav sim` with two vehicles, vehicle agent 1 as a process and vehicle agent 2
under `uav run` — the README's secure setup, every node with its own certificate."""

from __future__ import annotations

import contextlib
import queue
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import zenoh
from support import UAV, Proc, free_port, run_uav

from fabric import credentials, keys, messages, signing
from fabric.authority import Authority
from fabric.client import Client
from fabric.credentials import Credentials
from fabric.discovery import Directory
from fabric.messages import Ack, VehicleState
from fabric.session import Profile, open_session

# who the secure fleet knows; croprow may not arm, ndvi may only spray/log vehicle 2
NODES: list[tuple[str, str, dict[str, object]]] = [
    ("vehicle-1", "vehicle", {}),
    ("vehicle-2", "vehicle", {}),
    ("croprow", "agent", {}),
    ("ndvi", "agent", {"vehicles": ["2"], "commands": ["spray", "log", "get_position"]}),
    ("operator", "operator", {}),
    ("viewer", "viewer", {}),
]


@dataclass
class SecureFleet:
    authority: Authority
    endpoint: str
    procs: dict[str, Proc] = field(default_factory=dict)

    def creds(self, name: str) -> Credentials:
        return credentials.from_directory(str(self.authority.node_dir(name)))

    def profile(self, creds: Credentials | None, endpoint: str | None = None) -> Profile:
        return Profile(mode="client", connect=(endpoint or self.endpoint,), multicast=False,
                       credentials=creds or Credentials())  # fmt: skip

    @contextlib.contextmanager
    def session(self, name: str) -> Iterator[zenoh.Session]:
        with open_session(self.profile(self.creds(name))) as zs:
            yield zs

    def signer(self, name: str) -> signing.Signer:
        """The node's command signer, from the sign.key `uav certs` gave it."""
        path = self.authority.node_dir(name) / credentials.SIGN_KEY_FILE
        return signing.Signer(name, signing.read_key(path))

    def client(self, zs: zenoh.Session, name: str, **kw: object) -> Client:
        return Client(zs, name, signer=self.signer(name), **kw)  # type: ignore[arg-type]

    def cli_args(self, name: str) -> list[str]:
        return ["--connect", self.endpoint, "--credentials", str(self.authority.node_dir(name))]


def snapshot(state: VehicleState) -> dict[str, object]:
    """What an attack must not change."""
    st = state.status
    return {"armed": st.armed, "mode": st.mode, "landed": st.landed, "link": st.link,
            "rejected": dict(st.rejected), "queued": dict(state.queued),
            "controller": st.controller}  # fmt: skip


class Observer:
    """The operator's view: every ack of every vehicle, and a barrier that proves anything
    sent before it has reached (or been dropped before) the vehicle."""

    def __init__(self, zs: zenoh.Session, signer: signing.Signer) -> None:
        self.client = Client(zs, "operator", priority=100, signer=signer)
        self.acks: queue.SimpleQueue[tuple[str, Ack]] = queue.SimpleQueue()
        self.seen: list[tuple[str, Ack]] = []

        def on_ack(sample: zenoh.Sample) -> None:
            vid = keys.parse(str(sample.key_expr)).vehicle
            self.acks.put((vid, messages.decode(sample.payload.to_bytes(), Ack)))

        self._sub = zs.declare_subscriber(keys.ack(keys.ALL, keys.ALL), on_ack)

    def state(self, vid: str) -> dict[str, object]:
        return snapshot(self.client.state(vid, timeout_s=5))

    def barrier(self, vid: str) -> list[tuple[str, Ack]]:
        """Run ``get_state`` on ``vid`` through its queue; every ack seen until its done."""
        ack = self.client.send(vid, "get_state").wait(timeout_s=20)
        assert ack.status == "done", ack
        while True:
            try:
                self.seen.append(self.acks.get_nowait())
            except queue.Empty:
                return list(self.seen)

    def acks_of(self, command_ids: set[str]) -> list[tuple[str, Ack]]:
        return [(v, a) for v, a in self.seen if a.id in command_ids]

    def close(self) -> None:
        self._sub.undeclare()
        self.client.close()


def _issue_all(authority: Authority, endpoint: str, logins: bool) -> None:
    authority.init(listen=[endpoint], logins=logins)
    for name, role, extra in NODES:
        authority.issue(name, role, listen=[endpoint], **extra)  # type: ignore[arg-type]


def _start_sim() -> tuple[Proc, list[str]]:
    sim = Proc([*UAV, "sim", "--count", "2", "--base-port", "0", "--speedup", "5"])
    sim.wait_for("^ready")
    ports = [m.group(1) for ln in sim.lines if (m := re.search(r"^vehicle \d+ .*?tcp:(\S+)", ln))]
    return sim, [f"tcp:{p}" for p in ports]


def _write_run_config(fleet: SecureFleet, autopilot: str, path: Path) -> None:
    node = fleet.authority.node_dir
    path.write_text(f"""
[session]
connect = ["{fleet.endpoint}"]
credentials = "{node("vehicle-2")}"
[vehicle]
id = "2"
autopilot = "{autopilot}"
args = ["--no-multicast"]
[[agents]]
name = "watch"
command = ["uav", "ls", "--watch", "--no-multicast"]
credentials = "{node("viewer")}"
[restart]
initial_s = 0.2
stop_timeout_s = 5
""")


def _issue_all_by_cli(directory: Path, endpoint: str, logins: bool) -> None:
    """The README's commands, as a user types them."""
    common = ["certs", "--dir", str(directory), "--listen", endpoint]
    steps = [[*common, "init", *(["--logins"] if logins else [])]]
    for name, role, extra in NODES:
        step = [*common, "issue", name, "--role", role]
        for flag, value in extra.items():
            step += [f"--{flag}", ",".join(value)]  # type: ignore[arg-type]
        steps.append(step)
    for step in steps:
        done = run_uav(*step)
        assert done.returncode == 0, (step, done.stdout, done.stderr)


def start(base: Path, *, logins: bool = True, cli: bool = False) -> SecureFleet:
    """Issue every certificate (through `uav certs` when ``cli``); then :func:`run_all`."""
    endpoint = f"tls/127.0.0.1:{free_port()}"
    fleet = SecureFleet(Authority(base / "certs"), endpoint)
    if cli:
        _issue_all_by_cli(fleet.authority.dir, endpoint, logins)
    else:
        _issue_all(fleet.authority, endpoint, logins)
    return fleet


def run_all(fleet: SecureFleet, base: Path) -> None:
    router = Proc([*UAV, "router", "--zenoh-config", str(fleet.authority.config_path),
                   "--credentials", str(fleet.authority.node_dir("router"))])  # fmt: skip
    fleet.procs["router"] = router
    router.wait_for("listening on tls/")
    fleet.procs["sim"], autopilots = _start_sim()
    fleet.procs["vehicle-1"] = Proc([*UAV, "vehicle", "--id", "1", "--autopilot", autopilots[0],
                                     "--no-multicast", *fleet.cli_args("vehicle-1")])  # fmt: skip
    _write_run_config(fleet, autopilots[1], base / "pi2.toml")
    fleet.procs["run"] = Proc([*UAV, "run", "--config", str(base / "pi2.toml")])
    fleet.procs["vehicle-1"].wait_for("vehicle 1 ready")
    fleet.procs["run"].wait_for(r"\[vehicle\] vehicle 2 ready")
    with fleet.session("operator") as zs:
        directory = Directory(zs)
        assert directory.wait_for(lambda v, _a: {"1", "2"} <= v, 20), "vehicles not online"
        directory.close()
