"""`uav top`: the table's model from samples to rows and text (fabric.fleet_table), and the
terminal view under tmux against a live fleet: two vehicles with their modes, a takeoff
seen, sorting keys, `q` quits."""

from __future__ import annotations

import shutil
import subprocess
import threading
import time
import uuid
from collections.abc import Callable, Iterator

import pytest
from live import LiveFleet, live_fleet
from support import ROOT, UAV, run_uav

from fabric.cli_top import _key_action, sort_column
from fabric.errors import FabricError
from fabric.fleet_table import STALE_S, VEHICLE_COLUMNS, FleetTable, render, sorted_rows
from fabric.messages import Ack, AgentStatus, Battery, Gps, Position, Status, Velocity


def _fed() -> FleetTable:
    table = FleetTable(window_s=5.0)
    for vid, mode, armed, alt in (("1", "GUIDED", True, 10.0), ("2", "STABILIZE", False, 0.0),
                                  ("10", "RTL", True, 4.5)):  # fmt: skip
        table.on_presence("vehicle", vid, True, 0.0)
        status = Status(mode=mode, armed=armed, link="ok", controller="cli" if armed else "")
        table.on_telemetry(vid, "status", status, 1.0)
        table.on_telemetry(vid, "position", Position(alt_rel_m=alt), 1.0)
        table.on_telemetry(vid, "velocity", Velocity(ground_speed_m_s=alt / 2), 1.0)
        table.on_telemetry(vid, "battery", Battery(voltage_v=12.4, remaining_pct=87.0), 1.0)
        table.on_telemetry(vid, "gps", Gps(fix_type=3, satellites=10), 1.0)
    return table


def test_one_row_per_vehicle_with_what_its_telemetry_said() -> None:
    rows = {r.vehicle: r for r in _fed().vehicle_rows(2.0)}
    assert list(rows) == ["1", "10", "2"]
    one = rows["1"]
    assert (one.mode, one.armed, one.alt_m, one.speed_m_s, one.battery_pct, one.gps, one.link,
            one.controller) == ("GUIDED", True, 10.0, 5.0, 87.0, "3D 10", "ok", "cli")  # fmt: skip


def test_commands_per_second_over_the_window_and_fleet_puts_count_for_everyone() -> None:
    table = _fed()
    for i in range(10):
        table.on_command("1", 10.0 + i * 0.1)
    table.on_command("*", 10.5)
    assert table.commands_per_s("1", 11.0) == pytest.approx(11 / 5)
    assert table.commands_per_s("2", 11.0) == pytest.approx(1 / 5)
    assert table.commands_per_s("1", 20.0) == 0.0  # the window moved on


def test_the_last_ack_and_a_silent_or_gone_vehicle() -> None:
    table = _fed()
    table.on_ack("2", Ack(id="a-1", command="takeoff", status="rejected"), 3.0)
    table.on_presence("vehicle", "10", False, 4.0)
    rows = {r.vehicle: r for r in table.vehicle_rows(1.0 + STALE_S + 1.0)}
    assert rows["2"].last_ack == "rejected takeoff 2s ago"
    assert rows["1"].link == "stale"  # nothing heard for longer than STALE_S
    assert rows["10"].link == "offline"


def test_agents_have_rows_of_their_own() -> None:
    table = _fed()
    table.on_presence("agent", "croprow-1", True, 0.0)
    table.on_agent_state(AgentStatus(agent="croprow-1", vehicle="1", state="follow",
                                     detail="row 3 of 5"), 1.0)  # fmt: skip
    table.on_presence("agent", "ndvi-1", False, 2.0)
    (croprow, ndvi) = table.agent_rows(3.0)
    assert (croprow.agent, croprow.online, croprow.vehicle, croprow.state, croprow.detail) == (
        "croprow-1", True, "1", "follow", "row 3 of 5")  # fmt: skip
    assert (ndvi.agent, ndvi.online, ndvi.state) == ("ndvi-1", False, "")
    text = "\n".join(render(table, 3.0))
    assert "croprow-1        yes" in text


@pytest.mark.parametrize(
    ("name", "reverse", "order"),
    [("id", False, ["1", "2", "10"]), ("alt", True, ["1", "10", "2"]),
     ("mode", False, ["1", "10", "2"]), ("armed", False, ["1", "10", "2"])],
)  # fmt: skip
def test_rows_sort_by_any_column(name: str, reverse: bool, order: list[str]) -> None:
    rows = sorted_rows(_fed().vehicle_rows(2.0), sort_column(name), reverse)
    assert [r.vehicle for r in rows] == order


