"""The embedded zenoh router: a session in router mode that logs who comes and goes."""

from __future__ import annotations

import logging
import os
import threading

import zenoh

from fabric.session import Profile, open_session

log = logging.getLogger(__name__)


def _on_transport(event: zenoh.TransportEvent) -> None:
    transport = event.transport
    verb = "opened" if event.kind == zenoh.SampleKind.PUT else "closed"
    log.info("session %s: %s %s", verb, transport.whatami, transport.zid)


# A router forwards on zenoh's RX runtime, whose workers (one per core by default) block
# while they push a non-droppable message (a declaration, a BLOCK put) to a peer that is
# gone without a goodbye (a cut radio link) until its lease is seen to expire: on two
# cores two such pushes stalled all routing for seconds (eclipse-zenoh/zenoh#1876).
# More workers than blocked pushes keep it routing; a user's ZENOH_RUNTIME wins.
RUNTIME = "(rx: (worker_threads: 8))"


class Router:
    """A running router; ``close()`` (or leaving the ``with`` block) stops it."""

    def __init__(self, profile: Profile) -> None:
        if profile.mode != "router":
            raise ValueError("Router needs a profile in router mode")
        os.environ.setdefault("ZENOH_RUNTIME", RUNTIME)  # read when the runtime starts
        self.profile = profile
        self.session = open_session(profile)
        self._listener = self.session.info.declare_transport_events_listener(
            _on_transport, history=True
        )

    @property
    def zid(self) -> str:
        return str(self.session.zid())

    def peers(self) -> list[str]:
        return [str(t.zid) for t in self.session.info.transports()]

    def close(self) -> None:
        self._listener.undeclare()
        self.session.close()

    def __enter__(self) -> Router:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def serve(profile: Profile, stop: threading.Event) -> None:
    """Run a router until ``stop`` is set."""
    with Router(profile) as router:
        log.info("router %s listening on %s", router.zid, ", ".join(profile.listen))
        stop.wait()
