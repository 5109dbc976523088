"""One fault per test on a farm of network namespaces, every invariant checked after it.

The farm (``conftest.py``): a ground router, a field router meshed with it, two Pis (each
``uav sim``, a vehicle agent, a circle agent flying missions, an NDVI agent), Pi 2 behind
a radio relay, and a vision host commanding both vehicles (``set_servo`` at 2 Hz each,
TTL 10 s). Each test checks, over the commands issued from its start to the heal: one
terminal ack each (or the client's expiry), none executed twice (the simulators' command
logs), no stored reading missing, telemetry back after the heal, no process died.
"""

from __future__ import annotations

import re
import time
from datetime import datetime

import pytest

from vehicles.bench import faults
from vehicles.bench.farm import Farm, wait_until
from vehicles.bench.faults import Fault
from vehicles.bench.invariants import (
    Journals,
    Outcome,
    check,
    liveliness_back,
    settle,
    telemetry_back,
)

# one farm of namespaces at a time, on one worker (its tests share it): pytest -n 2
pytestmark = [pytest.mark.integration, pytest.mark.xdist_group("netns-farm")]
SETTLE_S = 45.0  # a command's TTL (10 s), its re-sends, and a loaded machine
FRESH_S = 8.0


def checked(farm: Farm, since: float, fault: Fault) -> Outcome:
    """The invariants over the commands issued from ``since`` to the fault's end."""
    assert settle(farm, since, fault.ended, SETTLE_S), "commands still without an ack"
    assert telemetry_back(farm, fault.healed, 30.0), "telemetry did not come back"
    assert liveliness_back(farm, 30.0), "liveliness did not come back"
    outcome = check(farm, since, fault.ended, fault.healed)
    assert outcome.violations() == []
    assert outcome.commands > 0
    print(f"{fault.name} ({fault.detail}): {outcome.commands} commands "
          f"{dict(outcome.statuses)}, {outcome.resent} re-sent, telemetry back after "
          f"{outcome.recovery_s} s")  # fmt: skip
    return outcome


def flying(farm: Farm, vehicle: str, *, fresh: bool = False, timeout_s: float = 120.0) -> None:
    """Wait until ``vehicle`` flies a circle mission (its agent in control); ``fresh``:
    one that took off less than ``FRESH_S`` ago, so that a fault of 10 s comes before its
    landing (a mission flies about 25 s)."""
    journals = Journals(farm)

    def in_flight() -> bool:
        mine = [s for s in journals.ground("status") if s["v"] == vehicle]
        if not mine or mine[-1]["landed"] or mine[-1]["controller"] != f"circle-{vehicle}":
            return False
        since = next((s["at"] for s in reversed(mine) if s["landed"]), mine[0]["at"])
        return not fresh or time.time() - since < FRESH_S

    assert wait_until(in_flight, timeout_s, 0.1), f"vehicle {vehicle} flew no mission"


def status_after(farm: Farm, vehicle: str, at: float) -> dict[str, object]:
    """The first status the ground station got from ``vehicle`` after ``at``."""
    journals = Journals(farm)

    def found() -> dict[str, object] | None:
        statuses = [s for s in journals.ground("status") if s["v"] == vehicle and s["at"] > at]
        return statuses[0] if statuses else None

    assert wait_until(lambda: found() is not None, 15.0), f"no status of {vehicle} after {at}"
    status = found()
    assert status is not None
    return status


def held(farm: Farm, vehicle: str, start: float, end: float) -> bool:
    """Whether the vehicle's own hold (a controller loss) showed between the two times."""
    statuses = Journals(farm).ground("status")
    return any(s["v"] == vehicle and s["controller"] == "vehicle" and start <= s["at"] <= end
               for s in statuses)  # fmt: skip


def lines_since(farm: Farm, role: str, mark: int) -> list[str]:
    return farm.procs[role].lines[mark:] if role in farm.procs else []


def test_a_pi_link_down_for_2_s_changes_nothing_but_a_gap(farm: Farm) -> None:
    flying(farm, "1")
    since = time.time()
    fault = faults.link_down(farm, "1", 2.0)
    checked(farm, since, fault)
    # under the liveliness grace: the mission agent on the Pi was out of reach, no hold
    assert not held(farm, "1", since, time.time())


