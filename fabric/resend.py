"""When a client sends an unanswered command again: a sans-IO schedule of re-sends.

Theory of operation. Zenoh delivers a put to the subscribers it reaches at that moment;
across a partition, a router restart or a stalled process a command or its ack is lost,
and nothing in zenoh tries again. The client therefore sends an unanswered command again,
with the same id and payload, and the vehicle's duplicate table makes that exactly-once:
a re-send of a command that ended is answered with its terminal ack again, one still
queued or running is ignored (its terminal ack follows).

Each tracked command (its key: the client's ``(vehicle, id)``) is sent again

- before any ack: ``first_s`` after it was sent, then at doubling intervals up to
  ``max_s``;
- after a non-terminal ack (the vehicle has it): every ``confirmed_s``, in case its
  terminal ack is lost;
- at once when its vehicle's liveliness comes back (:meth:`Resends.peer_back`): a link
  healed, a router restarted, the vehicle agent was resumed;

and never after its terminal ack. With a TTL and no ack, it stops when the TTL ends: the
command *expired* unanswered (:meth:`Resends.due` reports it; the vehicle will not run it
any more, though it may have run it and lost the ack). Without news for ``horizon_s`` it
is dropped (``abandoned``). At most ``per_s`` re-sends a second go out (bursts of
``burst``), the oldest first, so a backlog of unanswered commands is not doubled.
Nothing here reads a clock: ``now`` is monotonic seconds, passed in.
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass, field
from typing import Generic, TypeVar

K = TypeVar("K", bound=Hashable)


@dataclass(frozen=True)
class ResendPolicy:
    first_s: float = 1.0  # unanswered this long: sent again
    max_s: float = 2.0  # the interval doubles up to this, until a first ack
    confirmed_s: float = 5.0  # after a non-terminal ack (a lost terminal ack)
    horizon_s: float = 600.0  # no news this long: given up (the vehicle's rtl_timeout_s)
    per_s: float = 50.0  # re-sends a second, at most (all commands of the client)
    burst: int = 20  # after a partition: its backlog spread out, not one flood

    def __post_init__(self) -> None:
        if not (0 < self.first_s <= self.max_s and self.confirmed_s > 0 and self.per_s > 0):
            raise ValueError(f"resend policy needs 0 < first_s <= max_s, positive rates: {self}")


@dataclass
class _Entry:
    vehicle: str
    due: float
    interval: float
    deadline: float | None  # the TTL's end (it only matters before the first ack)
    news_at: float  # the last send or ack
    acked: bool = False
    sends: int = 1


@dataclass(frozen=True)
class Due:
    """What :meth:`Resends.due` found: (key, times sent) to send again now, and (key,
    times sent) whose TTL ended unanswered."""

    resend: list[tuple[Hashable, int]] = field(default_factory=list)
    expired: list[tuple[Hashable, int]] = field(default_factory=list)


class Resends(Generic[K]):
    """The re-send schedule of every command a client has in flight."""

    def __init__(self, policy: ResendPolicy | None = None) -> None:
        self.policy = policy or ResendPolicy()
        self._entries: dict[K, _Entry] = {}  # in the order sent: oldest first
        self._tokens = float(self.policy.burst)
        self._tokens_at: float | None = None
        self.resent = 0  # re-sends made, in all
        self.abandoned = 0  # commands given up after horizon_s without news

    def __len__(self) -> int:
        return len(self._entries)

    def sent(self, key: K, vehicle: str, now: float, ttl_s: float | None = None) -> None:
        """``key`` was sent to ``vehicle`` for the first time."""
        first = self.policy.first_s
        deadline = None if ttl_s is None else now + ttl_s
        due = now + first if deadline is None else min(now + first, deadline)
        self._entries[key] = _Entry(vehicle, due, first, deadline, now)

    def acked(self, key: K, terminal: bool, now: float) -> None:
        """An ack of ``key`` arrived: terminal ends its re-sends, any other slows them."""
        entry = self._entries.get(key)
        if entry is None:
            return
        if terminal:
            del self._entries[key]
            return
        entry.news_at = now
        if not entry.acked:
            entry.acked = True
            entry.interval = self.policy.confirmed_s
            entry.due = now + entry.interval

    def forget(self, key: K) -> None:
        self._entries.pop(key, None)

    def peer_back(self, vehicle: str, now: float) -> None:
        """``vehicle``'s liveliness came back: its unanswered commands (and the fleet
        commands, tracked under vehicle ``'*'``) are due now."""
        for entry in self._entries.values():
            if entry.vehicle in (vehicle, "*"):  # "*": a fleet command
                entry.due = now
                if not entry.acked:
                    entry.interval = self.policy.first_s

    def next_due(self, key: K) -> float:
        """When ``key`` is next due (a re-send or its expiry); ``inf`` when not tracked."""
        entry = self._entries.get(key)
        if entry is None:
            return float("inf")
        return entry.due if entry.deadline is None else min(entry.due, entry.deadline)

    def sends(self, key: K) -> int:
        """How many times ``key`` was sent (0: not tracked any more)."""
        entry = self._entries.get(key)
        return entry.sends if entry is not None else 0

    def due(self, now: float) -> Due:
        """The keys to send again now (each rescheduled), and those that expired."""
        out = Due()
        self._refill(now)
        p = self.policy
        for key, entry in list(self._entries.items()):
            if entry.deadline is not None and not entry.acked and now >= entry.deadline:
                del self._entries[key]
                out.expired.append((key, entry.sends))
            elif now - entry.news_at >= p.horizon_s:
                del self._entries[key]
                self.abandoned += 1
            elif now >= entry.due and self._tokens >= 1.0:
                self._tokens -= 1.0
                entry.sends += 1
                out.resend.append((key, entry.sends))
                self.resent += 1
                if not entry.acked:
                    entry.interval = min(entry.interval * 2.0, p.max_s)
                entry.due = now + entry.interval
                if entry.deadline is not None and not entry.acked:
                    entry.due = min(entry.due, entry.deadline)
        return out

    def next_deadline(self) -> float | None:
        """When :meth:`due` has something to do next (None: nothing tracked)."""
        if not self._entries:
            return None
        horizon = self.policy.horizon_s
        ends = [e.news_at + horizon for e in self._entries.values()]
        ends += [
            e.deadline for e in self._entries.values() if e.deadline is not None and not e.acked
        ]
        resend = min(e.due for e in self._entries.values())
        if self._tokens < 1.0 and self._tokens_at is not None:  # waiting for the budget
            resend = max(resend, self._tokens_at + (1.0 - self._tokens) / self.policy.per_s)
        return min(resend, *ends)

    def _refill(self, now: float) -> None:
        if self._tokens_at is not None:
            gained = max(0.0, now - self._tokens_at) * self.policy.per_s
            self._tokens = min(float(self.policy.burst), self._tokens + gained)
        self._tokens_at = now
