"""The readings store (durability under kill -9), the prescription, the report."""

from __future__ import annotations

import json
import signal
import sys
from pathlib import Path

import pytest
from support import Proc, run_uav

from agents.ndvi.prescription import Curve, Prescription
from agents.ndvi.readings import ReadingStore
from fabric.messages import NdviReading


def test_kill_9_loses_no_recorded_reading(tmp_path: Path) -> None:
    db = tmp_path / "ndvi.db"
    writer = Proc([sys.executable, "tests/agents/readings_writer.py", str(db)])
    try:
        writer.wait_for(r"^200$", 30)
        writer.signal(signal.SIGKILL)
        writer.popen.wait()
    finally:
        writer.stop()
    recorded = {int(x) for x in writer.lines if x.isdigit()}
    store = ReadingStore(db)
    stored = {r.seq for r in store.all()}
    store.close()
    assert len(recorded) >= 200
    assert recorded <= stored  # every reading that counted as recorded survived


def test_round_trip_keeps_types(tmp_path: Path) -> None:
    store = ReadingStore(tmp_path / "x.db")
    r = NdviReading(vehicle="2", seq=7, capture_s=1.5, time_boot_s=3.0, index="ndvi", mean=None,
                    valid_px=10, excluded_px=2, vegetation_fraction=0.4, lat_deg=-30.0,
                    lon_deg=-51.0, north_m=1.0, east_m=2.0, spray_rate=0.5)  # fmt: skip
    store.add(r)
    assert store.all() == [r]
    store.close()


def test_the_last_seq_of_a_vehicle_lets_a_restarted_agent_number_on(tmp_path: Path) -> None:
    store = ReadingStore(tmp_path / "x.db")
    assert store.last_seq("1") == 0
    for vehicle, seq in (("1", 1), ("1", 2), ("2", 9)):
        store.add(NdviReading(vehicle=vehicle, seq=seq, capture_s=0.0, time_boot_s=0.0,
                              index="gndvi", mean=0.1, valid_px=1, excluded_px=0,
                              vegetation_fraction=0.0))  # fmt: skip
    store.close()
    reopened = ReadingStore(tmp_path / "x.db")
    assert (reopened.last_seq("1"), reopened.last_seq("2")) == (2, 9)
    reopened.close()


@pytest.mark.parametrize(("index", "rate"), [(0.0, 1.0), (0.2, 1.0), (0.3, 0.8), (0.7, 0.0),
                                             (0.9, 0.0)])  # fmt: skip
def test_default_curve(index: float, rate: float) -> None:
    assert Curve().rate(index) == pytest.approx(rate)


def test_curve_parse_and_validation() -> None:
    assert Curve.parse("0.1:1,0.9:0").rate(0.5) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="increasing"):
        Curve(((0.5, 1.0), (0.1, 0.0)))
    with pytest.raises(ValueError, match="INDEX:RATE"):
        Curve.parse("nonsense")


def test_prescription_commands_only_on_zone_changes() -> None:
    p = Prescription(Curve(((0.3, 1.0), (0.7, 0.0))), window=3, min_change=0.1)
    sent = [p.update(v) for v in [0.30, 0.31, 0.29, 0.30, None, 0.70, 0.71, 0.69, 0.70]]
    assert sent[0] == pytest.approx(1.0)
    assert sent[1:5] == [None, None, None, None]  # same zone, noise, missing frame
    assert [s for s in sent[5:] if s is not None] == [0.0]  # one change into the new zone
    assert p.commanded == 0.0


def test_report_outputs(tmp_path: Path) -> None:
    db = tmp_path / "r.db"
    store = ReadingStore(db)
    for i in range(5):
        store.add(NdviReading(vehicle="1", seq=i, mean=0.2 * i, lat_deg=1.0, lon_deg=2.0,
                              north_m=float(i)))  # fmt: skip
    store.close()
    png, gj = tmp_path / "m.png", tmp_path / "m.geojson"
    out = run_uav("ndvi", "report", str(db), "--png", str(png), "--geojson", str(gj), "--csv")
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines()[0].startswith("vehicle,seq")
    assert len(out.stdout.splitlines()) == 6
    assert len(json.loads(gj.read_text())["features"]) == 5
    assert png.read_bytes()[:4] == b"\x89PNG"
    missing = run_uav("ndvi", "report", str(tmp_path / "none.db"))
    assert missing.returncode == 2
    assert "no such database" in missing.stderr