def vehicle_log(farm: Farm, vehicle: str, mark: int, pattern: str) -> float | None:
    """The time of the vehicle agent's first log line from ``mark`` on matching
    ``pattern`` (its own record: what it did while nobody could see it)."""
    for line in lines_since(farm, f"vehicle-{vehicle}", mark):
        if re.search(pattern, line):
            return datetime.strptime(line[:23], "%Y-%m-%d %H:%M:%S,%f").timestamp()
    return None


def test_a_pi_link_down_for_10_s_loses_the_controller_hold_then_home(farm: Farm) -> None:
    """Longer than the grace (5 s): the vehicle holds, then flies home (rtl_after_s 3 s);
    the mission agent, back, finds it doing so, as the rules say."""
    flying(farm, "1", fresh=True)
    mark = len(farm.procs["vehicle-1"].lines)
    since = time.time()
    fault = faults.link_down(farm, "1", 10.0)
    checked(farm, since, fault)
    hold = vehicle_log(farm, "1", mark, r"circle-1.* went offline \(5 s ago\).*: hold")
    rtl = vehicle_log(farm, "1", mark, r"controller circle-1 did not return: RTL")
    assert hold is not None
    assert rtl is not None
    status = status_after(farm, "1", fault.healed)
    assert status["mode"] in ("RTL", "LAND") or status["landed"], status
    print(f"hold {hold - since:.2f} s after the link went down (liveliness lease 0.8 s, "
          f"grace {farm.spec.grace_s:g} s), RTL {rtl - hold:.2f} s after the hold")  # fmt: skip


def test_the_ground_router_killed_and_restarted_loses_no_command(farm: Farm) -> None:
    """100 set_servo to vehicle 2 across a kill -9 of the router and its restart: each
    acked exactly once, run exactly once; the mission goes on (the grace)."""
    flying(farm, "2")
    mark = len(farm.procs["circle-2"].lines)
    since = time.time()
    farm.commander("burst 2 100 25")
    time.sleep(1.5)
    fault = faults.router_kill(farm, 1.0)
    outcome = checked(farm, since, fault)
    assert outcome.commands >= 100
    assert outcome.statuses["done"] >= 100  # the burst's TTL (10 s) outlives the restart
    assert not held(farm, "2", since, time.time())
    assert not [ln for ln in lines_since(farm, "circle-2", mark) if "interrupted" in ln]


def test_the_field_router_lost_its_pi_fails_over_to_the_ground_router(farm: Farm) -> None:
    since = time.time()
    fault = faults.field_router_lost(farm, 3.0)
    outcome = checked(farm, since, fault)
    assert outcome.recovery_s["1"] is not None


def test_a_pi_rebooting_loses_no_reading_and_runs_nothing_twice(farm: Farm) -> None:
    since = time.time()
    fault = faults.pi_reboot(farm, "1", 1.0)
    outcome = checked(farm, since, fault)
    assert outcome.readings > 0


def test_a_slow_lossy_link_delays_but_loses_nothing(farm: Farm) -> None:
    since = time.time()
    fault = faults.lossy_link(farm, 6.0)
    checked(farm, since, fault)


def test_the_vision_host_cut_off_from_one_pi_reaches_the_other(farm: Farm) -> None:
    since = time.time()
    fault = faults.partition(farm, 3.0)
    outcome = checked(farm, since, fault)
    gaps = [g for g in Journals(farm).ground("gap") if g["v"] == "2" and g["end"] >= since]
    assert gaps == []  # Pi 2's telemetry never stopped
    assert outcome.recovery_s["2"] == 0.0


def test_every_command_sent_to_a_stopped_vehicle_agent_is_acked_once(farm: Farm) -> None:
    """SIGSTOP for 5 s: its session's lease runs out, what was sent meanwhile is lost on
    the way; the client's re-sends bring each command an ack after SIGCONT."""
    since = time.time()
    fault = faults.sigstop(farm, "1", 5.0)
    outcome = checked(farm, since, fault)
    assert outcome.resent > 0


@pytest.mark.slow
def test_a_pi_link_down_for_60_s_finds_its_vehicle_home(farm: Farm) -> None:
    flying(farm, "1", fresh=True)
    since = time.time()
    fault = faults.link_down(farm, "1", 60.0)
    checked(farm, since, fault)
    status = status_after(farm, "1", fault.healed)
    assert status["landed"], status  # held at 5 s, home from 8 s: landed long before
