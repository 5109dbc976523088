"""A farm on a real network for the network tests: hosts in Linux network namespaces.

One farm per test module (starting a dozen processes costs seconds): each test injects
its fault into it and checks every invariant over the commands of its own window. A
mission keeper keeps the fleet flying circle missions between the faults. Without root
or namespaces the tests are skipped, saying why; whatever happens, the farm's processes
are stopped and its namespaces deleted, and namespaces a killed run left are swept first.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from fabric.errors import FabricError
from vehicles.bench import netns
from vehicles.bench.farm import Farm, FarmSpec
from vehicles.bench.invariants import Journals
from vehicles.bench.missions import MissionKeeper

# the vehicles' controller-loss RTL comes 3 s after the hold, so that a 10 s link down
# (hold at the 5 s grace) shows the whole rule; everything else is the default
SPEC = FarmSpec(rtl_after_s=3.0)


class Keeper(threading.Thread):
    """The mission keeper, polled every second on its own thread until stopped."""

    def __init__(self, farm: Farm) -> None:
        super().__init__(daemon=True, name="mission-keeper")
        self.keeper = MissionKeeper(farm, Journals(farm))
        self.stop = threading.Event()
        self.errors: list[str] = []

    def run(self) -> None:
        while not self.stop.wait(1.0):
            try:
                self.keeper.poll()
            except FabricError as exc:  # a mission agent that did not start: said at the end
                self.errors.append(str(exc))


def make_farm(spec: FarmSpec, workdir: Path) -> Iterator[Farm]:
    reason = netns.available()
    if reason:
        pytest.skip(reason)
    netns.sweep()
    farm = Farm(spec, workdir).start()  # stops what it started if it fails
    keeper = Keeper(farm)
    keeper.start()
    try:
        yield farm
    finally:
        keeper.stop.set()
        keeper.join(timeout=30)
        farm.stop()
    assert not keeper.errors, keeper.errors


@pytest.fixture(scope="module")
def farm(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Farm]:
    yield from make_farm(SPEC, tmp_path_factory.mktemp("farm"))
