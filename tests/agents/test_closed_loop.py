"""Closed-loop crop-row following: mission + vision + vehicle core + simulated copter and
camera, in memory under a fake clock (the real-process version is `uav demo`'s test)."""

from __future__ import annotations

import itertools
import math
from collections import Counter

import msgspec
import pytest
from closed_loop import ClosedLoop

from agents.demo import metrics as dm
from agents.mission.croprow import MissionConfig
from vehicles.sim.fieldmodel import FieldGeometry, default_field


def _metrics(cl: ClosedLoop) -> tuple[float, list[float], list[int]]:
    """The demo's own metrics of the path (cross-track RMS, coverage per row) and the row
    each follow leg was over, in order."""
    geom = FieldGeometry(cl.spec)
    path = [dm.Sample(0.0, n, e, 2.0, 0.0, s) for n, e, s in cl.path]
    rms = dm.cross_track_rms(path, geom)
    assert rms is not None
    legs: list[int] = []
    for following, leg in itertools.groupby(path, key=lambda p: p.state == "follow"):
        if following:
            rows = Counter(geom.cross_track(p.north_m, p.east_m).row for p in leg)
            legs.append(rows.most_common(1)[0][0])
    return rms, dm.row_coverage(path, geom), legs


@pytest.mark.parametrize(
    ("seed", "speed"),
    [pytest.param(1, 2.0, marks=pytest.mark.slow), pytest.param(2, 2.0, marks=pytest.mark.slow),
     (4, 2.0), (3, 5.0)],
)  # fmt: skip
def test_follows_every_row_of_the_default_field(seed: int, speed: float) -> None:
    """Seed 4 at 2 m/s once settled on the neighbour row at a row start, where only the
    far ends of the rows were in view; 5 m/s is the thesis' second field speed."""
    field = msgspec.structs.replace(default_field(), seed=seed)
    rows = field.rows
    config = MissionConfig(rows=rows.count, row_spacing_m=rows.spacing_m, speed_m_s=speed)
    cl = ClosedLoop(field, config)
    cl.run(max_s=400.0)
    m = cl.mission
    assert m.state == "done"
    assert m.counters.rows_followed == 5
    assert m.counters.holds == 0
    rms, covered, legs = _metrics(cl)
    assert legs == [0, 1, 2, 3, 4]  # each row once, in order
    assert rms <= 0.10
    assert min(covered) >= 0.90
    north, east, _ = cl.path[-1]
    assert math.hypot(north, east) <= 1.0  # landed at home
    assert cl.pair.core.model.landed


def test_unknown_row_count_ends_when_a_search_fails() -> None:
    rows = msgspec.structs.replace(default_field().rows, count=3, length_m=12.0)
    field = msgspec.structs.replace(default_field(), rows=rows)
    cl = ClosedLoop(field, MissionConfig(rows=None))  # unknown row count: until none found
    cl.run(max_s=300.0)
    assert cl.mission.state == "done"
    assert cl.mission.counters.rows_followed == 3
    assert cl.mission.counters.failed_searches == 1


@pytest.mark.parametrize(
    ("heading", "bow", "spacing", "speed", "seed"),
    [(37.0, 0.4, 0.75, 2.0, 3), (250.0, 0.3, 0.9, 5.0, 4)],
)
def test_rows_at_an_angle_with_their_heading_given(
    heading: float, bow: float, spacing: float, speed: float, seed: int
) -> None:
    """Rows at an angle to north, bowed, starting 4 m ahead along them: told the heading,
    the mission turns to it after take-off and flies the field as at 0 deg. The second
    field's edge row has a comb confidence of 0-0.2 for metres (one neighbour, 0.9 m
    apart): it is followed on its support."""
    base = default_field()
    h = math.radians(heading)
    rows = msgspec.structs.replace(
        base.rows, heading_deg=heading, bow_m=bow, spacing_m=spacing,
        start_north_m=4 * math.cos(h), start_east_m=4 * math.sin(h),
    )  # fmt: skip
    field = msgspec.structs.replace(base, rows=rows, seed=seed)
    config = MissionConfig(rows=5, row_spacing_m=spacing, row_heading_deg=heading,
                           speed_m_s=speed)  # fmt: skip
    cl = ClosedLoop(field, config)
    cl.run(max_s=400.0)
    assert cl.mission.state == "done"
    rms, covered, legs = _metrics(cl)
    assert legs == [0, 1, 2, 3, 4]
    assert rms <= 0.10
    assert min(covered) >= 0.90
