"""uav record, uav replay and uav foxglove against real processes on loopback."""

from __future__ import annotations

import asyncio
import itertools
import json
import sqlite3
import struct
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import pytest
import websockets
from support import UAV, Proc, run_uav
from traffic import Traffic, assert_holds, by_key, raw_of, read_recording

from fabric import discovery, keys, messages
from fabric.channels import Sample, Translator
from fabric.client import Client
from fabric.messages import CameraFrame, Command, Position
from fabric.recording import McapSink, read_samples, recorded_keys
from fabric.session import Profile, open_session

pytestmark = pytest.mark.integration
NIR = "zenoh:uav/1/camera/nir?depth=256"  # an agent that drops no frame


def profile(router: str) -> Profile:
    return Profile(mode="client", connect=(router,), multicast=False)


def uav(router: str, *argv: str) -> Proc:
    return Proc([*UAV, *argv, "--connect", router, "--no-multicast"])


class Field:
    """A uav sim (its NoIR camera on) and a vehicle agent, started on demand."""

    def __init__(self, router: str) -> None:
        self.router = router
        self.procs: list[Proc] = []

    def start(self) -> None:
        sim = uav(self.router, "sim", "--base-port", "0", "--speedup", "5", "--camera-hz", "5",
                  "--cameras", "nir")  # fmt: skip
        self.procs.append(sim)
        port = sim.wait_for(r"^vehicle 1 sysid 1 (tcp:\S+)").group(1)
        sim.wait_for("^ready")
        vehicle = uav(self.router, "vehicle", "--id", "1", "--autopilot", port)
        self.procs.append(vehicle)
        vehicle.wait_for("ready")

    def add(self, proc: Proc) -> Proc:
        self.procs.append(proc)
        return proc

    def stop(self) -> None:
        for p in reversed(self.procs):
            p.stop()
        self.procs.clear()


@pytest.fixture
def field(router: str) -> Iterator[Field]:
    f = Field(router)
    try:
        yield f
    finally:
        f.stop()


def test_record_holds_what_a_small_fleet_published(field: Field, tmp_path: Path) -> None:
    out = tmp_path / "flight.mcap"
    with open_session(profile(field.router)) as zs:
        traffic = Traffic(zs, cameras=True)
        recorder = field.add(uav(field.router, "record", "--out", str(out), "--cameras"))
        recorder.wait_for("^recording to")
        field.start()
        traffic.wait_for("uav/1/telemetry/position", 10)
        traffic.wait_for("uav/1/camera/nir", 10)
        client = Client(zs, "tester")
        assert client.send("1", "get_position").wait(20).status == "done"
        zs.put(keys.data("1", "tester", "note"), messages.encode({"n": 1}))
        field.stop()  # the vehicle agent, the sim, then the recorder (first in, last out)
        traffic.close()
    assert recorder.popen.returncode == 0
    published = traffic.counts()
    assert {"uav/1/telemetry/position", "uav/1/camera/nir", "uav/1/cmd/get_position",
            "uav/1/ack/tester", "uav/1/data/tester/note"} <= published.keys()  # fmt: skip
    rec = read_recording(out)
    assert_holds(rec, published)
    assert recorder.wait_for(r"^recorded (\d+) samples").group(1) == str(len(rec.raw))
    assert rec.schema_of["/uav/1/camera/nir/image"][0] == "foxglove.RawImage"
    assert rec.schema_of["/uav/1/pose"][0] == "foxglove.PoseInFrame"
    presence = [json.loads(m) for m in rec.messages["/fabric/presence"]]
    assert {"kind": "vehicle", "name": "1", "online": True} in presence
    recorded, seen = raw_of(rec), by_key(traffic.samples)
    frames = "uav/1/camera/nir"
    assert {k: v for k, v in recorded.items() if k != frames} == {
        k: v for k, v in seen.items() if k != frames
    }  # byte for byte, in order
    both = set(recorded[frames]) & set(seen[frames])  # frames: see assert_holds
    assert len(both) >= len(seen[frames]) - max(2, len(seen[frames]) // 20)


def test_record_refuses_to_overwrite_and_replay_a_file_that_is_not_one(tmp_path: Path) -> None:
    out = tmp_path / "flight.mcap"
    out.write_bytes(b"not mcap")
    result = run_uav("record", "--out", str(out), "--no-multicast")
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        f"uav: error: {out} exists: choose another --out, or --force to overwrite it"
    ]
    result = run_uav("replay", str(out), "--no-multicast")
    assert result.returncode == 2
    assert "is not a readable uav-fabric recording" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def write_recording(path: Path) -> list[Sample]:
    """A recording made here: telemetry, a command, an ack and a product of vehicle 1."""
    t0 = 1_797_000_000_000_000_000
    cmd = Command(id="c1", source="tester", args={"alt_m": 3})
    items = [("uav/1/telemetry/position", messages.encode(Position(north_m=n)), None)
             for n in range(5)]  # fmt: skip
    items[2:2] = [("uav/1/cmd/takeoff", messages.encode(cmd), None),
                  ("uav/*/cmd/rtl", b'{"command": "RTL"}', None),
                  ("uav/1/ack/tester", b"\x83not an ack", b"sig"),
                  ("uav/1/data/ndvi/reading", b"\x80", None)]  # fmt: skip
    samples = [Sample(k, p, a, t0 + i * 20_000_000) for i, (k, p, a) in enumerate(items)]
    sink, translator = McapSink(path), Translator()
    for s in samples:
        for m in translator.translate(s):
            sink.write(m)
    sink.finish({"samples": str(len(samples))})
    return samples


