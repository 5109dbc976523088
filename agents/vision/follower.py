"""The line follower: the detected row's image position -> metric offset, heading, gain vector.

Camera model
------------
A camera ``altitude_m`` (dz) above flat ground, tilted forward by ``tilt_deg`` (beta) from
straight down (0 = nadir), with field of view ``fov_deg`` (alpha) along the image height,
square pixels, no roll (a gimbal holds it level), principal point at the image centre.
Body frame: forward, right (metres, from the point under the camera).

The thesis' flat approximation (eqs. 19-24)
-------------------------------------------
The thesis text does not survive in this project; the equations are the ones its author's
code implements (maikbasso/plant-line-detection, ``LineFollower``), numbered in order::

    (19) d_t = dz tan(beta + alpha/2)      ground distance to the image's far edge
    (20) d_a = dz tan(beta - alpha/2)      ground distance to its near edge (< 0: behind)
    (21) d_y = d_t - d_a                   ground length covered by the image height
    (22) p   = d_y / h                     metres per pixel, used for both axes
    (23) d_x = p w                         ground width covered by the image
    (24) G   = p (x_ref - x_row)           the row's offset from the reference column x_ref
                                           (the image centre), x_row at the centre row

``thesis_gain`` returns these, plus ``G`` as a body-frame move (forward ``d_y``: the thesis'
vehicle advances by the ground it sees; right ``-G``: onto the row). The forward part and the
sign convention are decisions: the thesis names G without fixing either.

The pinhole projection (used by default)
----------------------------------------
A pixel (u, v) has the ray ``(x_n, y_n, 1)``, ``x_n = (u - c_u)/f``, ``y_n = (v - c_v)/f``,
``f = (h/2) / tan(alpha/2)``; rotated by the tilt it meets the ground at
``t = dz / (cos beta + y_n sin beta)``: ``forward = t (sin beta - y_n cos beta)``,
``right = t x_n`` (no ground point above the horizon). It agrees with (19) and (20) at the
image's far and near edges. The row's points are projected and a ground line fitted:
its signed distance from the vehicle is the lateral offset, its angle to the forward axis
the heading error.

Where the flat approximation departs (row 80 px right of centre in a 320x240 image,
dz = 2 m; lateral offset in metres, flat vs pinhole, and the flat error):

========== ======= ========================= ========================= =========================
alpha      beta    top row (v = 0)           centre row (v = 119.5)    bottom row (v = 239)
========== ======= ========================= ========================= =========================
64 deg     0       0.833 vs 0.833, 0 %       0.833 vs 0.833, 0 %       0.833 vs 0.833, 0 %
64 deg     15      0.919 vs 1.035, -11 %     0.919 vs 0.863, +6.5 %    0.919 vs 0.739, +24 %
64 deg     30      1.277 vs 1.501, -15 %     1.277 vs 0.962, +33 %     1.277 vs 0.708, +80 %
64 deg     45      2.734 vs 3.119, -12 %     2.734 vs 1.178, +132 %    2.734 vs 0.726, +276 %
48.8 deg   15      0.658 vs 0.712, -7.6 %    0.658 vs 0.626, +5.1 %    0.658 vs 0.559, +18 %
48.8 deg   30      0.866 vs 0.945, -8.4 %    0.866 vs 0.698, +24 %     0.866 vs 0.554, +56 %
========== ======= ========================= ========================= =========================

So: exact for a nadir camera; at the thesis' own set-up (alpha 64, beta 15) the lateral
offset at the centre row is 6.5 % too large, and it grows fast with tilt, because one
metres-per-pixel value stands for a scale that shrinks towards the horizon
(``t / f`` per pixel at row v) and because d_y/h averages the vertical, not the horizontal
scale. The flat model also has no heading: a row crossing the image at an angle yields only
its centre offset. Both are fixed by the projection; the flat numbers remain available.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
import numpy.typing as npt

from agents.vision.croprow import DEFAULT_MIN_CONFIDENCE, CropRow, RowDetection

F64 = npt.NDArray[np.float64]
Projection = Literal["pinhole", "thesis"]
MIN_FIT_POINTS = 4  # supported points a ground line is fitted to (else all points)
# The follower asks the detector for every comb, however weak (``detect_rows(...,
# min_confidence=DETECT_MIN_CONFIDENCE)``), so that viewers see it, and judges a row by its
# support; the crop-row loop steers only on frames of at least ``STEER_MIN_CONFIDENCE``
# (the detector's own threshold: frames without crop rows fall below it in >= 95 %).
DETECT_MIN_CONFIDENCE = 0.0
STEER_MIN_CONFIDENCE = DEFAULT_MIN_CONFIDENCE


@dataclass(frozen=True, slots=True)
class Camera:
    """Camera geometry: vertical field of view alpha, forward tilt beta from nadir, height."""

    width_px: int = 320
    height_px: int = 240
    fov_deg: float = 64.0
    tilt_deg: float = 15.0
    altitude_m: float = 2.0

    def __post_init__(self) -> None:
        if self.width_px < 1 or self.height_px < 1:
            raise ValueError(f"image size must be positive, got {self.width_px}x{self.height_px}")
        if not 0.0 < self.fov_deg < 180.0:
            raise ValueError(f"fov_deg must be in (0, 180), got {self.fov_deg}")
        if not -90.0 < self.tilt_deg < 90.0:
            raise ValueError(f"tilt_deg must be in (-90, 90), got {self.tilt_deg}")
        if not self.altitude_m > 0.0:
            raise ValueError(f"altitude_m must be > 0, got {self.altitude_m}")

    @property
    def focal_px(self) -> float:
        return (self.height_px / 2.0) / math.tan(math.radians(self.fov_deg) / 2.0)

    @property
    def centre_px(self) -> tuple[float, float]:
        return (self.width_px - 1) / 2.0, (self.height_px - 1) / 2.0


@dataclass(frozen=True, slots=True)
class ThesisGeometry:
    """Eqs. 19-23: ground distances (m) to the far and near edges, the covered length and
    width, and the metres per pixel of the flat approximation."""

    d_t: float
    d_a: float
    d_y: float
    metres_per_px: float
    d_x: float


@dataclass(frozen=True, slots=True)
class Guidance:
    """Where the followed row is, in the body frame (forward, right; metres, degrees).

    ``lateral_offset_m``: signed distance from the vehicle to the row, > 0 when the row is to
    the right; ``heading_error_deg``: the row's direction relative to forward, > 0 when it
    turns to the right (0 for the thesis' flat model, which has none); ``gain_forward_m``,
    ``gain_right_m``: the gain vector G, a body-frame move onto and along the row;
    ``confidence`` in [0, 1]: the followed row's detection confidence (1 when not known);
    ``support`` in [0, 1]: the share of the image height over which the row really shows
    (1 when not known): low while only the far ends of the rows are in view at a row's
    start, or its near stub at the end. The offset and heading come from that part only.
    """

    lateral_offset_m: float
    heading_error_deg: float
    gain_forward_m: float
    gain_right_m: float
    projection: Projection
    confidence: float = 1.0
    support: float = 1.0


def thesis_geometry(camera: Camera) -> ThesisGeometry:
    """Eqs. 19-23 for a camera."""
    a = math.radians(camera.fov_deg)
    b = math.radians(camera.tilt_deg)
    d_t = camera.altitude_m * math.tan(b + a / 2.0)
    d_a = camera.altitude_m * math.tan(b - a / 2.0)
    d_y = d_t - d_a
    p = d_y / camera.height_px
    return ThesisGeometry(d_t=d_t, d_a=d_a, d_y=d_y, metres_per_px=p, d_x=p * camera.width_px)


def thesis_gain(camera: Camera, row_x_px: float, reference_x_px: float | None = None) -> Guidance:
    """Eq. 24: the row at image column ``row_x_px`` (its x at the centre row) against the
    reference column (default ``w / 2``, the thesis' own choice)."""
    geo = thesis_geometry(camera)
    ref = camera.width_px / 2.0 if reference_x_px is None else reference_x_px
    g = geo.metres_per_px * (ref - row_x_px)
    return Guidance(-g, 0.0, geo.d_y, -g, "thesis")


def ground_points(camera: Camera, points: F64) -> tuple[F64, npt.NDArray[np.bool_]]:
    """Project (N, 2) pixel points (u, v) onto the ground: (N, 2) (forward, right) metres
    and a (N,) mask of the points below the horizon (others are 0, 0)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    cu, cv = camera.centre_px
    f = camera.focal_px
    b = math.radians(camera.tilt_deg)
    xn = (pts[:, 0] - cu) / f
    yn = (pts[:, 1] - cv) / f
    down = math.cos(b) + yn * math.sin(b)
    ok = down > 1e-9
    t = np.where(ok, camera.altitude_m / np.where(ok, down, 1.0), 0.0)
    out = np.stack([t * (math.sin(b) - yn * math.cos(b)), t * xn], axis=1)
    return out, ok


def pinhole_guidance(
    camera: Camera, row: CropRow, lookahead_m: float | None = None
) -> Guidance | None:
    """Lateral offset and heading of a row from its projected points (a least-squares ground
    line ``right = a + b forward``); G goes to the row's point ``lookahead_m`` ahead (default
    the thesis' d_y). None when fewer than two points lie below the horizon.

    Only the points where the row really shows are fitted (``CropRow.supported``), when
    there are ``MIN_FIT_POINTS`` of them: the periodic model's extension over bare soil
    before a row starts is a guess, and following it settles on a neighbour row."""
    ground, ok = ground_points(camera, row.points)
    real = row.supported()
    if np.count_nonzero(ok & real) >= MIN_FIT_POINTS:
        ok = ok & real
    fwd, right = ground[ok, 0], ground[ok, 1]
    if len(fwd) < 2 or float(np.ptp(fwd)) < 1e-9:
        return None
    slope, intercept = np.polyfit(fwd, right, 1)
    heading = math.atan(float(slope))
    ahead = thesis_geometry(camera).d_y if lookahead_m is None else lookahead_m
    return Guidance(
        lateral_offset_m=float(intercept) * math.cos(heading),
        heading_error_deg=math.degrees(heading),
        gain_forward_m=ahead,
        gain_right_m=float(intercept + slope * ahead),
        projection="pinhole",
    )


def follow(
    detection: RowDetection, camera: Camera, projection: Projection = "pinhole"
) -> Guidance | None:
    """Guidance towards the row nearest the image centre; None when no row was found.

    ``camera`` must describe the detection's frame size (its pixel grid is used as is).
    """
    row = detection.centre_row
    if row is None:
        return None
    if (camera.width_px, camera.height_px) != (detection.width, detection.height):
        raise ValueError(
            f"camera is {camera.width_px}x{camera.height_px} but the frame was "
            f"{detection.width}x{detection.height}"
        )
    if projection == "thesis":
        guidance: Guidance | None = thesis_gain(camera, row.x_at(camera.centre_px[1]))
    else:
        guidance = pinhole_guidance(camera, row)
    if guidance is None:
        return None
    return replace(guidance, confidence=row.confidence, support=row.support_share())
