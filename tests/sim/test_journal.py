"""The simulator's command log: what the autopilot was told, one execution per first
transmission."""

from __future__ import annotations

from pathlib import Path

from sim.sim_harness import Harness

from vehicles import mavlink as mav
from vehicles.sim import journal
from vehicles.sim.journal import CommandLog


def test_every_command_and_mode_change_is_journaled_retries_counted_apart(
    tmp_path: Path,
) -> None:
    h = Harness(sysid=1)
    h.v.journal = []
    h.command(mav.MavCmd.DO_SET_SERVO, 10, 1500)
    h.send("COMMAND_LONG", target_system=1, target_component=1,
           command=mav.MavCmd.DO_SET_SERVO, param1=10, param2=1500, confirmation=1)  # fmt: skip
    h.command(mav.MavCmd.DO_SET_SERVO, 10, 1501)
    h.send("SET_MODE", target_system=1, base_mode=1, custom_mode=mav.CopterMode.GUIDED)
    h.send("HEARTBEAT", type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4)
    log = CommandLog(tmp_path / "commands.jsonl")
    log.record(h.v.sysid, h.v.journal)
    log.close()
    records = journal.read(tmp_path / "commands.jsonl")
    assert [r["type"] for r in records] == ["COMMAND_LONG"] * 3 + ["SET_MODE"]
    assert [r["confirmation"] for r in records] == [0, 1, 0, 0]
    done = journal.executions(records)
    servo = mav.MavCmd.DO_SET_SERVO
    assert done[(1, servo, (10.0, 1500.0, 0, 0, 0, 0, 0))] == 1  # the retry is not a second
    assert done[(1, servo, (10.0, 1501.0, 0, 0, 0, 0, 0))] == 1
    assert done[(1, -1, (float(mav.CopterMode.GUIDED),))] == 1


def test_a_log_cut_short_is_read_up_to_its_last_whole_line(tmp_path: Path) -> None:
    path = tmp_path / "commands.jsonl"
    path.write_text('{"at": 1, "sysid": 1, "type": "SET_MODE", "command": -1, "params": [4.0], '
                    '"confirmation": 0}\n{"at": 2, "sysid"')  # fmt: skip
    assert len(journal.read(path)) == 1
    assert journal.read(tmp_path / "absent.jsonl") == []


def test_without_a_command_log_nothing_is_kept() -> None:
    h = Harness(sysid=1)
    h.command(mav.MavCmd.DO_SET_SERVO, 10, 1500)
    assert h.v.journal is None
