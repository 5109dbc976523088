"""A live fleet for the operator tools' tests: `uav router`, `uav sim --speedup`, and a
`uav vehicle` per copter, as real processes, stopped when the block ends."""

from __future__ import annotations

import subprocess
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass

from support import UAV, Proc, endpoint, free_port, run_uav


@dataclass
class LiveFleet:
    router: str
    ids: list[str]
    procs: dict[str, Proc]

    @property
    def conn(self) -> list[str]:
        """The session flags of a `uav` command that joins this fleet."""
        return ["--connect", self.router, "--no-multicast"]

    def uav(self, *args: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess[str]:
        return run_uav(*args, *self.conn, timeout_s=timeout_s)


@contextmanager
def live_fleet(count: int = 2, speedup: str = "8") -> Iterator[LiveFleet]:
    with ExitStack() as stack:
        router = endpoint(free_port())
        procs = {"router": Proc([*UAV, "router", "--listen", router, "--no-multicast"])}
        stack.callback(procs["router"].stop)
        procs["router"].wait_for("listening on")
        procs["sim"] = Proc([*UAV, "sim", "--count", str(count), "--base-port", "0",
                             "--speedup", speedup])  # fmt: skip
        stack.callback(procs["sim"].stop)
        procs["sim"].wait_for("^ready", 60)
        ids = [str(i + 1) for i in range(count)]
        for vid in ids:
            port = procs["sim"].wait_for(rf"^vehicle {vid} sysid {vid} (tcp:\S+)").group(1)
            procs[vid] = Proc([*UAV, "vehicle", "--id", vid, "--autopilot", port,
                               "--connect", router, "--no-multicast"])  # fmt: skip
            stack.callback(procs[vid].stop)
        for vid in ids:
            procs[vid].wait_for(rf"^vehicle {vid} ready in fleet default", 60)
        yield LiveFleet(router, ids, procs)