def test_a_recording_cut_short_reads_up_to_its_last_flush(tmp_path: Path) -> None:
    path = tmp_path / "cut.mcap"
    sink, translator = McapSink(path), Translator()
    kept = [Sample(f"uav/1/data/x/n{i}", messages.encode({"i": i}), None, 10**18 + i)
            for i in range(30)]  # fmt: skip
    for i, s in enumerate(kept + kept[:5]):
        for m in translator.translate(s):
            sink.write(m)
        if i == len(kept) - 1:
            sink.flush()  # what uav record does every few seconds
    sink._file.close()  # killed: never finished, its last chunk never written
    assert recorded_keys(path) == Counter(s.key for s in kept)
    assert [(r.key, r.payload) for r in read_samples(path)] == [(s.key, s.payload) for s in kept]


def test_replay_puts_back_the_recorded_bytes_but_no_command(router: str, tmp_path: Path) -> None:
    path = tmp_path / "flight.mcap"
    samples = write_recording(path)
    with open_session(profile(router)) as zs:
        plans = [((), ("telemetry", "data")),
                 (("--acks", "--commands"), ("telemetry", "data", "ack", "cmd"))]  # fmt: skip
        for extra, kinds in plans:
            traffic = Traffic(zs)
            result = run_uav("replay", str(path), "--speed", "4", *extra, "--connect", router,
                             "--no-multicast")  # fmt: skip
            assert result.returncode == 0, result.stderr
            traffic.close()
            want = [(s.key, s.payload, s.attachment) for s in samples
                    if s.key.split("/")[2] in kinds]  # fmt: skip
            assert by_key(traffic.samples) == by_key(want)  # byte for byte, in order
        assert (
            "left out 1 acks (--acks), 2 commands (--commands)"
            in run_uav(
                "replay", str(path), "--speed", "4", "--connect", router, "--no-multicast"
            ).stdout
        )


def test_replay_refuses_while_a_replayed_vehicle_is_online(router: str, tmp_path: Path) -> None:
    path = tmp_path / "flight.mcap"
    write_recording(path)
    with open_session(profile(router)) as zs:
        token = discovery.declare_vehicle(zs, "1")
        result = run_uav("replay", str(path), "--connect", router, "--no-multicast")
        assert result.returncode == 2
        assert "vehicle 1 is online in this fleet" in result.stderr
        result = run_uav("replay", str(path), "--fleet", "replay", "--connect", router,
                         "--no-multicast")  # fmt: skip
        assert result.returncode == 0, result.stderr  # into another fleet: fine
        token.undeclare()


async def foxglove_client(port: int) -> tuple[list[dict[str, object]], dict[str, object]]:
    """Connect, take the advertised channels, subscribe to /uav/1/location and read one."""
    url = f"ws://127.0.0.1:{port}"
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"]) as ws:
        info = json.loads(await asyncio.wait_for(ws.recv(), 10))
        assert info["op"] == "serverInfo"
        channels: list[dict[str, object]] = []
        while not any(c["topic"] == "/uav/1/location" for c in channels):
            msg = json.loads(await asyncio.wait_for(ws.recv(), 10))
            if msg["op"] == "advertise":
                channels += msg["channels"]
        location = next(c for c in channels if c["topic"] == "/uav/1/location")
        subscribe = {"op": "subscribe", "subscriptions": [{"id": 7, "channelId": location["id"]}]}
        await ws.send(json.dumps(subscribe))
        while True:
            data = await asyncio.wait_for(ws.recv(), 10)
            if isinstance(data, bytes) and data[0] == 1:
                sub, _log_ns = struct.unpack_from("<IQ", data, 1)
                assert sub == 7
                return channels, json.loads(data[13:])


