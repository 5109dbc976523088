"""`uav ndvi report DB`: the field map of an NDVI agent's readings (PNG, GeoJSON, CSV)."""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from fabric.messages import NdviReading

U8 = npt.NDArray[np.uint8]
MARGIN_PX = 40


def index_colour(value: float, lo: float = 0.0, hi: float = 1.0) -> tuple[int, int, int]:
    """Red (low) through yellow to green (high), as BGR."""
    t = 0.0 if hi <= lo else min(1.0, max(0.0, (value - lo) / (hi - lo)))
    r = 255 if t < 0.5 else round(255 * (1 - t) * 2)
    g = round(255 * t * 2) if t < 0.5 else 255
    return (0, g, r)


def draw_map(readings: list[NdviReading], size_px: int = 800) -> U8:
    """(size, size, 3) uint8 BGR: readings at (east, north), coloured by the crop's index
    (the vegetation pixels' mean; the frame mean for readings without vegetation)."""
    import cv2  # noqa: PLC0415

    img = np.full((size_px, size_px, 3), 255, np.uint8)
    pts = [
        (r.east_m, r.north_m, r.vegetation_mean) for r in readings if r.vegetation_mean is not None
    ]
    what = "crop index"
    if not pts:
        pts = [(r.east_m, r.north_m, r.mean) for r in readings if r.mean is not None]
        what = "frame index"
    if not pts:
        cv2.putText(
            img,
            "no readings",
            (MARGIN_PX, size_px // 2),
            cv2.FONT_HERSHEY_SIMPLEX,
            1.0,
            (0, 0, 0),
            2,
        )
        return img
    arr = np.array(pts, dtype=np.float64)
    lo_v, hi_v = float(arr[:, 2].min()), float(arr[:, 2].max())
    e0, n0 = arr[:, 0].min(), arr[:, 1].min()
    span = max(float(np.ptp(arr[:, 0])), float(np.ptp(arr[:, 1])), 1.0)
    scale = (size_px - 2 * MARGIN_PX) / span
    for east, north, value in arr:
        x = round(MARGIN_PX + (east - e0) * scale)
        y = round(size_px - MARGIN_PX - (north - n0) * scale)
        cv2.circle(img, (x, y), 4, index_colour(value, lo_v, hi_v), -1)
    label = f"{what} {lo_v:.3f} (red) .. {hi_v:.3f} (green); {len(pts)} readings; {span:.1f} m"
    cv2.putText(img, label, (10, 25), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1)
    return img


def geojson(readings: list[NdviReading]) -> dict[str, Any]:
    return {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "geometry": {"type": "Point", "coordinates": [r.lon_deg, r.lat_deg, r.alt_rel_m]},
                "properties": {
                    "index": r.index,
                    "mean": r.mean,
                    "seq": r.seq,
                    "time_boot_s": r.time_boot_s,
                    "spray_rate": r.spray_rate,
                    "vegetation_fraction": r.vegetation_fraction,
                },
            }
            for r in readings
        ],
    }


def add_parser(sub: Any) -> None:
    parser: argparse.ArgumentParser = sub.add_parser("report", help="map an NDVI database")
    parser.add_argument("db", help="the NDVI agent's SQLite database")
    parser.add_argument("--png", help="write the field map here")
    parser.add_argument("--geojson", help="write the readings as GeoJSON points here")
    parser.add_argument("--csv", action="store_true", help="print the readings as CSV")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import cv2  # noqa: PLC0415

    from agents.ndvi.readings import ReadingStore  # noqa: PLC0415
    from fabric.errors import FabricError  # noqa: PLC0415

    if not Path(args.db).is_file():
        raise FabricError(f"no such database: {args.db}")
    store = ReadingStore(args.db)
    readings = store.all()
    store.close()
    if args.png:
        cv2.imwrite(args.png, draw_map(readings))
    if args.geojson:
        Path(args.geojson).write_text(json.dumps(geojson(readings)))
    if args.csv:
        fields = list(NdviReading.__struct_fields__)
        writer = csv.writer(sys.stdout)
        writer.writerow(fields)
        for r in readings:
            writer.writerow([getattr(r, f) for f in fields])
    means = [r.mean for r in readings if r.mean is not None]
    summary = f"{len(readings)} readings"
    if means:
        summary += f", index mean {np.mean(means):.4f} (min {min(means):.4f}, max {max(means):.4f})"
    print(summary, file=sys.stderr if args.csv else sys.stdout)
    return 0
