"""The flight log: one escaped JSON object per line, rotated under a size cap."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fabric.messages import LogRecord
from vehicles.agent.flightlog import FlightLog, line_of

FORGED = '"}\n{"source": "vehicle", "at": 0, "record": {"forged": true}}\u2028\u2029\x85\r\x1b[2J'


def test_a_field_name_or_value_cannot_start_a_line_of_its_own(tmp_path: Path) -> None:
    flight = FlightLog(tmp_path / "flight.log", 1 << 20, 1)
    flight.write(LogRecord(source="agent", record={FORGED: FORGED, "n": float("nan")}))
    text = (tmp_path / "flight.log").read_text()
    assert len(text.splitlines()) == 1  # splitlines also breaks at U+2028 and U+2029
    record = json.loads(text)
    assert record["record"][FORGED] == FORGED
    assert record["record"]["n"] is None


@settings(max_examples=200)
@given(st.dictionaries(st.text(), st.text() | st.floats() | st.integers(), max_size=4))
def test_every_record_is_one_json_object_on_one_line(record: dict[str, object]) -> None:
    line = line_of(LogRecord(source="agent", record=record))
    text = line.decode()
    assert text.endswith("\n")
    assert text.splitlines() == [text[:-1]]
    assert json.loads(text)["source"] == "agent"


def test_the_log_rotates_under_its_cap_and_keeps_the_newest(tmp_path: Path) -> None:
    path = tmp_path / "state" / "flight-1.log"
    flight = FlightLog(path, max_bytes=10_000, keep=2)
    for n in range(400):
        flight.write(LogRecord(source="agent", record={"n": n, "pad": "x" * 200}))
    files = flight.files()
    assert files == [path, path.with_name("flight-1.log.1"), path.with_name("flight-1.log.2")]
    assert all(f.stat().st_size <= 10_000 for f in files)
    lines = [json.loads(ln) for f in reversed(files) for ln in f.read_text().splitlines()]
    numbers = [r["record"]["n"] for r in lines]
    assert numbers == list(range(numbers[0], 400))  # the newest, in order, none torn
    assert flight.rotations >= 10


def test_an_existing_log_is_continued_and_counted(tmp_path: Path) -> None:
    path = tmp_path / "flight.log"
    path.write_bytes(b"x" * 9_990 + b"\n")
    flight = FlightLog(path, max_bytes=10_000, keep=1)
    flight.write(LogRecord(source="agent", record={"n": 1}))
    assert path.with_name("flight.log.1").stat().st_size == 9_991
    assert json.loads(path.read_text())["record"] == {"n": 1}


@pytest.mark.parametrize("keep", [0, 1])
def test_keep_zero_starts_afresh(tmp_path: Path, keep: int) -> None:
    path = tmp_path / "flight.log"
    flight = FlightLog(path, max_bytes=5_000, keep=keep)
    for n in range(100):
        flight.write(LogRecord(source="agent", record={"n": n, "pad": "x" * 100}))
    assert len(flight.files()) == keep + 1
    assert sum(f.stat().st_size for f in flight.files()) <= (keep + 1) * 5_000