def test_the_text_is_bounded_by_the_width_and_marks_the_sort_column() -> None:
    lines = render(_fed(), 2.0, width=60, column=sort_column("alt"), reverse=True)
    assert all(len(line) <= 60 for line in lines)
    assert "sorted by alt (descending)" in render(_fed(), 2.0, column=3, reverse=True)[0]
    assert "ALT m*" in lines[2]
    assert lines[3].split()[:3] == ["1", "GUIDED", "ARMED"]


def test_network_text_cannot_drive_the_terminal() -> None:
    table = FleetTable()
    table.on_telemetry("1", "status", Status(mode="\x1b[2JEVIL\n"), 0.0)
    assert "\x1b" not in "\n".join(render(table, 0.0))


def test_keys_move_the_sort_and_q_quits() -> None:
    assert _key_action(ord(">"), 0, False) == (1, False)
    assert _key_action(ord("<"), 0, False) == (len(VEHICLE_COLUMNS) - 1, False)
    assert _key_action(ord("r"), 3, False) == (3, True)
    assert _key_action(ord("4"), 0, False) == (3, False)
    assert _key_action(ord("q"), 3, True) is None
    with pytest.raises(FabricError, match="unknown sort column 'altitude': one of id, mode"):
        sort_column("altitude")


def test_top_refuses_a_pipe_with_one_line() -> None:
    done = run_uav("top", "--no-multicast")
    assert done.returncode == 2
    assert done.stderr == "uav: error: uav top draws on a terminal: run it in one, or use --once\n"


# --- the terminal view, under tmux ------------------------------------------------------

TMUX = shutil.which("tmux")


@pytest.fixture(scope="module")
def live() -> Iterator[LiveFleet]:
    with live_fleet(2, speedup="10") as running:
        yield running


class Pane:
    """A tmux session running one command in a 150x30 window."""

    def __init__(self, argv: list[str]) -> None:
        assert TMUX is not None
        self.name = f"uav-top-{uuid.uuid4().hex[:8]}"
        command = " ".join(f"'{a}'" for a in argv) + "; echo top-exited-$?; sleep 60"
        subprocess.run([TMUX, "new-session", "-d", "-s", self.name, "-x", "150", "-y", "30",
                        "-c", str(ROOT), command], check=True)  # fmt: skip

    def text(self) -> str:
        done = subprocess.run([TMUX, "capture-pane", "-p", "-t", self.name], capture_output=True,
                              text=True, check=True)  # fmt: skip
        return done.stdout

    def wait_for(self, ok: Callable[[str], bool], what: str, timeout_s: float = 20.0) -> str:
        deadline = time.monotonic() + timeout_s
        while True:
            text = self.text()
            if ok(text):
                return text
            if time.monotonic() > deadline:
                raise AssertionError(f"no {what} on the screen:\n{text}")
            threading.Event().wait(0.2)  # the next redraw (2 Hz)

    def keys(self, *keys: str) -> None:
        assert TMUX is not None
        subprocess.run([TMUX, "send-keys", "-t", self.name, *keys], check=True)

    def close(self) -> None:
        assert TMUX is not None
        subprocess.run([TMUX, "kill-session", "-t", self.name], check=False)


def _row(text: str, vid: str) -> list[str]:
    for line in text.splitlines():
        if line.split()[:1] == [vid]:
            return line.split()
    return []


@pytest.mark.integration
@pytest.mark.skipif(TMUX is None, reason="tmux is not installed (make installs it)")
def test_top_shows_the_fleet_follows_a_takeoff_and_quits_on_q(live: LiveFleet) -> None:
    pane = Pane([*UAV, "top", *live.conn])
    try:
        text = pane.wait_for(lambda t: _row(t, "1")[1:2] == ["STABILIZE"]
                             and _row(t, "2")[1:2] == ["STABILIZE"], "two vehicles")  # fmt: skip
        assert "2/2 vehicles online" in text
        assert _row(text, "1")[2] == "disarmed"
        takeoff = live.uav("send", "1", "takeoff", "alt_m=10", "-q")
        assert takeoff.returncode == 0, takeoff.stderr
        text = pane.wait_for(lambda t: _row(t, "1")[1:3] == ["GUIDED", "ARMED"]
                             and float(_row(t, "1")[3]) > 9, "vehicle 1 flying")  # fmt: skip
        assert "done takeoff" in " ".join(_row(text, "1"))
        assert _row(text, "2")[1:3] == ["STABILIZE", "disarmed"]
        pane.keys("4", "r")  # sort by altitude, highest first
        text = pane.wait_for(lambda t: "sorted by alt (descending)" in t, "the new sort")
        lines = [ln.split()[0] for ln in text.splitlines() if ln.split()[:1] in (["1"], ["2"])]
        assert lines == ["1", "2"]
        pane.keys("q")
        pane.wait_for(lambda t: "top-exited-0" in t, "top quitting")
    finally:
        pane.close()
