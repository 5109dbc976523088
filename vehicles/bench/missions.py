"""Keeps a farm's fleet flying circle missions, as an operator would, through the faults.

A circle agent flies one mission and exits (0: flown, 3: ended early but safely, e.g. the
vehicle held and flew home when it lost its controller). :meth:`MissionKeeper.poll`, called
now and then, starts the next mission once the vehicle has landed and disarmed; a vehicle
left flying with no mission agent in charge (its Pi rebooted: the restarted agent waits
for a start) is first sent home by the operator (``rtl`` from the ground station), and
the waiting agent is started with ``start_mission`` once it has landed. Exit codes are
counted in ``ended``.
"""

from __future__ import annotations

import threading
import time
from collections import Counter

from fabric.errors import FabricError
from vehicles.bench.farm import VEHICLES, Farm
from vehicles.bench.invariants import Journals

RTL_AGAIN_S = 60.0  # an operator's RTL that did not bring it down: asked again


class MissionKeeper:
    def __init__(self, farm: Farm, journals: Journals) -> None:
        self.farm = farm
        self.journals = journals
        self.ended: Counter[int] = Counter()  # mission agents' exit codes
        self.started = 0
        self._rtl_at: dict[str, float] = {}

    def poll(self) -> None:
        for vid in VEHICLES:
            self._one(vid)

    def _one(self, vid: str) -> None:
        role = f"circle-{vid}"
        child = self.farm.procs.get(role)
        if child is not None and child.popen.poll() is not None:
            self.ended[child.popen.returncode] += 1
            self.farm.retired.append(self.farm.procs.pop(role))
            child = None
        if child is not None and vid not in self.farm.waiting:
            return  # flying its mission
        status = self.journals.status(vid)
        if status is None or status["link"] != "ok":
            return
        if status["landed"] and not status["armed"]:
            self._rtl_at.pop(vid, None)
            if child is not None:  # restarted after a reboot: it waits for a start
                self.farm.order(vid, "start_mission", f'{{"agent": "{role}"}}', wait=False)
                self.farm.waiting.discard(vid)
            else:
                self.farm.start_circle(vid)
            self.started += 1
        elif not status["controller"] and status["mode"] != "RTL" and self._rtl_due(vid):
            self._rtl_at[vid] = time.monotonic()
            self.farm.order(vid, "rtl", wait=False)

    def _rtl_due(self, vid: str) -> bool:
        return time.monotonic() - self._rtl_at.get(vid, -RTL_AGAIN_S) >= RTL_AGAIN_S


class KeeperThread(threading.Thread):
    """A :class:`MissionKeeper` polled every ``period_s`` on its own thread until
    ``stop`` is set; a mission agent that would not start is noted in ``errors``."""

    def __init__(self, farm: Farm, period_s: float = 1.0) -> None:
        super().__init__(daemon=True, name="mission-keeper")
        self.keeper = MissionKeeper(farm, Journals(farm))
        self.period_s = period_s
        self.stop = threading.Event()
        self.errors: list[str] = []

    def run(self) -> None:
        while not self.stop.wait(self.period_s):
            try:
                self.keeper.poll()
            except FabricError as exc:
                self.errors.append(str(exc))

    def close(self) -> None:
        self.stop.set()
        self.join(timeout=30)
