"""The network tests' invariants, on journals written here: each broken one is named."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from agents.ndvi.readings import ReadingStore
from fabric.messages import NdviReading
from vehicles import mavlink as mav
from vehicles.bench.invariants import Tail, check


class FakeFarm:
    def __init__(self, folder: Path) -> None:
        self.dir = folder
        self.deaths: list[str] = []

    def path(self, name: str) -> Path:
        return self.dir / name

    def died(self) -> list[str]:
        return self.deaths


def write(path: Path, *records: dict[str, Any]) -> None:
    with path.open("a") as f:
        f.writelines(json.dumps(r) + "\n" for r in records)


def servo(sysid: int, ch: int, pwm: int, confirmation: int = 0) -> dict[str, Any]:
    return {"at": 1.0, "sysid": sysid, "type": "COMMAND_LONG",
            "command": int(mav.MavCmd.DO_SET_SERVO), "params": [ch, pwm, 0, 0, 0, 0, 0],
            "confirmation": confirmation}  # fmt: skip


def sent(v: str, cid: str, ch: int, pwm: int, at: float = 10.0) -> dict[str, Any]:
    return {"e": "sent", "v": v, "id": cid, "ch": ch, "pwm": pwm, "at": at}


def end(v: str, cid: str, status: str, local: bool = False, sends: int = 1) -> dict[str, Any]:
    return {"e": "end", "v": v, "id": cid, "status": status, "detail": "", "local": local,
            "sends": sends, "at": 11.0}  # fmt: skip


def raw(v: str, cid: str, status: str, ack_at: float) -> dict[str, Any]:
    return {"e": "raw", "v": v, "id": cid, "status": status, "ack_at": ack_at, "at": 11.0}


def reading(vehicle: str, seq: int) -> NdviReading:
    return NdviReading(vehicle=vehicle, seq=seq, capture_s=0.0, time_boot_s=0.0,
                       index="gndvi", mean=0.2, valid_px=1, excluded_px=0,
                       vegetation_fraction=0.0)  # fmt: skip


def test_a_clean_run_breaks_nothing(tmp_path: Path) -> None:
    farm = FakeFarm(tmp_path)
    write(tmp_path / "commander.jsonl", sent("1", "a", 10, 500), end("1", "a", "done"),
          raw("1", "a", "done", 5.0), raw("1", "a", "done", 5.0),  # sent again: the same
          sent("2", "b", 10, 500), end("2", "b", "expired", local=True, sends=4))  # fmt: skip
    write(tmp_path / "commands-1.jsonl", servo(1, 10, 500), servo(1, 10, 500, confirmation=1))
    write(tmp_path / "ground.jsonl", {"e": "gap", "v": "1", "start": 9.0, "end": 12.5},
          {"e": "seen", "v": "1", "at": 12.5}, {"e": "seen", "v": "2", "at": 12.0},
          {"e": "reading", "v": "1", "seq": 1, "at": 9.0},
          *({"e": "alive", "kind": "x", "name": n, "online": True, "at": 12.1}
            for n in ("1", "2", "ndvi-1", "ndvi-2", "vision")))  # fmt: skip
    store = ReadingStore(tmp_path / "ndvi-1.db")
    store.add(reading("1", 1))
    store.close()
    out = check(farm, 0.0, 20.0, heal_at=12.0)  # type: ignore[arg-type]
    assert out.violations() == []
    assert (out.commands, out.unanswered, out.resent) == (2, 1, 1)
    assert out.recovery_s == {"1": 0.5, "2": 0.0}
    assert out.readings == 1


def test_each_broken_invariant_is_named(tmp_path: Path) -> None:
    farm = FakeFarm(tmp_path)
    farm.deaths = ["vehicle-1 exited with 1"]
    write(tmp_path / "commander.jsonl",
          sent("1", "twice", 10, 501), end("1", "twice", "done"),
          sent("1", "never", 10, 502), end("1", "never", "done"),
          sent("1", "lost", 10, 503),
          sent("2", "two-acks", 10, 504), end("2", "two-acks", "rejected"),
          raw("2", "two-acks", "rejected", 1.0), raw("2", "two-acks", "done", 2.0))  # fmt: skip
    write(tmp_path / "commands-1.jsonl", servo(1, 10, 501), servo(1, 10, 501))
    write(tmp_path / "ground.jsonl", {"e": "reading", "v": "1", "seq": 7, "at": 1.0})
    out = check(farm, 0.0, 20.0, heal_at=12.0)  # type: ignore[arg-type]
    broken = out.violations()
    assert any(v.startswith("executed twice: vehicle 1 twice") for v in broken)
    assert any(v.startswith("acked done, never executed: vehicle 1 never") for v in broken)
    assert any(v.startswith("no terminal ack: vehicle 1 lost") for v in broken)
    assert any(v.startswith("two different terminal acks: vehicle 2 two-acks") for v in broken)
    assert "reading stored and published, missing: vehicle 1 seq 7" in broken
    assert "telemetry of 1 not back" in broken
    assert "liveliness of vision not back" in broken
    assert "process died: vehicle-1 exited with 1" in broken


def test_a_journal_is_read_on_from_where_it_stopped(tmp_path: Path) -> None:
    path = tmp_path / "j.jsonl"
    tail = Tail(path)
    assert tail.read() == []
    path.write_text('{"n": 1}\n{"n": 2')  # the second line is being written
    assert tail.read() == [{"n": 1}]
    with path.open("a") as f:
        f.write('}\n{"n": 3}\n')
    assert tail.read() == [{"n": 1}, {"n": 2}, {"n": 3}]
