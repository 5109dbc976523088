"""A tiny vehicle stand-in for fabric tests: acks every command, publishes telemetry.

Run as a process: ``python tests/responder.py --connect EP --id 1 --id 2``. Each command
gets ``executing`` then ``done`` (``reject=1`` in its args makes it ``rejected``), with
the decoded name and args in ``result``; a malformed one gets ``rejected``.
"""

from __future__ import annotations

import argparse
import signal
import threading

from fabric import messages, session
from fabric.endpoint import VehicleEndpoint
from fabric.errors import DecodeError
from fabric.messages import Ack, Position, VehicleState


def make_responder(zs: object, vehicle: str) -> VehicleEndpoint:
    holder: list[VehicleEndpoint] = []

    def on_command(name: str, payload: bytes, _now: float, _key: str, _sig: bytes | None) -> None:
        ep = holder[0]
        try:
            decoded = messages.decode_command(payload, name)
        except DecodeError as exc:
            who = messages.salvage_identity(payload)
            if who is not None:
                ack = Ack(
                    id=who[1],
                    command=name,
                    status="rejected",
                    vehicle=vehicle,
                    source=who[0],
                    detail=str(exc),
                )
                ep.publish_ack(ack, who[2])
            return
        cmd = decoded.command
        base = {"id": cmd.id, "command": decoded.name, "vehicle": vehicle, "source": cmd.source}
        ep.publish_ack(Ack(**base, status="executing"), decoded.encoding)
        status = "rejected" if cmd.args.get("reject") else "done"
        result = {"name": decoded.name, "args": cmd.args}
        ep.publish_ack(
            Ack(**base, status=status, detail="responder", result=result), decoded.encoding
        )

    ep = VehicleEndpoint(zs, vehicle, on_command, lambda: VehicleState(vehicle=vehicle))  # type: ignore[arg-type]
    holder.append(ep)
    return ep


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--id", action="append", required=True)
    session.add_arguments(parser)
    args = parser.parse_args()
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    with session.open_session(session.profile_from_args(args)) as zs:
        eps = [make_responder(zs, v) for v in args.id]
        print("responder ready", flush=True)
        n = 0
        while not stop.wait(0.1):
            n += 1
            for ep in eps:
                ep.publish_telemetry("position", Position(time_boot_s=n / 10, alt_rel_m=n / 10))
        for ep in eps:
            ep.close()


if __name__ == "__main__":
    main()
