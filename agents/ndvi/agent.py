"""`uav agent ndvi`: per-frame vegetation index, geotagged, stored durably, sprayed by.

Each frame: the index mean (``agents.vision.ndvi``) → a reading geotagged with the vehicle's
position at the frame's capture time (interpolated in the autopilot clock when the frame
carries ``time_boot_s``, else the latest position) → committed to SQLite (it counts as
recorded only then) → published on ``uav/<id>/data/ndvi/reading`` → the prescription,
which sends ``spray`` when the rate changes as the vehicle crosses zones.

With ``--index ndvi`` the NIR band is the NoIR frame's red channel and the red band comes
from ``--red-source``: each NIR frame is paired with the red frame of the same capture
(``time_boot_s``, ``agents.camera.pair``); a NIR frame whose pair never came is skipped and
counted (``unpaired``), never matched with another instant's red band.

Bad input never stops it: bad frames are dropped and each change of a camera's condition
goes out on ``uav/<id>/data/ndvi/camera`` (and ``camera-red``); frames it cannot use (bands
of different sizes) and ``spray`` commands the vehicle refuses are logged, counted, and
change the agent's state on ``uav/<id>/data/ndvi/state`` (``recording``,
``unusable-frames``, ``spray-refused``).
"""

from __future__ import annotations

import argparse
import logging
import queue
import time
from typing import TYPE_CHECKING, Any

from fabric import session

if TYPE_CHECKING:
    from fabric.messages import Ack

log = logging.getLogger(__name__)
PAIR_TOLERANCE_S = 0.001  # the simulator's bands carry the same capture time exactly


def add_parser(sub: Any) -> None:
    parser: argparse.ArgumentParser = sub.add_parser(
        "ndvi", help="vegetation index readings and variable-rate spraying"
    )
    parser.add_argument("--vehicle", required=True)
    parser.add_argument("--source", help="NoIR camera (default zenoh:uav/<id>/camera/nir)")
    parser.add_argument(
        "--red-source",
        help="camera giving the red band, for --index ndvi (the sim: zenoh:uav/<id>/camera/red)",
    )
    parser.add_argument(
        "--pair-tolerance",
        type=float,
        default=PAIR_TOLERANCE_S,
        metavar="S",
        help="a red frame pairs with the NIR frame captured within S seconds (autopilot clock)",
    )
    parser.add_argument("--index", choices=("gndvi", "ndvi", "infragram"), default="gndvi")
    parser.add_argument("--db", help="SQLite database (default ndvi-<vehicle>.db)")
    parser.add_argument(
        "--prescription",
        default="",
        help="INDEX:RATE,... curve (default 0.2:1,0.4:0.6,0.6:0.2,0.7:0)",
    )
    parser.add_argument("--no-spray", action="store_true", help="record only")
    parser.add_argument("--name", help="agent name (default ndvi-<vehicle>)")
    parser.add_argument(
        "--until-landed", action="store_true", help="stop when the vehicle lands after having flown"
    )
    session.add_arguments(parser)
    parser.set_defaults(func=run)


