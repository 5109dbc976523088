"""The guidance loop's stages: a frame's times joined across the bench, the agent and the vehicle.

Sans-IO: the frames the bench published (``seq`` -> the unix time it stamped just before
the put), the crop-row agent's frame trace (``agents.croprow.trace``: one record per
frame it took) and the vehicle agent's executed trace (per command id: when the command
reached it, ``received``, and when its MAVLink was written, ``at``) in; per-stage samples
(ms) and the frame counts out. A frame's stages, in order:

============== ============================================================================
frame delivery published -> the frame decoded in the agent's hands
vision         -> rows and the follower's guidance computed (the loop's turn included)
decision       -> the mission's setpoint issued (the command's ``issued_at``)
command        -> the command in the vehicle agent's callback
vehicle agent  -> its MAVLink written to the autopilot link
total          published -> MAVLink written
============== ============================================================================

Only frames whose command was executed count in the stages (a command queued behind
another has no ``received``: it counts in the total only). Frames the agent never took
are *dropped* (it fell behind and the camera kept the newest frame); frames it took that
sent no command (the mission between steps) are counted apart.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from vehicles.bench.stats import Summary, as_dict, summarize

STAGES = ("frame delivery", "vision", "decision", "command delivery", "vehicle agent", "total")
Executed = Mapping[str, tuple[float, float | None]]  # command id -> (at, received)


@dataclass
class FrameCounts:
    published: int = 0  # frames in the measured window
    taken: int = 0  # of those, taken by the agent
    dropped: int = 0  # never taken: displaced by newer frames while the agent was busy
    without_command: int = 0  # taken, but the mission sent nothing for them
    commands: int = 0  # sent for the window's frames
    executed: int = 0  # of those, with their MAVLink written
    queued: int = 0  # executed after waiting behind another (no per-stage split)

    @property
    def not_executed(self) -> int:
        """Commands with no executed record (superseded by a newer setpoint, or lost)."""
        return self.commands - self.executed


@dataclass
class LoopResult:
    counts: FrameCounts
    samples: dict[str, list[float]] = field(default_factory=lambda: {s: [] for s in STAGES})

    def summaries(self) -> dict[str, Summary]:
        return {name: summarize(values) for name, values in self.samples.items()}

    def as_json(self) -> dict[str, Any]:
        stages = {}
        for name, summary in self.summaries().items():
            stages[name.replace(" ", "_") + "_ms"] = {**as_dict(summary), "n": summary.n}
        counts = vars(self.counts) | {"not_executed": self.counts.not_executed}
        return {"frames": counts, "stages": stages}


def join(
    window: range, stamps: Mapping[int, float], records: Iterable[Mapping[str, Any]],
    executed: Executed,
) -> LoopResult:  # fmt: skip
    """The stages of the frames in ``window`` (their ``seq``)."""
    counts = FrameCounts(published=sum(1 for seq in window if seq in stamps))
    result = LoopResult(counts)
    for record in records:
        seq = int(record["seq"])
        if seq not in window or seq not in stamps:
            continue
        counts.taken += 1
        commands = record.get("commands") or []
        if not commands:
            counts.without_command += 1
        for ident, issued_at in commands:
            counts.commands += 1
            done = executed.get(str(ident))
            if done is None:
                continue
            counts.executed += 1
            _add(result.samples, stamps[seq], record, float(issued_at), done)
            counts.queued += done[1] is None
    counts.dropped = counts.published - counts.taken
    return result


def _add(
    samples: dict[str, list[float]], published: float, record: Mapping[str, Any],
    issued_at: float, done: tuple[float, float | None],
) -> None:  # fmt: skip
    at, received = done
    received_agent, seen = float(record["received"]), float(record["seen"])
    samples["total"].append((at - published) * 1000.0)
    if received is None:
        return
    marks = (published, received_agent, seen, issued_at, received, at)
    for name, (a, b) in zip(STAGES[:-1], itertools.pairwise(marks), strict=True):
        samples[name].append((b - a) * 1000.0)
