"""When to dial the autopilot again, and what to tell the operator about it.

Theory of operation. The shell reports every attempt and its outcome (``opened``,
``refused`` when the link cannot be opened, ``heard`` when bytes arrive, ``closed``
when the link goes away) with ``now``; this class answers with the time of the next
attempt (``retry_at``) and, when there is something new to say, one log line.

- Failures in a row back off: 0.5 s, doubling up to ``MAX_BACKOFF_S``. A link that was
  opened and then heard from is a healthy one: its loss starts over at the first delay.
- What it sees, said once: a connection the autopilot closes within ``AT_ONCE_S`` without
  a byte (an ArduPilot SITL or ``uav sim`` port that already has its one client) is said
  so, and so is a link that cannot be opened, or one that was up and dropped.
- While the same thing keeps happening, it says nothing more until ``REMIND_S`` passed,
  and then one line with the count of attempts; the link coming back is always said.
"""

from __future__ import annotations

from dataclasses import dataclass

FIRST_BACKOFF_S = 0.5
MAX_BACKOFF_S = 5.0
AT_ONCE_S = 1.0  # closed this soon after opening, never heard from: the port refused us
REMIND_S = 60.0


@dataclass
class Reconnect:
    """The reconnect policy of one autopilot link (``endpoint`` names it in the lines)."""

    endpoint: str
    retry_at: float = 0.0  # monotonic time of the next attempt (0: now)
    failures: int = 0  # in a row, since the link was last heard from
    _opened_at: float | None = None
    _heard: bool = False
    _said: str = ""  # the last situation logged
    _said_at: float = 0.0
    _since_said: int = 0  # failures since then

    def refused(self, error: str, now: float) -> str | None:
        """The link could not be opened (``error``: why)."""
        return self._failed(f"cannot open the autopilot link {self.endpoint}: {error}", now)

    def opened(self, now: float) -> None:
        self._opened_at, self._heard = now, False

    def heard(self, now: float) -> str | None:
        """Bytes arrived on the link: it works (a line when it came back after trouble)."""
        if self._heard:
            return None
        self._heard = True
        had_trouble = self.failures > 0
        self.failures, self.retry_at = 0, 0.0
        said, self._said, self._since_said = self._said, "", 0
        if had_trouble and said:
            return f"autopilot link {self.endpoint} is up again"
        return None

    def closed(self, reason: str, now: float) -> str | None:
        """The link went away (``reason``: what the transport said)."""
        opened, heard = self._opened_at, self._heard
        self._opened_at, self._heard = None, False
        if not heard and opened is not None and now - opened <= AT_ONCE_S:
            return self._failed(
                f"the autopilot at {self.endpoint} closed the connection at once: is another "
                "client on this port? SITL ports take one client",
                now,
            )
        if not heard:
            return self._failed(
                f"the autopilot link {self.endpoint} closed before anything was heard: {reason}",
                now,
            )
        return self._failed(f"autopilot link {self.endpoint} dropped: {reason}", now)

    def _failed(self, situation: str, now: float) -> str | None:
        delay = min(FIRST_BACKOFF_S * 2**self.failures, MAX_BACKOFF_S)
        self.failures += 1
        self.retry_at = now + delay
        self._since_said += 1
        if situation != self._said:
            self._said, self._said_at, self._since_said = situation, now, 0
            return f"{situation}; retrying in {delay:g} s, backing off to {MAX_BACKOFF_S:g} s"
        if now - self._said_at < REMIND_S:
            return None
        count, self._said_at, self._since_said = self._since_said, now, 0
        return f"still: {situation} ({count} more attempts; retrying every {delay:g} s)"
