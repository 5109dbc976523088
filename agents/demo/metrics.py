"""How well the demo flew: cross-track error, row coverage, home error, the flight map.

Pure functions of the recorded path (local NED metres, from the vehicle agent's position
telemetry, tagged with the crop-row mission's state) and the field's ground truth
(``vehicles.sim.fieldmodel.FieldGeometry``).

- *cross-track RMS*: the RMS of the distance from the vehicle to the nearest row's true
  centre line over the samples taken while the mission was in ``follow``;
- *row coverage*: the share of a row's centre line (sampled every 0.1 m) that has a
  ``follow`` sample within ``COVER_TOL_M`` of it;
- *home error*: the horizontal distance from home (the NED origin) where it landed.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from vehicles.sim.fieldmodel import FieldGeometry

F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]
COVER_TOL_M = 0.25


@dataclass(frozen=True, slots=True)
class Sample:
    time_boot_s: float
    north_m: float
    east_m: float
    alt_m: float
    heading_deg: float
    state: str  # the crop-row mission's state when the sample arrived


def follow_points(path: Sequence[Sample]) -> F64:
    """(N, 2) float64 north, east of the samples taken while following a row."""
    pts = [(s.north_m, s.east_m) for s in path if s.state == "follow"]
    return np.array(pts, dtype=np.float64).reshape(-1, 2)


def cross_track_rms(path: Sequence[Sample], geom: FieldGeometry) -> float | None:
    pts = follow_points(path)
    if len(pts) == 0:
        return None
    offsets = [geom.cross_track(float(n), float(e)).offset_m for n, e in pts]
    return float(math.sqrt(np.mean(np.square(offsets))))


def _segments(path: Sequence[Sample]) -> tuple[F64, F64]:
    """Start and end points (M, 2) of the path's legs flown while following a row."""
    a, b = [], []
    for p, q in itertools.pairwise(path):
        if p.state == "follow" and q.state == "follow":
            a.append((p.north_m, p.east_m))
            b.append((q.north_m, q.east_m))
    return np.array(a, np.float64).reshape(-1, 2), np.array(b, np.float64).reshape(-1, 2)


def row_coverage(path: Sequence[Sample], geom: FieldGeometry) -> list[float]:
    """Per row, the covered share of its length (0..1): centre-line points within
    ``COVER_TOL_M`` of a leg of the path flown while following."""
    a, b = _segments(path)
    out = []
    for line in geom.centrelines(0.1):
        if len(a) == 0:
            out.append(0.0)
            continue
        ab = b - a
        t = np.einsum("pmk,mk->pm", line[:, None, :] - a[None], ab) / np.maximum(
            np.einsum("mk,mk->m", ab, ab), 1e-12
        )
        closest = a[None] + np.clip(t, 0.0, 1.0)[..., None] * ab[None]
        d2 = ((line[:, None, :] - closest) ** 2).sum(axis=2)
        out.append(float(np.mean(d2.min(axis=1) <= COVER_TOL_M**2)))
    return out


def sample_at(path: Sequence[Sample], time_boot_s: float) -> Sample | None:
    """The path sample nearest in autopilot time (the path is in arrival order)."""
    if not path:
        return None
    return min(path, key=lambda s: abs(s.time_boot_s - time_boot_s))


def home_error(path: Sequence[Sample]) -> float | None:
    if not path:
        return None
    return float(math.hypot(path[-1].north_m, path[-1].east_m))


def draw_flight(
    geoms: Sequence[FieldGeometry], paths: Sequence[Sequence[Sample]], size_px: int = 900
) -> U8:
    """(size, size, 3) uint8 BGR: the rows (green) and each vehicle's path, north up."""
    import cv2  # noqa: PLC0415

    img = np.full((size_px, size_px, 3), 255, np.uint8)
    lines = [line for g in geoms for line in g.centrelines(0.2)]
    pts = [np.array([[s.north_m, s.east_m] for s in p]) for p in paths if p]
    every = np.concatenate([*lines, *pts]) if lines or pts else np.zeros((1, 2))
    lo, hi = every.min(axis=0) - 1.0, every.max(axis=0) + 1.0
    scale = (size_px - 40) / float(max(hi - lo))

    def px(ne: F64) -> npt.NDArray[np.int32]:
        x = 20 + (ne[:, 1] - lo[1]) * scale
        y = size_px - 20 - (ne[:, 0] - lo[0]) * scale
        return np.stack([x, y], axis=1).round().astype(np.int32)

    for line in lines:
        cv2.polylines(img, [px(line)], False, (60, 170, 60), 3)
    colours = [(200, 60, 20), (20, 60, 200), (150, 20, 150), (20, 150, 150)]
    for k, p in enumerate(pts):
        cv2.polylines(img, [px(p)], False, colours[k % len(colours)], 1)
        cv2.putText(
            img,
            f"vehicle {k + 1}",
            (20, 25 + 20 * k),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.6,
            colours[k % len(colours)],
            2,
        )
    return img
