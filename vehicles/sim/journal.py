"""The simulator's command log: one JSON line per command the autopilot was told.

``uav sim --command-log FILE`` appends a line for every COMMAND_LONG, COMMAND_INT and
SET_MODE a vehicle receives: unix time, system id, message type, MAV_CMD (SET_MODE: its
custom mode), the seven parameters and MAVLink's ``confirmation`` (0 on a first
transmission, counted up by a sender's retries). It is the autopilot's own record of what
it was asked to do, apart from the vehicle agent that asked, so a test can check that no
fabric command was executed twice: each first transmission (``confirmation`` 0) of a
command with given parameters is one execution. Lines are appended and flushed as they
come, so a log survives the simulator's restart and a reader sees them at once.
"""

from __future__ import annotations

import json
import math
import time
from collections import Counter
from pathlib import Path
from typing import Any, TextIO

Execution = tuple[int, int, tuple[float, ...]]  # (sysid, command, parameters; NaN as -0.0)


def _record(sysid: int, msg: Any, at: float) -> dict[str, Any]:
    kind = msg.get_type()
    params: tuple[float, ...]
    if kind == "SET_MODE":
        command, params = -1, (float(msg.custom_mode),)
        confirmation = 0
    elif kind == "COMMAND_INT":
        command = int(msg.command)
        params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y),
                  msg.z)  # fmt: skip
        confirmation = 0  # COMMAND_INT has no confirmation field
    else:
        command = int(msg.command)
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                  msg.param7)  # fmt: skip
        confirmation = int(msg.confirmation)
    return {"at": round(at, 6), "sysid": sysid, "type": kind, "command": command,
            "params": [float(p) for p in params], "confirmation": confirmation}  # fmt: skip


class CommandLog:
    """Appends the records of what a vehicle was told to ``path``."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._file: TextIO = self.path.open("a", encoding="utf-8")

    def record(self, sysid: int, msgs: list[Any]) -> None:
        now = time.time()
        self._file.writelines(json.dumps(_record(sysid, m, now)) + "\n" for m in msgs)
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def read(path: str | Path) -> list[dict[str, Any]]:
    """Every record of a command log (a line cut short by a kill is skipped)."""
    out = []
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        return []
    for line in text.splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


def executions(records: list[dict[str, Any]]) -> Counter[Execution]:
    """How many times each (sysid, command, parameters) was executed: its first
    transmissions (a retry repeats a transmission, it is not another execution)."""
    return Counter(
        (int(r["sysid"]), int(r["command"]), tuple(_param(p) for p in r["params"]))
        for r in records
        if r["confirmation"] == 0
    )


def _param(value: float) -> float:
    return -0.0 if math.isnan(value) else value  # NaN (unset) never equals itself: a key
