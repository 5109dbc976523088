"""The simulated camera: what a camera at a pose sees of the field, and the truth under it.

Camera model (the line follower's, ``agents.vision.follower``)
------------------------------------------------------
A pinhole camera, square pixels, principal point at the image centre ``((W-1)/2,
(H-1)/2)``, focal length ``f = (H/2) / tan(fov/2)`` (``fov_deg`` is along the image
height), tilted forward by ``tilt_deg`` from nadir, at ``h = -down_m`` above the flat ground
``down = 0``. The pixel (u, v) has the ray ``(x_n, y_n, 1)``, ``x_n = (u - c_u)/f``,
``y_n = (v - c_v)/f``; in the body frame (forward, right, down) the camera's x axis is right,
its y axis (image down) is ``(-cos b, 0, sin b)`` and its optical axis ``(sin b, 0, cos b)``.
A ``stabilised`` camera (the default, a gimbal) only turns with the heading; otherwise the
body's roll and pitch turn it too (body to NED: yaw, then pitch, then roll, ZYX).

The ground point of a pixel is a projective function of (u, v), so one 3x3 homography maps
output pixels to texels (camera -> NED ground -> field -> texel), and ``cv2.warpPerspective``
draws a frame from the texture made once (``vehicles.sim.fieldtexture``). The RGB frame is
sampled bilinearly; the NoIR frame and the truth by nearest texel, so that every NoIR pixel
is one texel's pair and its index is that texel's true value (within
``FieldTexture.max_pair_error``, 0 for the default field). Pixels above the horizon are sky.

The red band is a second camera co-registered with the NoIR one (a multispectral head:
same pose, same capture, same pixels): its pixel is the visible level of the NoIR pixel's
pair (the NoIR green channel, ``fieldtexture.pair_table``), so NDVI
``(NIR - red)/(NIR + red)`` of the NoIR red channel and the red band equals the true index
exactly as GNDVI of the NoIR frame does (one truth map serves both indices). It costs a
channel copy, no warp.

Truth of a frame (``Renderer.truth``)
-------------------------------------
The class map is warped with the same homography and interpolation as the NoIR frame, so
pixel for pixel it names the texel the NoIR pixel came from; the class's index is the
field's ``ndvi`` value. ``FootprintTruth.mean`` is the mean true index over every pixel of
the frame: what ``agents.vision.ndvi.index_stats(nir_frame, "gndvi")`` (or ``"infragram"``)
computes on the frame, within ``max_pair_error`` (no NoIR pixel has a zero denominator),
and ``agents.vision.ndvi.ndvi_stats(nir_frame[..., 2], red)`` alike.
``crop_mean`` / ``vegetation_mean`` restrict it to crop (or crop and weed) pixels, and
``mean_above(t)`` to pixels whose true index exceeds ``t`` (the agent's vegetation mask).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np
import numpy.typing as npt

from vehicles.sim.fieldmodel import CameraSpec, FieldGeometry, FieldSpec
from vehicles.sim.fieldtexture import CLASS_SKY, KIND_CROP, KIND_WEED, FieldTexture

F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]
MIN_HEIGHT_M = 0.05  # a camera on (or under) the ground sees the ground from this high
_HORIZON_EPS = 1e-6
_NOISE_FRAMES = 8


class PoseLike(Protocol):
    """What a view needs of a pose (``fabric.messages.Pose`` has all of it)."""

    north_m: float
    east_m: float
    down_m: float
    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    tilt_deg: float
    gimbal_yaw_deg: float


@dataclass(frozen=True, slots=True)
class View:
    """The camera's pose for one frame: NED metres, degrees; ``tilt_deg`` from nadir."""

    north_m: float
    east_m: float
    down_m: float
    yaw_deg: float
    tilt_deg: float
    roll_deg: float = 0.0
    pitch_deg: float = 0.0

    @classmethod
    def of(cls, pose: PoseLike) -> View:
        """The view of a frame's pose (the camera's yaw is the nose's plus the gimbal's)."""
        return cls(
            north_m=pose.north_m,
            east_m=pose.east_m,
            down_m=pose.down_m,
            yaw_deg=pose.yaw_deg + pose.gimbal_yaw_deg,
            tilt_deg=pose.tilt_deg,
            roll_deg=pose.roll_deg,
            pitch_deg=pose.pitch_deg,
        )


@dataclass(frozen=True, slots=True)
class Rendered:
    """The frames of one capture: ``rgb`` and ``nir`` (H, W, 3) uint8 in OpenCV order
    (NoIR: the red channel is near-infrared, green green, blue = green), and ``red`` the
    (H, W) uint8 red band co-registered with ``nir``."""

    rgb: U8
    nir: U8
    red: U8


