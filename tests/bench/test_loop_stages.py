"""The guidance-loop bench's sans-IO parts: the stage join, and the camera's wrap along rows."""

from __future__ import annotations

import math

import msgspec
import pytest

from fabric.messages import Pose
from vehicles.bench.camera import WRAP_MARGIN_M, field_of_size, wrapped
from vehicles.bench.stages import STAGES, join


def record(seq: int, received: float, seen: float, *commands: tuple[str, float]) -> dict:
    return {"seq": seq, "capture_s": 0.0, "received": received, "seen": seen,
            "commands": [list(c) for c in commands], "dropped": 0}  # fmt: skip


def test_each_stage_is_the_gap_between_its_marks() -> None:
    stamps = {1: 10.000, 2: 10.033, 3: 10.066}
    records = [record(1, 10.001, 10.004, ("a-1", 10.0045)),
               record(3, 10.067, 10.070, ("a-2", 10.0705))]  # fmt: skip
    executed = {"a-1": (10.0060, 10.0055), "a-2": (10.0720, 10.0712)}
    result = join(range(1, 4), stamps, records, executed)
    c = result.counts
    assert (c.published, c.taken, c.dropped, c.commands, c.executed) == (3, 2, 1, 2, 2)
    got = {name: [round(v, 6) for v in values] for name, values in result.samples.items()}
    assert got == {
        "frame delivery": [1.0, 1.0],
        "vision": [3.0, 3.0],
        "decision": [0.5, 0.5],
        "command delivery": [1.0, 0.7],
        "vehicle agent": [0.5, 0.8],
        "total": [6.0, 6.0],
    }
    stages = result.as_json()["stages"]
    assert list(stages) == [name.replace(" ", "_") + "_ms" for name in STAGES]
    assert stages["total_ms"]["n"] == 2


def test_frames_outside_the_window_commands_not_executed_and_queued_ones() -> None:
    stamps = {k: 10.0 + k for k in range(1, 6)}
    records = [
        record(1, 11.0, 11.0, ("x", 11.0)),  # before the window
        record(2, 12.0, 12.001),  # no command: the mission between steps
        record(3, 13.0, 13.001, ("y", 13.002)),  # superseded: never executed
        record(4, 14.0, 14.001, ("z", 14.002)),
    ]  # executed after waiting: no split
    executed = {"x": (11.01, 11.0), "z": (14.01, None)}
    result = join(range(2, 6), stamps, records, executed)
    c = result.counts
    assert (c.published, c.taken, c.dropped, c.without_command) == (4, 3, 1, 1)
    assert (c.commands, c.executed, c.not_executed, c.queued) == (2, 1, 1, 1)
    assert [round(v, 6) for v in result.samples["total"]] == [10.0]
    assert result.samples["vehicle agent"] == []


@pytest.mark.parametrize("heading", [0.0, 30.0])
def test_the_camera_pose_wraps_back_into_the_rows(heading: float) -> None:
    base = field_of_size(160, 120)
    rows = msgspec.structs.replace(base.rows, heading_deg=heading)
    spec = msgspec.structs.replace(base, rows=rows)
    h = math.radians(heading)

    def at(along: float, across: float = 0.4) -> Pose:
        north = rows.start_north_m + along * math.cos(h) - across * math.sin(h)
        east = rows.start_east_m + along * math.sin(h) + across * math.cos(h)
        return Pose(north_m=north, east_m=east, down_m=-2.0, yaw_deg=heading)

    def field(p: Pose) -> tuple[float, float]:
        dn, de = p.north_m - rows.start_north_m, p.east_m - rows.start_east_m
        return dn * math.cos(h) + de * math.sin(h), -dn * math.sin(h) + de * math.cos(h)

    end = rows.length_m - WRAP_MARGIN_M
    assert wrapped(at(end - 1.0), spec) == at(end - 1.0)  # inside: untouched
    for past in (0.5, 10.0, 100.0):
        p = wrapped(at(end + past), spec)
        along, across = field(p)
        assert WRAP_MARGIN_M <= along <= end + 1e-9
        assert across == pytest.approx(0.4)  # across the rows it stays where it was
        assert (p.down_m, p.yaw_deg) == (-2.0, heading)
