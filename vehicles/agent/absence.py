"""Sources whose liveliness went: when their loss counts, and a return on probation.

Theory of operation. A router restart or a short partition drops every liveliness token
at once, and they come back within a second: a loss counts only once the token has been
gone for ``grace_s`` (ArduPilot's FS_GCS_TIMEOUT, 5 s). A token back within the grace
may be the same process, reconnected, or a new one under the same name (an agent killed
and restarted by its supervisor, which waits for a start and flies nothing): liveliness
cannot tell them apart. So the source in charge of the vehicle that comes back is on
probation: it must show it is the same by a command (a re-send of what it has in flight
is one; its client sends those as soon as it sees the vehicle again) within ``grace_s``,
or its loss counts then. Sans-IO: ``now`` is passed in.
"""

from __future__ import annotations

from dataclasses import dataclass, field

GONE = "gone"  # its token gone for the grace
SILENT = "silent"  # back, but no command from it since


@dataclass
class Absences:
    grace_s: float
    gone: dict[str, float] = field(default_factory=dict)  # name -> when its loss counts
    probation: dict[str, float] = field(default_factory=dict)  # name -> show life by then

    def lost(self, name: str, now: float) -> bool:
        """``name``'s token went; True when its loss counts at once (no grace)."""
        self.probation.pop(name, None)
        if self.grace_s <= 0:
            return True
        self.gone.setdefault(name, now + self.grace_s)
        return False

    def back(self, name: str, now: float, in_charge: bool) -> None:
        """``name``'s token came back; ``in_charge``: it controls the vehicle."""
        if self.gone.pop(name, None) is not None and in_charge:
            self.probation[name] = now + self.grace_s

    def heard(self, name: str) -> None:
        """A command came from ``name``: it is there (and the same, on probation)."""
        if self.probation:
            self.probation.pop(name, None)

    def due(self, now: float) -> list[tuple[str, str]]:
        """(name, GONE | SILENT) of the losses that count now."""
        out = []
        for table, why in ((self.gone, GONE), (self.probation, SILENT)):
            for name, at in list(table.items()):
                if now >= at:
                    del table[name]
                    out.append((name, why))
        return out

    def next_deadline(self) -> float | None:
        times = [*self.gone.values(), *self.probation.values()]
        return min(times) if times else None