@dataclass(frozen=True, slots=True)
class FootprintTruth:
    """The true index of what a frame shows; means are 0.0 when no pixel qualifies.

    ``counts[c]`` is the number of pixels of class ``class_names[c]``; ``class_index[c]`` its
    true index. ``pair_error_bound``: how far an exact GNDVI/Infragram mean of the NoIR frame
    may be from ``mean`` (``FieldTexture.max_pair_error``)."""

    counts: tuple[int, ...]
    class_names: tuple[str, ...]
    class_index: tuple[float, ...]
    class_kind: tuple[int, ...]
    pair_error_bound: float

    @property
    def pixels(self) -> int:
        return sum(self.counts)

    def _mean(self, keep: list[bool]) -> tuple[float, int]:
        n = sum(c for c, k in zip(self.counts, keep, strict=True) if k)
        if n == 0:
            return 0.0, 0
        total = sum(c * v for c, v, k in zip(self.counts, self.class_index, keep, strict=True) if k)
        return total / n, n

    @property
    def mean(self) -> float:
        """Mean true index over every pixel (the agent's per-frame mean, eq. 7)."""
        return self._mean([True] * len(self.counts))[0]

    @property
    def crop_mean(self) -> float:
        return self._mean([k == KIND_CROP for k in self.class_kind])[0]

    @property
    def crop_fraction(self) -> float:
        return self._mean([k == KIND_CROP for k in self.class_kind])[1] / max(self.pixels, 1)

    @property
    def vegetation_mean(self) -> float:
        return self._mean([k in (KIND_CROP, KIND_WEED) for k in self.class_kind])[0]

    @property
    def vegetation_fraction(self) -> float:
        keep = [k in (KIND_CROP, KIND_WEED) for k in self.class_kind]
        return self._mean(keep)[1] / max(self.pixels, 1)

    def mean_above(self, threshold: float) -> tuple[float, float]:
        """Mean true index of the pixels whose index exceeds ``threshold``, and their share."""
        mean, n = self._mean([v > threshold for v in self.class_index])
        return mean, n / max(self.pixels, 1)

    def share(self, name: str) -> float:
        """The share of the frame's pixels of class ``name`` (e.g. ``"crop:stressed"``)."""
        return self.counts[self.class_names.index(name)] / max(self.pixels, 1)


def _rotation(yaw_deg: float, pitch_deg: float, roll_deg: float) -> F64:
    """(3, 3) body (forward, right, down) -> NED, ZYX Euler angles."""
    y, p, r = (math.radians(a) for a in (yaw_deg, pitch_deg, roll_deg))
    cy, sy, cp, sp, cr, sr = (
        math.cos(y),
        math.sin(y),
        math.cos(p),
        math.sin(p),
        math.cos(r),
        math.sin(r),
    )
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def camera_rays(camera: CameraSpec, view: View, stabilised: bool = True) -> F64:
    """(3, 3) matrix taking homogeneous pixels (u, v, 1) to NED ray directions."""
    f = (camera.height_px / 2.0) / math.tan(math.radians(camera.fov_deg) / 2.0)
    cu, cv = (camera.width_px - 1) / 2.0, (camera.height_px - 1) / 2.0
    k_inv = np.array([[1.0 / f, 0.0, -cu / f], [0.0, 1.0 / f, -cv / f], [0.0, 0.0, 1.0]])
    b = math.radians(view.tilt_deg)
    mount = np.array(
        [[0.0, -math.cos(b), math.sin(b)], [1.0, 0.0, 0.0], [0.0, math.sin(b), math.cos(b)]]
    )
    roll, pitch = (0.0, 0.0) if stabilised else (view.roll_deg, view.pitch_deg)
    rays: F64 = _rotation(view.yaw_deg, pitch, roll) @ mount @ k_inv
    return rays


def ground_homography(camera: CameraSpec, view: View, stabilised: bool = True) -> F64:
    """(3, 3) homography of pixels (u, v, 1) to ground points (north, east, 1) (valid below
    the horizon, where the third row is > 0)."""
    m = camera_rays(camera, view, stabilised)
    h = max(-view.down_m, MIN_HEIGHT_M)
    ground = np.array([[h, 0.0, view.north_m], [0.0, h, view.east_m], [0.0, 0.0, 1.0]])
    # (n, e, 1) ~ (h m_N p + n_c m_D p, h m_E p + e_c m_D p, m_D p): the ray meets down = 0
    out: F64 = ground @ m
    return out


