"""The faults a farm meets in the field, each injected and healed on a running farm.

Each function blocks for the fault's length and returns a :class:`Fault` with its wall
times: ``healed`` is when the way back was open again (the link up, the router listening,
the Pi's vehicle agent ready, the process resumed), from which telemetry's recovery is
measured. ``FAULTS`` names them for ``uav bench chaos``, each with its random length.
"""

from __future__ import annotations

import random
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass

from vehicles.bench.farm import HOSTS, PI_ROLES, VEHICLES, Farm

# a partition of the field segment (its router and Pi 1) from the ground segment
FIELD_SEGMENT = ("field", "pi1")
RADIO_LOSSY = {"delay_ms": 150.0, "jitter_ms": 100.0, "loss": 0.05, "cut_per_s": 0.2}


@dataclass
class Fault:
    name: str
    detail: str
    started: float = 0.0
    healed: float = 0.0  # the way back open again: telemetry's recovery counts from here
    ended: float = 0.0  # the fault's last act done (after ``healed`` for a failover)

    def __post_init__(self) -> None:
        self.ended = self.ended or self.started

    def done(self) -> Fault:
        self.ended = time.time()
        self.healed = self.healed or self.ended
        return self


def link_down(farm: Farm, vehicle: str = "1", seconds: float = 2.0) -> Fault:
    """A Pi's link down (its cable out of the switch) for ``seconds``, then back."""
    host = VEHICLES[vehicle]
    fault = Fault("link down", f"{host} for {seconds:g} s", time.time())
    farm.net.link(host, False)
    try:
        time.sleep(seconds)
    finally:
        farm.net.link(host, True)
    return fault.done()


def router_kill(farm: Farm, down_s: float = 1.0) -> Fault:
    """The ground router killed (SIGKILL) and started again ``down_s`` later."""
    fault = Fault("ground router kill -9", f"restarted after {down_s:.1f} s", time.time())
    farm.kill("router-ground")
    time.sleep(down_s)
    farm.start_router("ground")  # returns once it listens
    return fault.done()


def field_router_lost(farm: Farm, down_s: float = 3.0) -> Fault:
    """The field router killed while the ground router stays: its clients fail over to
    the ground router at once (``healed`` is the loss itself); it comes back later."""
    fault = Fault("field router lost", f"back after {down_s:.1f} s", time.time())
    farm.kill("router-field")
    fault.healed = time.time()
    time.sleep(down_s)
    farm.start_router("field")
    fault.ended = time.time()
    return fault


def pi_reboot(farm: Farm, vehicle: str = "1", down_s: float = 2.0) -> Fault:
    """Every fabric process on a Pi killed (SIGKILL) and started again ``down_s`` later;
    its mission agent as a supervisor restarts one (it waits for a start_mission). The
    autopilot, a board of its own, flies on; so does the radio."""
    host = VEHICLES[vehicle]
    fault = Fault("pi reboot", f"{host}, up again after {down_s:.1f} s", time.time())
    for role in PI_ROLES:
        if f"{role}-{vehicle}" in farm.procs:
            farm.kill(f"{role}-{vehicle}")
    time.sleep(down_s)
    farm.start_vehicle(vehicle)
    fault.healed = time.time()  # the vehicle back on the fabric
    farm.start_ndvi(vehicle)
    if farm.spec.missions:
        farm.start_circle(vehicle, restarted=True)
        farm.waiting.add(vehicle)
    fault.ended = time.time()
    return fault


def lossy_link(farm: Farm, seconds: float = 8.0, impairment: dict[str, float] | None = None
               ) -> Fault:  # fmt: skip
    """Pi 2's radio slow and lossy (delay, jitter, stalls, cuts) for ``seconds``."""
    imp = impairment or RADIO_LOSSY
    detail = ", ".join(f"{k} {v:g}" for k, v in imp.items())
    fault = Fault("slow lossy link", f"pi2 for {seconds:.1f} s: {detail}", time.time())
    farm.set_radio(imp)
    try:
        time.sleep(seconds)
    finally:
        farm.set_radio({})
    return fault.done()


def partition(farm: Farm, seconds: float = 3.0) -> Fault:
    """The vision host cut off from Pi 1 but not from Pi 2: the field segment (the field
    router and Pi 1) split from the ground segment for ``seconds`` (zenoh's mesh would
    route around any cut that leaves a path, so the cut is the whole segment)."""
    fault = Fault("partition", f"vision (and ground) from pi1 for {seconds:.1f} s", time.time())
    pairs = [(a, b) for a in FIELD_SEGMENT for b in HOSTS if b not in FIELD_SEGMENT]
    for a, b in pairs:
        farm.net.block(a, b)
    try:
        time.sleep(seconds)
    finally:
        for a, b in pairs:
            farm.net.block(a, b, blocked=False)
    return fault.done()


def sigstop(farm: Farm, vehicle: str = "1", seconds: float = 5.0) -> Fault:
    """A vehicle agent stalled (SIGSTOP) for ``seconds``, then resumed (SIGCONT)."""
    fault = Fault("vehicle agent stopped", f"vehicle {vehicle} for {seconds:.1f} s", time.time())
    farm.signal(f"vehicle-{vehicle}", signal.SIGSTOP)
    try:
        time.sleep(seconds)
    finally:
        farm.signal(f"vehicle-{vehicle}", signal.SIGCONT)
    return fault.done()


Inject = Callable[[Farm, random.Random], Fault]
FAULTS: dict[str, Inject] = {
    "link-2s": lambda f, r: link_down(f, r.choice(list(VEHICLES)), 2.0),
    "link-10s": lambda f, r: link_down(f, r.choice(list(VEHICLES)), 10.0),
    "link-60s": lambda f, r: link_down(f, r.choice(list(VEHICLES)), 60.0),
    "router-kill": lambda f, r: router_kill(f, r.uniform(0.5, 2.0)),
    "field-router": lambda f, r: field_router_lost(f, r.uniform(2.0, 6.0)),
    "pi-reboot": lambda f, r: pi_reboot(f, r.choice(list(VEHICLES)), r.uniform(1.0, 4.0)),
    "lossy": lambda f, r: lossy_link(f, r.uniform(5.0, 15.0)),
    "partition": lambda f, r: partition(f, r.uniform(2.0, 8.0)),
    "sigstop": lambda f, r: sigstop(f, r.choice(list(VEHICLES)), r.uniform(2.0, 6.0)),
}
