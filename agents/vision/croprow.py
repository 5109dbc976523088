"""Crop-row detection: frames in, rows (polylines with confidence) and the centre row out.

Two methods share one result type:

- ``"default"``: the row model of ``agents.vision.rowmodel`` (straight rows through a
  vanishing point found by a coherent comb search, each fitted to its plants, and the
  centre row followed where it bends). Works at 320x240 whatever the frame size; the
  geometry is scaled back to the frame. A ``View`` (the camera's tilt and field of view)
  narrows the search to the convergence that camera sees; without one it is read from
  the image.
- ``"thesis"``: the thesis pipeline of ``agents.vision.hough`` at the frame's own resolution.

Coordinates are frame pixels, x to the right, y down, pixel centres at integers. The row
"nearest the image centre" is the one whose x at the centre image row (y = (H - 1) / 2, the
reference the thesis' line follower uses) is closest to x = (W - 1) / 2. A legal frame with
nothing to find (black, saturated, bare soil, 1x1) yields a detection with no rows and
``centre is None``; never NaN. A wrong kind of input raises ``agents.vision.frame.FrameError``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from typing import Literal

import numpy as np
import numpy.typing as npt

from agents.vision import hough, rowmodel, vanishing
from agents.vision.frame import check_frame

Method = Literal["default", "thesis"]
METHODS: tuple[Method, ...] = ("default", "thesis")
F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]
DEFAULT_MIN_CONFIDENCE = 0.1
MAX_ROWS = rowmodel.MAX_ROWS
SUPPORTED = rowmodel.SUPPORTED
# The default method's rows are sampled at the work image's top and bottom rows and at the
# band centres between them (straight rows, so the ends are exact extrapolations).
_SAMPLE_ROWS = np.concatenate([[0.0], rowmodel.BAND_CENTRES, [rowmodel.WORK_HEIGHT - 1.0]])
_SAMPLE_BAND = np.concatenate([[0], np.arange(rowmodel.N_BANDS), [rowmodel.N_BANDS - 1]])


@dataclass(frozen=True, slots=True)
class View:
    """What the camera's configuration says about the rows' geometry: ``tilt_deg`` from
    nadir and the vertical field of view ``fov_deg``. Rows on flat ground meet at the
    horizon, which gives their convergence (``agents.vision.vanishing``); the search allows
    ``pitch_tolerance_deg`` either way (an unstabilised camera pitches with the vehicle)."""

    fov_deg: float
    tilt_deg: float
    pitch_tolerance_deg: float = 15.0

    def q_range(self) -> tuple[float, float]:
        lo = max(self.tilt_deg - self.pitch_tolerance_deg, -80.0)
        hi = min(self.tilt_deg + self.pitch_tolerance_deg, 80.0)
        return vanishing.convergence(self.fov_deg, lo), vanishing.convergence(self.fov_deg, hi)


@dataclass(frozen=True, slots=True)
class CropRow:
    """One crop row: ``points`` (N, 2) float64 (x, y) frame pixels, top to bottom, inside the
    frame; ``confidence`` in [0, 1]; ``offset``: its place counted from the tracked centre
    row (0), negative to the left; ``support`` (N,) float64 in [0, 1] or None (not known):
    how cleanly this row shows at each point's image row (the default method's contrast of
    the row's window over the gaps beside it, ``agents.vision.rowmodel``). Where the rows
    have not begun or have ended, and beside the last real row, the comb still draws rows
    through bare soil; those points have a low support (below ``SUPPORTED``)."""

    points: F64
    confidence: float
    offset: int
    support: F64 | None = None

    def supported(self, threshold: float = SUPPORTED) -> npt.NDArray[np.bool_]:
        """(N,) mask of the points where the rows really show (all when not known)."""
        if self.support is None:
            return np.ones(len(self.points), dtype=np.bool_)
        return self.support >= threshold

    def support_share(self) -> float:
        """Share of the image height over which this row really shows (1.0 when not known;
        the points of a row with a support are the default method's samples, one per band)."""
        if self.support is None:
            return 1.0
        return float(np.count_nonzero(self.supported())) / len(_SAMPLE_ROWS)

    def x_at(self, y: float) -> float:
        """x at image row ``y``, linear between points, extended along the end segments."""
        ys, xs = self.points[:, 1], self.points[:, 0]
        if len(ys) == 1:
            return float(xs[0])
        if y < ys[0]:
            return float(xs[0] + (xs[1] - xs[0]) * (y - ys[0]) / (ys[1] - ys[0]))
        if y > ys[-1]:
            return float(xs[-1] + (xs[-1] - xs[-2]) * (y - ys[-1]) / (ys[-1] - ys[-2]))
        return float(np.interp(y, ys, xs))


@dataclass(frozen=True, slots=True)
class RowDetection:
    """The rows found in one frame (left to right) and which of them is nearest the centre.

    ``model`` is the default method's periodic model (320x240 work coordinates), ``lines``
    the thesis method's filtered lines (frame coordinates); the other is empty.
    """

    width: int
    height: int
    method: Method
    rows: tuple[CropRow, ...]
    centre: int | None
    confidence: float
    model: rowmodel.RowModel | None = None
    lines: tuple[hough.Line, ...] = ()

    @property
    def found(self) -> bool:
        return self.centre is not None

    @property
    def centre_row(self) -> CropRow | None:
        """The row nearest the image centre, or None when no row was found."""
        return None if self.centre is None else self.rows[self.centre]


def detect_rows(
    frame: U8,
    method: Method = "default",
    *,
    view: View | None = None,
    thesis: hough.ThesisParams | None = None,
    min_confidence: float = DEFAULT_MIN_CONFIDENCE,
) -> RowDetection:
    """Detect crop rows in a (H, W, 3|4) uint8 BGR(A) frame.

    ``view`` (default method): the camera's tilt and field of view, when known; without it
    the geometry (a forward camera's vanishing point, a nadir camera's parallel rows) is
    read from the image. ``min_confidence`` (default method): below this confidence the
    frame has no rows.
    """
    f = check_frame(frame)
    if method == "default":
        q_range = view.q_range() if view is not None else None
        return _from_model(f, rowmodel.fit_rows(f, q_range), min_confidence)
    if method == "thesis":
        return _from_lines(f, hough.detect_lines(f, thesis))
    raise ValueError(f"unknown crop-row method {method!r}; choose from {', '.join(METHODS)}")


def _scale(frame: U8) -> tuple[float, float]:
    return frame.shape[1] / rowmodel.WORK_WIDTH, frame.shape[0] / rowmodel.WORK_HEIGHT


def _from_model(frame: U8, model: rowmodel.RowModel, min_confidence: float) -> RowDetection:
    h, w = frame.shape[:2]
    empty = RowDetection(w, h, "default", (), None, model.confidence, model)
    if model.confidence < min_confidence:
        return empty
    sx = _scale(frame)[0]
    ks = model.row_offsets
    xs = model.row_x @ _ends()
    if sx != 1.0:
        xs = (xs + 0.5) * sx - 0.5
    inside = (xs >= 0.0) & (xs <= w - 1)
    share = np.add.reduce(inside, axis=1) / inside.shape[1]  # no wrapper: (K, 32) is tiny
    keep = np.flatnonzero(share >= 0.25)
    if keep.size == 0:
        return empty
    ys = _sample_ys(h)
    # One (rows, samples, 2) array; each row's points are a view of its visible run (a row
    # leaving and re-entering the frame keeps the clipped points in between).
    pts = np.empty((len(keep), len(ys), 2))
    pts[:, :, 0] = np.minimum(np.maximum(xs[keep], 0.0), w - 1)
    pts[:, :, 1] = ys
    pts.setflags(write=False)
    vis = inside[keep]
    first = np.argmax(vis, axis=1).tolist()
    last = (vis.shape[1] - np.argmax(vis[:, ::-1], axis=1)).tolist()
    conf = (model.confidence * share[keep]).tolist()
    offs = ks[keep].tolist()
    support = model.row_support[keep][:, _SAMPLE_BAND]
    support.setflags(write=False)
    rows = tuple(
        CropRow(pts[i, first[i] : last[i]], conf[i], offs[i], support[i, first[i] : last[i]])
        for i in range(len(keep))
    )
    mid = int(np.argmin(np.abs(ys - (h - 1) / 2.0)))
    near = int(np.argmin(np.abs(xs[keep, mid] - (w - 1) / 2.0)))
    return RowDetection(w, h, "default", rows, near, model.confidence, model)


@cache
def _ends() -> F64:
    """(30, 32): x at ``_SAMPLE_ROWS`` from x at the band centres (``x @ _ends()``), the end
    rows extended along the end segments."""
    c = rowmodel.BAND_CENTRES
    out = np.zeros((len(c), len(_SAMPLE_ROWS)))
    out[:, 1:-1] = np.eye(len(c))
    top = (_SAMPLE_ROWS[0] - c[0]) / (c[1] - c[0])
    bottom = (_SAMPLE_ROWS[-1] - c[-1]) / (c[-1] - c[-2])
    out[0, 0], out[1, 0] = 1.0 - top, top
    out[-1, -1], out[-2, -1] = 1.0 + bottom, -bottom
    out.setflags(write=False)
    return out


@cache
def _sample_ys(height: int) -> F64:
    """(32,) the frame rows of ``_SAMPLE_ROWS``."""
    out: F64 = (_SAMPLE_ROWS + 0.5) * (height / rowmodel.WORK_HEIGHT) - 0.5
    out.setflags(write=False)
    return out


def _from_lines(frame: U8, lines: list[hough.Line]) -> RowDetection:
    h, w = frame.shape[:2]
    if not lines:
        return RowDetection(w, h, "thesis", (), None, 0.0)
    mids = [float(line.x_at((h - 1) / 2.0)) for line in lines]
    first = int(np.argmin([abs(m - (w - 1) / 2.0) for m in mids]))
    top_votes = max(line.members for line in lines)
    rows = tuple(
        CropRow(
            points=np.array([[line.x_top, 0.0], [line.x_bottom, float(h - 1)]]),
            confidence=line.members / top_votes,
            offset=i - first,
        )
        for i, line in enumerate(lines)
    )
    return RowDetection(w, h, "thesis", rows, first, 1.0, lines=tuple(lines))


def adjacent_rows(detection: RowDetection) -> F64:
    """(H, 3) float64: x of a central row and its left and right neighbours at every image
    row of the frame (the CRBD result format): the default method's tracked row (offset 0),
    the thesis method's line nearest the centre. Missing neighbours are mirrored from the
    other side or, for a lone row, repeated; with no row at all, every x is the centre."""
    h, w = detection.height, detection.width
    y = np.arange(h, dtype=np.float64)
    if detection.model is not None and detection.found:
        m = detection.model
        sx, sy = w / rowmodel.WORK_WIDTH, h / rowmodel.WORK_HEIGHT
        v = (y + 0.5) / sy - 0.5
        c = np.interp(v, np.arange(rowmodel.WORK_HEIGHT), m.centre_x)
        d = np.interp(v, np.arange(rowmodel.WORK_HEIGHT), m.spacing)
        # Around the tracked row (offset 0): the best-estimated one, nearest the centre where
        # the comb is strongest.
        cols = [(c + j * d + 0.5) * sx - 0.5 for j in (-1, 0, 1)]
        return np.stack(cols, axis=1)
    if detection.lines and detection.centre is not None:
        lines, i = detection.lines, detection.centre
        mid = np.asarray(lines[i].x_at(y), dtype=np.float64)
        left = np.asarray(lines[i - 1].x_at(y), dtype=np.float64) if i > 0 else None
        right = np.asarray(lines[i + 1].x_at(y), dtype=np.float64) if i + 1 < len(lines) else None
        left = left if left is not None else (2 * mid - right if right is not None else mid)
        right = right if right is not None else 2 * mid - left
        return np.stack([left, mid, right], axis=1)
    return np.full((h, 3), (w - 1) / 2.0)
