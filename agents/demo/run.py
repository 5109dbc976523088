"""One run of the demo: start every process, watch them fly, collect what the metrics need."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path
from typing import IO, Any

from agents.demo import metrics as dm
from fabric import keys, messages
from fabric.messages import Ack, AgentStatus, NdviReading, Position
from fabric.router import Router
from fabric.session import Profile, open_session

UAV = [sys.executable, "-m", "fabric.cli"]
PROGRESS_EVERY_S = 3.0
RECORDING = "flight.mcap"


class Proc:
    def __init__(self, name: str, argv: list[str], log_dir: Path) -> None:
        self.name = name
        self.log_path = log_dir / f"{name}.log"
        self._log: IO[str] = self.log_path.open("w")
        self.popen = subprocess.Popen(
            argv,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1", "OPENBLAS_NUM_THREADS": "1"},
            start_new_session=True,
        )

    def wait_line(self, pattern: str, timeout_s: float) -> str:
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for line in self.log_path.read_text().splitlines():
                if rx.search(line):
                    return line
            if self.popen.poll() is not None:
                break
            time.sleep(0.05)  # polling a log file: nothing to wait on
        raise RuntimeError(f"{self.name} did not print {pattern!r}; see {self.log_path}")

    def stop(self) -> None:
        if self.popen.poll() is None:
            os.killpg(self.popen.pid, signal.SIGINT)
            try:
                self.popen.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(self.popen.pid, signal.SIGKILL)
                self.popen.wait()
        self._log.close()


class DemoRun:
    def __init__(self, args: argparse.Namespace, out: Path, router_ep: str) -> None:
        self.args = args
        self.out = out
        self.logs = out / "logs"
        self.logs.mkdir(exist_ok=True)
        self.ep = router_ep
        self.ids = [str(i + 1) for i in range(args.vehicles)]
        self.procs: list[Proc] = []
        self.router: Router | None = None
        self.paths: dict[str, list[dm.Sample]] = {v: [] for v in self.ids}
        self.state: dict[str, AgentStatus] = {}
        self.readings: dict[str, list[NdviReading]] = {v: [] for v in self.ids}
        self.acks: dict[str, Counter[str]] = {v: Counter() for v in self.ids}
        self.sent: dict[str, set[str]] = {v: set() for v in self.ids}
        self.lock = threading.Lock()
        self.fields = self._fields()
        self.spacing_m = 8.0  # between the vehicles' homes (east): fields side by side
        self.started = time.monotonic()
        self.wall_s = 0.0

    # --- set-up ------------------------------------------------------------------------

    def _fields(self) -> list[Path]:
        import msgspec  # noqa: PLC0415

        from vehicles.sim.fieldmodel import default_field  # noqa: PLC0415

        paths = []
        for vid in self.ids:
            path = self.out / f"field-{vid}.json"
            if self.args.field:
                path.write_text(Path(self.args.field).read_text())
            else:
                spec = msgspec.structs.replace(default_field(), seed=int(vid))
                path.write_bytes(msgspec.json.encode(spec))
            paths.append(path)
        return paths

    def _uav(self, name: str, *argv: str) -> Proc:
        conn = ["--connect", self.ep, "--no-multicast"]
        proc = Proc(name, [*UAV, *argv, *conn], self.logs)
        self.procs.append(proc)
        return proc

    def start(self) -> None:
        if not getattr(self.args, "router", None):
            self.router = Router(Profile(mode="router", listen=(self.ep,), multicast=False))
        # first in, last out: every sample of the run is in the recording
        cams = getattr(self.args, "record_cameras", None)
        frames = ["--cameras", ",".join(cams)] if cams else []
        self._uav("record", "record", "--out", str(self.out / RECORDING), "--force",
                  *frames).wait_line("^recording to", 60)  # fmt: skip
        if getattr(self.args, "autopilot", "sim") == "sitl":
            self._start_sitl()
        else:
            self._start_sim()
        self._start_agents()

    def _start_sitl(self) -> None:
        """Real SITL copters and their vehicle agents (uav sitl), a uav camera each; the
        agents publish position and attitude at camera rate x speedup (wall), so that each
        frame is a fresh sample."""
        a = self.args
        config = self.out / "vehicle.toml"
        config.write_text(f"[rates]\nfast_hz = {min(50.0, a.camera_hz * a.speedup):g}\n")
        sitl = self._uav("sitl", "sitl", "--count", str(a.vehicles), "--binary", a.sitl_binary,
                         "--speedup", str(a.speedup), "--spacing", str(self.spacing_m),
                         "--vehicle-config", str(config), "--workdir", str(self.out / "sitl"),
                         "--wipe")  # fmt: skip
        sitl.wait_line(r"^ready$", 600)
        for vid, field in zip(self.ids, self.fields, strict=True):
            self._uav(f"camera-{vid}", "camera", "--vehicle", vid, "--field", str(field),
                      "--hz", str(a.camera_hz)).wait_line("ready", 60)  # fmt: skip

    def _start_sim(self) -> None:
        a = self.args
        sim_args = [
            "sim",
            "--count",
            str(a.vehicles),
            "--base-port",
            "0",
            "--speedup",
            str(a.speedup),
            "--camera-hz",
            str(a.camera_hz),
            "--ids",
            ",".join(self.ids),
            "--spacing",
            str(self.spacing_m),
        ]
        for f in self.fields:
            sim_args += ["--field", str(f)]
        sim = self._uav("sim", *sim_args)
        sim.wait_line(r"^ready", 60)
        ports = re.findall(r"^vehicle (\d+) sysid \d+ (tcp:\S+)", sim.log_path.read_text(), re.M)
        for vid, ap in ports:
            self._uav(f"vehicle-{vid}", "vehicle", "--id", vid, "--autopilot", ap).wait_line(
                "ready", 60
            )

    def _start_agents(self) -> None:
        a = self.args
        self._monitor()
        for vid in self.ids:
            db = self.out / f"ndvi-{vid}.db"
            db.unlink(missing_ok=True)
            self._uav(
                f"ndvi-{vid}", "agent", "ndvi", "--vehicle", vid, "--db", str(db), "--until-landed"
            ).wait_line("ready", 60)
        for vid, field in zip(self.ids, self.fields, strict=True):
            rows = json.loads(field.read_text()).get("rows", {})
            self._uav(
                f"croprow-{vid}",
                "agent",
                "croprow",
                "--vehicle",
                vid,
                "--speed",
                str(a.speed),
                "--rows",
                str(rows.get("count", 4)),
                "--spacing",
                str(rows.get("spacing_m", 0.75)),
                "--row-heading",
                str(rows.get("heading_deg", 0.0)),
                "--start",
                "now",
            )

    # --- watching ----------------------------------------------------------------------

    def _monitor(self) -> None:
        self.session = open_session(Profile(mode="client", connect=(self.ep,), multicast=False))
        s = self.session
        s.declare_subscriber(keys.telemetry(keys.ALL, "position"), self._on_position)
        s.declare_subscriber(keys.data(keys.ALL, "croprow", "state"), self._on_state)
        s.declare_subscriber(keys.data(keys.ALL, "ndvi", "reading"), self._on_reading)
        s.declare_subscriber(keys.ack(keys.ALL, keys.ALL), self._on_ack)

    def _on_position(self, sample: Any) -> None:
        vid = keys.parse(str(sample.key_expr)).vehicle
        pos = messages.decode(sample.payload.to_bytes(), Position)
        with self.lock:
            state = self.state[vid].state if vid in self.state else ""
            self.paths.setdefault(vid, []).append(
                dm.Sample(
                    pos.time_boot_s, pos.north_m, pos.east_m, pos.alt_rel_m, pos.heading_deg, state
                )
            )

    def _on_state(self, sample: Any) -> None:
        st = messages.decode(sample.payload.to_bytes(), AgentStatus)
        with self.lock:
            self.state[st.vehicle] = st

    def _on_reading(self, sample: Any) -> None:
        r = messages.decode(sample.payload.to_bytes(), NdviReading)
        with self.lock:
            self.readings.setdefault(r.vehicle, []).append(r)

    def _on_ack(self, sample: Any) -> None:
        key = keys.parse(str(sample.key_expr))
        ack = messages.decode(sample.payload.to_bytes(), Ack)
        if ack.terminal:
            with self.lock:
                self.acks.setdefault(key.vehicle, Counter())[ack.status] += 1
                self.sent.setdefault(key.vehicle, set()).add(f"{ack.source}/{ack.id}")

    def run(self) -> bool:
        self.start()
        deadline = time.monotonic() + self.args.timeout
        croprow = [p for p in self.procs if p.name.startswith("croprow-")]
        last = 0.0
        while time.monotonic() < deadline and any(p.popen.poll() is None for p in croprow):
            time.sleep(0.2)  # the agents fly; this loop only reports
            if time.monotonic() - last >= PROGRESS_EVERY_S:
                last = time.monotonic()
                print(self.progress(), flush=True)
        self.wall_s = time.monotonic() - self.started
        for p in (p for p in self.procs if p.name.startswith("ndvi-")):
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.popen.wait(20)
        return all(p.popen.returncode == 0 for p in croprow) and self._all_home()

    def progress(self) -> str:
        parts = []
        with self.lock:
            for vid in self.ids:
                st = self.state.get(vid)
                path = self.paths.get(vid) or []
                here = (
                    f"N {path[-1].north_m:5.1f} E {path[-1].east_m:5.1f} alt {path[-1].alt_m:4.1f}"
                    if path
                    else "-"
                )
                rows = st.counters.get("rows_followed", 0) if st else 0
                parts.append(f"v{vid}: {st.state if st else 'starting':9s} rows {rows} {here}")
        return f"[{time.monotonic() - self.started:6.1f} s] " + " | ".join(parts)

    def _all_home(self) -> bool:
        with self.lock:
            return all((dm.home_error(self.paths[v]) or 99.0) <= 1.0 for v in self.ids)

    def stop(self) -> None:
        for p in reversed(self.procs):
            p.stop()
        if getattr(self, "session", None) is not None:
            self.session.close()
        if self.router is not None:
            self.router.close()

    def write_outputs(self) -> dict[str, Any]:
        from agents.demo.report import write_outputs  # noqa: PLC0415

        return write_outputs(self)
