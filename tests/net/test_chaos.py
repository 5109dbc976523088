"""A short chaos run: random faults for 40 s on a farm flying circle missions,
every invariant checked after each fault and over the whole run (``uav bench chaos``)."""

from __future__ import annotations

import random
from collections.abc import Iterator

import pytest
from net.farms import make_farm

from vehicles.bench.chaos import run_chaos, summary
from vehicles.bench.farm import Farm, FarmSpec
from vehicles.bench.faults import FAULTS

pytestmark = [pytest.mark.integration, pytest.mark.xdist_group("netns-farm")]


@pytest.fixture(scope="module")
def chaos_farm(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Farm]:
    yield from make_farm(FarmSpec(seed=7), tmp_path_factory.mktemp("chaos"))


def test_random_faults_for_40_s_break_no_invariant(chaos_farm: Farm) -> None:
    # the short faults, so that 40 s draw several (the long ones each have their own test in
    # test_faults.py, and `uav bench chaos` draws them all)
    names = [n for n in FAULTS if n not in ("link-10s", "link-60s", "lossy")]
    report = run_chaos(chaos_farm, 40.0, random.Random(7), names)
    s = summary(report)
    print(s)
    assert report.violations() == []
    assert s["faults"] >= 3
    assert s["commands"] > 100
    assert s["exactly_once_violations"] == 0
    assert s["readings_lost"] == 0
