"""The demo's outputs: summary.json (per-vehicle metrics), flight.png and ndvi.png."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import msgspec

from agents.demo import metrics as dm
from agents.ndvi.report import draw_map
from fabric.messages import NdviReading
from vehicles.sim.fieldmodel import FieldGeometry, load_field_spec
from vehicles.sim.render import Renderer, View

TARGETS = {
    "cross_track_rms_m": 0.10,
    "row_coverage_min": 0.90,
    "ndvi_mae": 0.0055,
    "home_error_m": 1.0,
}


def ndvi_errors(
    readings: list[NdviReading], path: list[dm.Sample], renderer: Renderer
) -> list[float]:
    """|reading − truth| per airborne reading; the truth is the map seen from the reading's
    geotag (the heading from the path at the same autopilot time)."""
    out = []
    tilt = renderer.camera.tilt_deg
    for r in readings:
        if r.mean is None or r.alt_rel_m < 0.5:
            continue
        near = dm.sample_at(path, r.time_boot_s)
        heading = near.heading_deg if near is not None else 0.0
        view = View(
            north_m=r.north_m, east_m=r.east_m, down_m=-r.alt_rel_m, yaw_deg=heading, tilt_deg=tilt
        )
        out.append(abs(r.mean - renderer.truth(view).mean))
    return out


def vehicle_summary(run: Any, vid: str, field: Path) -> dict[str, Any]:
    spec = load_field_spec(field)
    geom = FieldGeometry(spec)
    path = run.paths.get(vid, [])
    state = run.state.get(vid)
    coverage = dm.row_coverage(path, geom)
    errors = ndvi_errors(run.readings.get(vid, []), path, Renderer(spec))
    rms = dm.cross_track_rms(path, geom)
    home = dm.home_error(path)
    proc = next(p for p in run.procs if p.name == f"croprow-{vid}")
    landed = bool(path) and path[-1].alt_m < 0.2
    followed = state.counters.get("rows_followed", 0) if state else 0
    completed = (
        proc.popen.returncode == 0
        and state is not None
        and state.state == "done"
        and landed
        and followed >= geom.row_count
    )
    return {
        "id": vid,
        "completed": completed,
        "rows": geom.row_count,
        "rows_followed": followed,
        "cross_track_rms_m": _round(rms),
        "row_coverage": [round(c, 3) for c in coverage],
        "row_coverage_min": round(min(coverage, default=0.0), 3),
        "ndvi_mae": _round(sum(errors) / len(errors) if errors else None, 5),
        "ndvi_readings": len(run.readings.get(vid, [])),
        "home_error_m": _round(home),
        "commands_sent": len(run.sent.get(vid, ())),
        "acks": dict(run.acks.get(vid, {})),
        "mission_state": state.state if state else "",
        "mission_detail": state.detail if state else "",
        "counters": state.counters if state else {},
    }


def _round(value: float | None, digits: int = 4) -> float | None:
    return None if value is None or math.isnan(value) else round(value, digits)


def meets_targets(v: dict[str, Any]) -> dict[str, bool]:
    return {
        "cross_track_rms_m": v["cross_track_rms_m"] is not None
        and v["cross_track_rms_m"] <= TARGETS["cross_track_rms_m"],
        "row_coverage_min": v["row_coverage_min"] >= TARGETS["row_coverage_min"],
        "ndvi_mae": v["ndvi_mae"] is not None and v["ndvi_mae"] <= TARGETS["ndvi_mae"],
        "home_error_m": v["home_error_m"] is not None
        and v["home_error_m"] <= TARGETS["home_error_m"],
    }


def write_outputs(run: Any) -> dict[str, Any]:
    import cv2  # noqa: PLC0415

    vehicles = [vehicle_summary(run, vid, f) for vid, f in zip(run.ids, run.fields, strict=True)]
    for v in vehicles:
        v["targets_met"] = meets_targets(v)
    summary = {
        "vehicles": vehicles,
        "wall_s": round(run.wall_s, 1),
        "speedup": run.args.speedup,
        "speed_m_s": run.args.speed,
        "targets": TARGETS,
    }
    (run.out / "summary.json").write_text(json.dumps(summary, indent=2))
    raw = {vid: [dataclasses.astuple(s) for s in run.paths.get(vid, [])] for vid in run.ids}
    (run.out / "paths.json").write_text(json.dumps(raw))  # to recompute the metrics
    spacing = run.spacing_m
    geoms, paths, readings = [], [], []
    for k, (vid, f) in enumerate(zip(run.ids, run.fields, strict=True)):
        shift = k * spacing
        spec = load_field_spec(f)
        rows = msgspec.structs.replace(spec.rows, start_east_m=spec.rows.start_east_m + shift)
        geoms.append(FieldGeometry(msgspec.structs.replace(spec, rows=rows)))
        paths.append(
            [dataclasses.replace(s, east_m=s.east_m + shift) for s in run.paths.get(vid, [])]
        )
        readings += [
            msgspec.structs.replace(r, east_m=r.east_m + shift)
            for r in run.readings.get(vid, [])
            if r.alt_rel_m > 0.5
        ]
    cv2.imwrite(str(run.out / "flight.png"), dm.draw_flight(geoms, paths))
    cv2.imwrite(str(run.out / "ndvi.png"), draw_map(readings))
    return summary