class NdviLoop:
    def __init__(self, rt: Any, source: Any, red: Any, store: Any, args: argparse.Namespace):
        from agents.camera.health import CameraHealth  # noqa: PLC0415
        from agents.camera.pair import BandPairs  # noqa: PLC0415
        from agents.ndvi.prescription import Curve, Prescription  # noqa: PLC0415

        self.rt, self.store = rt, store
        self.camera = CameraHealth(source)
        self.red = CameraHealth(red) if red is not None else None
        self.pairs = (
            BandPairs(self.red, args.pair_tolerance)
            if self.red is not None and args.index == "ndvi"
            else None
        )
        self.index = args.index
        curve = Curve.parse(args.prescription) if args.prescription else Curve()
        self.prescription = None if args.no_spray else Prescription(curve)
        self.seq = store.last_seq(rt.vehicle)  # a restart goes on numbering
        self.recorded = 0
        self.counters = {"readings": 0, "unpaired": 0, "unusable": 0, "spray_refused": 0}
        self._state = ""
        self._acks: queue.SimpleQueue[Ack] = queue.SimpleQueue()

    def run(self) -> None:
        self._publish_state("recording", f"index {self.index}")
        while not self.rt.stop.is_set():
            frame = self.camera.read(0.1)
            if self.pairs is not None:
                self.pairs.collect()
            self._reports()
            _, status = self.rt.snapshot()
            if status is not None and not status.landed:
                self.rt.mission_started = True
            if frame is not None:
                self._reading(frame)

    def _reports(self) -> None:
        for topic, health in (("camera", self.camera), ("camera-red", self.red)):
            report = health.poll() if health is not None else None
            if report is not None:
                self.rt.publish_state(report.state, report.detail, report.counters, topic=topic)
        while not self._acks.empty():
            ack = self._acks.get()
            if ack.status in ("done", "superseded"):
                if self._state == "spray-refused":
                    self._publish_state("recording", "the vehicle sprays again")
                continue
            self.counters["spray_refused"] += 1
            log.warning("%s: spray %s: %s", self.rt.name, ack.status, ack.detail)
            self._publish_state("spray-refused", f"spray {ack.status}: {ack.detail}")

    def _publish_state(self, state: str, detail: str) -> None:
        if state != self._state:
            self._state = state
            self.rt.publish_state(state, detail, self.counters)

    def _stats(self, frame: Any) -> Any:
        from agents.vision import ndvi  # noqa: PLC0415

        if self.pairs is None:
            return ndvi.index_stats(frame.image, self.index)
        red = self.pairs.match(frame)  # the red band of this very capture
        if red is None:
            self.counters["unpaired"] += 1
            return None
        return ndvi.ndvi_stats(frame.image[:, :, 2], red.image[:, :, 2])

    def _reading(self, frame: Any) -> None:
        try:
            stats = self._stats(frame)
        except ValueError as exc:  # e.g. NIR and red bands of different sizes
            self.counters["unusable"] += 1
            log.warning("%s: frame %s not usable: %s", self.rt.name, frame.seq, exc)
            self._publish_state("unusable-frames", str(exc))
            return
        if stats is None:
            return
        if self._state == "unusable-frames":
            self._publish_state("recording", "frames usable again")
        self._record(frame, stats)

    def _record(self, frame: Any, stats: Any) -> None:
        from fabric.messages import NdviReading  # noqa: PLC0415

        tb = getattr(frame, "time_boot_s", None)
        pos = self.rt.position_at(tb) if tb is not None else self.rt.snapshot()[0]
        self.seq += 1
        reading = NdviReading(
            vehicle=self.rt.vehicle,
            seq=self.seq,
            capture_s=getattr(frame, "capture_s", 0.0),
            time_boot_s=tb or (pos.time_boot_s if pos else 0.0),
            index=self.index,
            mean=stats.mean if stats.valid_pixels else None,
            valid_px=stats.valid_pixels,
            excluded_px=stats.zero_denominator_pixels,
            vegetation_fraction=stats.vegetation_fraction,
            vegetation_mean=stats.vegetation_mean if stats.vegetation_fraction else None,
        )
        if pos is not None:
            reading.lat_deg, reading.lon_deg = pos.lat_deg, pos.lon_deg
            reading.alt_rel_m, reading.north_m, reading.east_m = (
                pos.alt_rel_m,
                pos.north_m,
                pos.east_m,
            )
        # the crop's health, not the soil between the rows, decides the dose
        rate = self.prescription.update(reading.vegetation_mean) if self.prescription else None
        if rate is not None:
            reading.spray_rate = rate
        self.store.add(reading)  # durable from here on: it counts as recorded
        self.recorded += 1
        self.counters["readings"] = self.recorded
        self.rt.publish("reading", reading)
        if rate is not None and pos is not None and pos.alt_rel_m > 0.5:
            handle = self.rt.client.send(
                self.rt.vehicle, "spray", {"on": rate > 0, "rate": rate}, ttl_s=2.0
            )
            handle.add_done_callback(self._acks.put)  # on a zenoh thread: hand over

    def close(self) -> None:
        self.camera.close()
        if self.red is not None:
            self.red.close()
        self.store.close()


def run(args: argparse.Namespace) -> int:
    from agents.camera.devices import open_source  # noqa: PLC0415
    from agents.ndvi.readings import ReadingStore  # noqa: PLC0415
    from agents.runtime import AgentRuntime  # noqa: PLC0415
    from fabric.errors import FabricError  # noqa: PLC0415

    if args.index == "ndvi" and not args.red_source:
        raise FabricError("--index ndvi needs --red-source (the camera with the red band)")
    spec = args.source or f"zenoh:uav/{args.vehicle}/camera/nir"
    with session.open_session(session.profile_from_args(args)) as zs:
        source = open_source(spec, session=zs)
        red = open_source(args.red_source, session=zs) if args.red_source else None
        rt = AgentRuntime(
            zs,
            "ndvi",
            args.vehicle,
            name=args.name,
            stop_when_landed=args.until_landed,
            args=args,
        )
        loop = NdviLoop(rt, source, red, ReadingStore(args.db or f"ndvi-{args.vehicle}.db"), args)
        print(
            f"{rt.name} ready: vehicle {args.vehicle}, camera {spec}"
            + (f", red band {args.red_source}" if red is not None else "")
            + f", index {args.index}",
            flush=True,
        )
        started = time.monotonic()
        try:
            loop.run()
        finally:
            loop.close()
            rt.close()
        print(
            f"{rt.name} stopped after {time.monotonic() - started:.1f} s: {loop.recorded} "
            f"readings ({loop.counters['unpaired']} frames unpaired, "
            f"{loop.counters['unusable']} unusable, {loop.camera.bad} bad); {rt.stop_reason}",
            flush=True,
        )
    return 0