class Renderer:
    """Frames and truth of one field; build once (the texture), then call per frame."""

    def __init__(self, spec: FieldSpec, texture: FieldTexture | None = None) -> None:
        self.spec = spec
        self.camera = spec.camera
        self.geometry = FieldGeometry(spec)
        self.texture = texture or FieldTexture(spec, self.geometry)
        tex = self.texture
        ned_to_field = np.linalg.inv(self.geometry.field_to_ned_matrix())
        self._ned_to_texel = tex.field_to_texel_matrix() @ ned_to_field
        self._rgb_border = tex.border_rgb()
        self._nir_border = tex.border_nir()
        self._sky_rgb, self._sky_nir = tex.sky_pixels()
        self._kinds = tuple(int(k) for k in tex.class_kind)
        self._values = tuple(float(v) for v in tex.class_index)
        self._noise = self._noise_frames()

    @property
    def size(self) -> tuple[int, int]:
        return self.camera.width_px, self.camera.height_px

    def _noise_frames(self) -> list[npt.NDArray[np.int16]]:
        if self.camera.noise <= 0:
            return []
        rng = np.random.default_rng(self.spec.seed + 7)
        shape = (self.camera.height_px, self.camera.width_px, 3)
        return [
            np.rint(rng.normal(0.0, self.camera.noise, shape)).astype(np.int16)
            for _ in range(_NOISE_FRAMES)
        ]

    def homography(self, view: View) -> F64:
        """(3, 3) map of output pixels (u, v, 1) to texels (col, row, 1)."""
        return self._ned_to_texel @ ground_homography(self.camera, view, self.camera.stabilised)

    def _sky(self, view: View) -> npt.NDArray[np.bool_] | None:
        """(H, W) mask of the pixels at or above the horizon; None when there are none."""
        d = camera_rays(self.camera, view, self.camera.stabilised)[2]
        w, h = self.size
        corners = [d[0] * u + d[1] * v + d[2] for u in (0, w - 1) for v in (0, h - 1)]
        if min(corners) > _HORIZON_EPS:
            return None
        u = np.arange(w, dtype=np.float64)[None, :]
        v = np.arange(h, dtype=np.float64)[:, None]
        return np.asarray(d[0] * u + d[1] * v + d[2] <= _HORIZON_EPS)

    def _warp(self, src: U8, h: F64, flags: int, border: tuple[float, ...] | float) -> U8:
        out = cv2.warpPerspective(
            src,
            h,
            self.size,
            flags=flags | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=border,
        )
        return np.asarray(out, dtype=np.uint8)

    def render(self, view: View, time_s: float = 0.0, seq: int = 0) -> Rendered:
        """The RGB, NoIR and red-band frames at ``view``; ``time_s`` drives the RGB light
        gain and ``seq`` picks the RGB sensor noise (both deterministic)."""
        h = self.homography(view)
        rgb = self._warp(self.texture.rgb, h, cv2.INTER_LINEAR, self._rgb_border)
        nir = self._warp(self.texture.nir, h, cv2.INTER_NEAREST, self._nir_border)
        sky = self._sky(view)
        if sky is not None:
            rgb[sky] = self._sky_rgb
            nir[sky] = self._sky_nir
        gain = self.geometry.time_gain(time_s)
        if gain != 1.0:
            rgb = np.asarray(cv2.convertScaleAbs(rgb, alpha=gain), np.uint8)
        if self._noise:
            noise = self._noise[seq % len(self._noise)]
            rgb = np.asarray(cv2.add(rgb, noise, dtype=cv2.CV_8U), np.uint8)
        # the pair's visible level: the NoIR green channel, sky and border included
        red = np.ascontiguousarray(nir[:, :, 1])
        return Rendered(rgb=rgb, nir=nir, red=red)

    def classes(self, view: View) -> U8:
        """(H, W) uint8 class of every pixel (``FieldTexture.class_names``), texel for
        texel the one each NoIR pixel shows."""
        out = self._warp(self.texture.classes, self.homography(view), cv2.INTER_NEAREST, 0.0)
        sky = self._sky(view)
        if sky is not None:
            out[sky] = CLASS_SKY
        return out

    def truth_map(self, view: View) -> npt.NDArray[np.float32]:
        """(H, W) float32 in [-1, 1]: the true index of every pixel."""
        return self.texture.class_index.astype(np.float32)[self.classes(view)]

    def truth(self, view: View) -> FootprintTruth:
        """The truth of the frame at ``view`` (see the module docstring)."""
        counts = np.bincount(self.classes(view).ravel(), minlength=len(self._values))
        return FootprintTruth(
            counts=tuple(int(c) for c in counts),
            class_names=self.texture.class_names,
            class_index=self._values,
            class_kind=self._kinds,
            pair_error_bound=self.texture.max_pair_error,
        )
