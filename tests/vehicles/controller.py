"""A controlling agent for tests: takes off, then keeps motion control until killed
(``--idle``: one set_position after the takeoff, then nothing more until killed)."""

from __future__ import annotations

import argparse
import threading

from fabric import session
from fabric.client import Client
from fabric.discovery import declare_agent


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--vehicle", required=True)
    parser.add_argument("--name", required=True)
    parser.add_argument("--idle", action="store_true", help="one set_position, then idle")
    session.add_arguments(parser)
    args = parser.parse_args()
    with session.open_session(session.profile_from_args(args)) as zs:
        token = declare_agent(zs, args.name)  # keep it: a dropped token is undeclared
        client = Client(zs, args.name, priority=5)
        assert token is not None
        ack = client.send(args.vehicle, "takeoff", {"alt_m": 5}).wait(90)
        print(f"takeoff {ack.status} {ack.detail}", flush=True)
        print("controlling", flush=True)
        if args.idle:
            ack = client.send(args.vehicle, "set_position", {"north_m": 2, "down_m": -5}).wait(60)
            print(f"set_position {ack.status} {ack.detail}", flush=True)
            threading.Event().wait()  # its lease runs out; it stays online until killed
        while True:
            client.send(args.vehicle, "move_by", {"forward_m": 0.5}).wait(30)


if __name__ == "__main__":
    main()
