"""Acks for the states a client can observe (pure, no IO).

A command's life is ``queued`` → ``executing`` → one terminal status. The core answers a
whole turn at once (one command arriving, one tick, one MAVLink message): what it
publishes for that turn is the effects it collected in order. A state that began and
ended inside one turn never lasted, and no client could have acted on it: a command that
starts in the turn it arrives was never seen waiting, one that completes in the turn it
started was never seen running. So, per command, only the last ack of a turn is
published. The terminal ack is always the last of its command, hence always sent, and
exactly once (the executor makes one); a command left waiting still shows ``queued``, one
left running ``executing``.

Saving: a query such as ``get_position`` goes from three puts to one, a command that runs
until its COMMAND_ACK (``set_servo``) from three to two.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TypeVar

E = TypeVar("E")


def coalesce(effects: Sequence[E], ident: Callable[[E], tuple[str, str] | None]) -> list[E]:
    """``effects`` without the acks that a later ack of the same command supersedes.

    ``ident`` names an effect's command (source, id) if it is an ack, else None. The
    order of everything kept is unchanged.
    """
    last: dict[tuple[str, str], int] = {}
    acks = 0
    for i, eff in enumerate(effects):
        if (who := ident(eff)) is not None:
            last[who] = i
            acks += 1
    if acks == len(last):  # at most one ack per command: nothing to drop
        return list(effects)
    return [eff for i, eff in enumerate(effects) if (who := ident(eff)) is None or last[who] == i]