def test_foxglove_serves_the_live_fabric(field: Field) -> None:
    field.start()
    live = field.add(uav(field.router, "foxglove", "--port", "0"))
    port = int(live.wait_for(r"serving ws://127\.0\.0\.1:(\d+)").group(1))
    channels, fix = asyncio.run(foxglove_client(port))
    by_topic = {c["topic"]: c for c in channels}
    for topic in ("/uav/1/telemetry/position", "/zenoh/uav/1/telemetry/position"):
        assert topic in by_topic
    for c in channels:
        assert c["encoding"] == "json"
        assert c["schemaEncoding"] == "jsonschema"
        assert json.loads(str(c["schema"]))["type"] == "object"
    assert by_topic["/uav/1/location"]["schemaName"] == "foxglove.LocationFix"
    assert -90 <= float(fix["latitude"]) <= 90
    assert fix["frame_id"] == "uav/1"
    assert live.stop() == 0


@pytest.mark.slow  # ~10-17 s: two NDVI agents, a flight and its replay
def test_replay_feeds_an_ndvi_agent_the_same_readings(field: Field, tmp_path: Path) -> None:
    """An NDVI agent stores readings over a short flight; another, fed only the replay of
    the recording, stores the same readings for the same frames."""
    out, live_db, replay_db = tmp_path / "f.mcap", tmp_path / "live.db", tmp_path / "replay.db"
    recorder = field.add(uav(field.router, "record", "--out", str(out), "--cameras", "nir"))
    recorder.wait_for("^recording to")
    field.start()
    agent = field.add(uav(field.router, "agent", "ndvi", "--vehicle", "1", "--db", str(live_db),
                          "--no-spray", "--source", NIR))  # fmt: skip
    agent.wait_for("ready")
    with open_session(profile(field.router)) as zs:
        products = Traffic(zs)
        client = Client(zs, "tester")
        for name, args in (("arm", {}), ("takeoff", {"alt_m": 4.0})):
            ack = client.send("1", name, args).wait(30)
            assert ack.status == "done", ack
        products.wait_for("uav/1/data/ndvi/reading", 20)
        products.close()
    field.stop()  # the agent, the vehicle, the sim, then the recorder
    assert recorder.popen.returncode == 0
    assert count_readings(live_db) >= 20
    replayer_agent = field.add(uav(field.router, "agent", "ndvi", "--vehicle", "1", "--db",
                                   str(replay_db), "--no-spray", "--source", NIR))  # fmt: skip
    replayer_agent.wait_for("ready")
    with open_session(profile(field.router)) as zs:
        traffic = Traffic(zs, cameras=True)
        result = run_uav("replay", str(out), "--speed", "2", "--connect", field.router,
                         "--no-multicast", timeout_s=120)  # fmt: skip
        traffic.close()
    assert result.returncode == 0, result.stderr
    field.stop()
    assert not [k for k, _, _ in traffic.samples if "/cmd/" in k or "/ack/" in k]
    rec = read_recording(out)
    put = by_key([s for s in traffic.samples if "/data/" not in s[0]])  # not the agent's own
    assert put == raw_of(rec, ("cmd", "ack", "data"))  # byte for byte, in order
    live, replayed = readings(live_db), readings(replay_db)
    frames = {messages.decode(p, CameraFrame).time_boot_s
              for p, _ in raw_of(rec)["uav/1/camera/nir"]}  # fmt: skip
    recorded = {f: r for f, r in live.items() if f in frames}  # less a frame dropped (DROP)
    assert len(recorded) >= len(live) - max(2, len(live) // 20)
    assert recorded.keys() <= replayed.keys()  # every recorded frame the live agent read
    # The geotag is interpolated from the positions in when the agent read the frame (the
    # next one may not be in yet, live or replayed): it may differ by one position step.
    track = [json.loads(m) for m in rec.messages["/uav/1/telemetry/position"]]
    step = [max(abs(b[f] - a[f]) for a, b in itertools.pairwise(track)) + 1e-9
            for f in ("lat_deg", "lon_deg", "alt_rel_m")]  # fmt: skip
    for frame, reading in recorded.items():
        again = replayed[frame]
        assert again[:5] == reading[:5]  # the index values of the very same pixels
        if reading[5] == reading[6] == 0.0:
            continue  # read before the live agent had any position: no geotag
        for i, most in enumerate(step):
            assert abs(float(again[5 + i]) - float(reading[5 + i])) <= most  # type: ignore[arg-type]


def count_readings(db: Path) -> int:
    con = sqlite3.connect(db)
    try:
        return int(con.execute("SELECT COUNT(*) FROM readings").fetchone()[0])
    finally:
        con.close()


def readings(db: Path) -> dict[float, tuple[object, ...]]:
    """The readings by their frame's autopilot time: index values, then the geotag."""
    con = sqlite3.connect(db)
    try:
        rows = con.execute('SELECT time_boot_s, mean, valid_px, excluded_px, '
                           'vegetation_fraction, vegetation_mean, lat_deg, lon_deg, alt_rel_m '
                           'FROM readings').fetchall()  # fmt: skip
    finally:
        con.close()
    return {row[0]: tuple(row[1:]) for row in rows}
