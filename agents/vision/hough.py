"""The thesis' crop-row pipeline (Basso 2018, section 6.2): threshold, run midpoints, Hough,
line filter.

Theory of operation
-------------------
1. Grey level ``g = 2G - R - B`` clamped to [0, 255] (eq. 2; R and B weigh alike, so BGR
   and RGB frames give the same image).
2. Foreground where ``low <= g <= high`` (eq. 10; 60..255 by default).
3. The horizontal filter (eq. 11): in every image row, each run of foreground pixels is
   replaced by its midpoint ``(x_first + x_last) // 2``; crop rows become thin, roughly
   one-pixel-wide traces, weeds between rows become isolated points.
4. The standard Hough transform of the midpoint image (``cv2.HoughLines``; the author's
   parameters rho = 20 px, theta = 3 degrees, 30 votes), lines in decreasing vote order.
5. The line filter (eqs. 12-18): every line is clipped to the image, i.e. represented by
   its x at the top (y = 0) and bottom (y = H - 1) rows; a line that crosses an already
   kept line inside the image, or that runs within ``d_max`` (20 px) of it at the centre
   row, belongs to that line's group. With ``merge="average"`` (the thesis' wording) a group
   is the mean of its members' end points; ``merge="strongest"`` keeps only the first (most
   voted) member, as the author's published C++ prototype effectively does.

Decisions where the thesis is silent or its code is buggy, documented so they can be
changed: near-horizontal Hough lines (|cos theta| < 1e-3) cannot be written as x(y) and are
dropped (rows run along the image's vertical); runs touching the left border are kept (the
prototype's right-to-left scan dropped them); "near-parallel" means "not crossing inside
the image", and the distance is measured at the centre row as in the prototype.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
import numpy.typing as npt

U8 = npt.NDArray[np.uint8]
Merge = Literal["average", "strongest"]
_EXG = np.array([[-1.0, 2.0, -1.0]], dtype=np.float32)


@dataclass(frozen=True, slots=True)
class ThesisParams:
    """The thesis' parameters (its author's values by default), in frame pixels."""

    threshold_low: int = 60
    threshold_high: int = 255
    rho_px: float = 20.0
    theta_deg: float = 3.0
    votes: int = 30
    d_max_px: float = 20.0
    merge: Merge = "average"


@dataclass(frozen=True, slots=True)
class Line:
    """A line clipped to the frame: its x at y = 0 and at y = height - 1 (pixels)."""

    x_top: float
    x_bottom: float
    height: int
    members: int = 1

    def x_at(self, y: float | npt.NDArray[np.float64]) -> float | npt.NDArray[np.float64]:
        """x of the line at image row ``y``."""
        t = y / max(self.height - 1, 1)
        return self.x_top + (self.x_bottom - self.x_top) * t


def excess_green(frame: U8) -> U8:
    """(H, W) uint8: ``2G - R - B`` clamped to [0, 255] (eq. 2)."""
    return np.asarray(cv2.transform(np.ascontiguousarray(frame[:, :, :3]), _EXG), np.uint8)


def run_midpoints(mask: npt.NDArray[np.bool_]) -> U8:
    """(H, W) uint8 in {0, 255}: the midpoint of every horizontal run of ``mask`` (eq. 11)."""
    h, w = mask.shape
    pad = np.zeros((h, w + 2), dtype=np.int8)
    pad[:, 1:-1] = mask
    step = np.diff(pad, axis=1)
    start_y, start_x = np.nonzero(step == 1)
    _, end_x = np.nonzero(step == -1)  # row-major order pairs each start with its end
    out = np.zeros((h, w), dtype=np.uint8)
    out[start_y, (start_x + end_x - 1) // 2] = 255
    return out


def midpoint_image(frame: U8, params: ThesisParams) -> U8:
    """The thesis' pre-processing (eqs. 2, 10, 11) of a (H, W, 3|4) uint8 frame."""
    grey = excess_green(frame)
    mask = (grey >= params.threshold_low) & (grey <= params.threshold_high)
    return run_midpoints(mask)


def hough_lines(midpoints: U8, params: ThesisParams) -> list[Line]:
    """Hough lines of a midpoint image, clipped to it, in decreasing vote order."""
    h = midpoints.shape[0]
    found = cv2.HoughLines(midpoints, params.rho_px, math.radians(params.theta_deg), params.votes)
    lines: list[Line] = []
    if found is None:
        return lines
    for rho, theta in np.asarray(found, dtype=np.float64).reshape(-1, 2):
        c, s = math.cos(theta), math.sin(theta)
        if abs(c) < 1e-3:
            continue
        lines.append(Line(rho / c, (rho - (h - 1) * s) / c, h))
    return lines


def _crosses_inside(a: Line, b: Line, width: int) -> bool:
    """Whether the two lines meet at a point inside the image (0 <= x < W, 0 <= y < H)."""
    da, db = a.x_bottom - a.x_top, b.x_bottom - b.x_top
    if abs(da - db) < 1e-12:
        return False
    t = (b.x_top - a.x_top) / (da - db)  # fraction of the height where they meet
    x = a.x_top + da * t
    return 0.0 <= t <= 1.0 and 0.0 <= x < width


def filter_lines(lines: list[Line], width: int, params: ThesisParams) -> list[Line]:
    """The line filter (eqs. 12-18): group crossing and close near-parallel lines."""
    groups: list[list[Line]] = []
    reps: list[Line] = []
    for line in lines:
        for i, rep in enumerate(reps):
            mid = (line.height - 1) / 2.0
            close = abs(float(line.x_at(mid)) - float(rep.x_at(mid))) < params.d_max_px
            if _crosses_inside(line, rep, width) or close:
                groups[i].append(line)
                if params.merge == "average":
                    reps[i] = _mean(groups[i])
                break
        else:
            groups.append([line])
            reps.append(line)
    return sorted(
        (Line(r.x_top, r.x_bottom, r.height, len(g)) for r, g in zip(reps, groups, strict=True)),
        key=lambda r: float(r.x_at((r.height - 1) / 2.0)),
    )


def _mean(group: list[Line]) -> Line:
    n = len(group)
    return Line(
        sum(g.x_top for g in group) / n, sum(g.x_bottom for g in group) / n, group[0].height, n
    )


def detect_lines(frame: U8, params: ThesisParams | None = None) -> list[Line]:
    """The whole thesis pipeline on a (H, W, 3|4) uint8 frame: filtered lines, left to right."""
    p = params or ThesisParams()
    mid = midpoint_image(frame, p)
    return filter_lines(hough_lines(mid, p), frame.shape[1], p)
