"""The network tests' farm: made, kept flying missions, and always taken down."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from vehicles.bench import netns
from vehicles.bench.farm import Farm, FarmSpec
from vehicles.bench.missions import KeeperThread

# the vehicles' controller-loss RTL comes 3 s after the hold, so that a 10 s link down
# (hold at the 5 s grace) shows the whole rule; everything else is the default
SPEC = FarmSpec(rtl_after_s=3.0)


def make_farm(spec: FarmSpec, workdir: Path) -> Iterator[Farm]:
    reason = netns.available()
    if reason:
        pytest.skip(reason)
    netns.sweep()
    farm = Farm(spec, workdir).start()  # stops what it started if it fails
    keeper = KeeperThread(farm)
    keeper.start()
    try:
        yield farm
    finally:
        keeper.close()
        farm.stop()
    assert not keeper.errors, keeper.errors
