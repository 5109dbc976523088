"""`uav router`: run a zenoh router in-process (the ground laptop's one service)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import sys
from typing import Any

import zenoh

from fabric import session, signals
from fabric.router import Router


def add_parser(sub: Any) -> None:
    parser: argparse.ArgumentParser = sub.add_parser(
        "router", help="run a zenoh router (logs sessions that come and go)"
    )
    session.add_arguments(parser, router=True)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if os.environ.get("RUST_LOG"):  # zenoh's own logs, e.g. RUST_LOG=zenoh=debug
        zenoh.init_log_from_env_or("warn")
    logging.getLogger("fabric.router").setLevel(min(logging.INFO, logging.getLogger().level))
    profile = session.profile_from_args(args, router=True)
    if not profile.listen and not profile.config_file:
        profile = dataclasses.replace(profile, listen=profile.default_listen())
    endpoints = json.loads(session.make_config(profile).get_json("listen/endpoints"))
    if isinstance(endpoints, dict):  # {router: [...], peer: [...]} in a config file
        endpoints = endpoints.get("router", [])
    stop = signals.stop_on_signals()
    with Router(profile) as router:
        where = " ".join(endpoints) or "zenoh's default endpoints"
        secure = f" ({profile.credentials.describe()})" if not profile.credentials.empty else ""
        print(f"router {router.zid} listening on {where}{secure}", flush=True)
        signals.wait(stop)
    print("router stopped", file=sys.stderr, flush=True)
    return 0
