"""Synthetic crop fields with known rows, for the vision tests (no files, no randomness
beyond an explicit seed)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
SOIL_BGR = (70.0, 100.0, 130.0)
GREEN_BGR = (40.0, 160.0, 60.0)


@dataclass(frozen=True)
class Field:
    """Rows at ``x_k(y) = centre(y) + k * spacing(y)`` (frame pixels)."""

    width: int = 320
    height: int = 240
    centre_bottom: float = 160.0
    slope: float = 0.0  # d centre / d y (px per row), measured from the bottom row
    curvature: float = 0.0  # px per row**2, from the bottom row
    spacing_bottom: float = 80.0
    spacing_top: float = 80.0
    plant_share: float = 0.18  # plant width as a share of the spacing

    def centre(self, y: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        t = y - (self.height - 1)
        return self.centre_bottom + self.slope * t + self.curvature * t * t

    def spacing(self, y: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        return self.spacing_top + (self.spacing_bottom - self.spacing_top) * y / (self.height - 1)

    def rows_at(self, y: float) -> npt.NDArray[np.float64]:
        """x of every row crossing image row ``y`` (also just outside the frame)."""
        yy = np.array([float(y)])
        c, d = float(self.centre(yy)[0]), float(self.spacing(yy)[0])
        xs = c + np.arange(-200, 201) * d
        return xs[(xs >= -d) & (xs <= self.width - 1 + d)]


def render(field: Field, noise: float = 6.0, seed: int = 0) -> npt.NDArray[np.uint8]:
    """(H, W, 3) uint8 BGR image of ``field``: soft green rows on soil, Gaussian noise."""
    rng = np.random.default_rng(seed)
    y = np.arange(field.height, dtype=np.float64)[:, None]
    x = np.arange(field.width, dtype=np.float64)[None, :]
    d = field.spacing(y)
    phase = (x - field.centre(y)) / d
    dist = (phase - np.round(phase)) * d  # px to the nearest row
    sigma = np.maximum(field.plant_share * d / 2.0, 0.6)
    plant = np.exp(-0.5 * (dist / sigma) ** 2)[..., None]
    img = np.asarray(SOIL_BGR) * (1 - plant) + np.asarray(GREEN_BGR) * plant
    img = img + rng.normal(0.0, noise, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


@dataclass(frozen=True)
class GroundField:
    """Rows on flat ground seen by a pinhole camera ``height_m`` up, tilted ``tilt_deg``
    forward from nadir (no roll), vertical field of view ``fov_deg``: row k runs along
    the forward axis turned by ``yaw_deg``, ``offset_m + k * spacing_m`` to the right."""

    width: int = 512
    height: int = 512
    tilt_deg: float = 55.0
    fov_deg: float = 60.0
    height_m: float = 1.0
    spacing_m: float = 0.5
    offset_m: float = 0.1
    yaw_deg: float = 0.0
    plant_m: float = 0.12

    def _focal(self) -> float:
        return (self.height / 2.0) / float(np.tan(np.radians(self.fov_deg) / 2.0))

    def ground(
        self, u: npt.NDArray[np.float64], v: npt.NDArray[np.float64]
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.bool_]]:
        """Forward and right metres of pixel centres (u, v), and where they are ground."""
        f, b = self._focal(), np.radians(self.tilt_deg)
        xn, yn = (u - (self.width - 1) / 2.0) / f, (v - (self.height - 1) / 2.0) / f
        den = np.cos(b) + yn * np.sin(b)
        below = den > 1e-3
        t = self.height_m / np.where(below, den, 1.0)
        return t * (np.sin(b) - yn * np.cos(b)), t * xn, below

    def across(
        self, forward: npt.NDArray[np.float64], right: npt.NDArray[np.float64]
    ) -> npt.NDArray[np.float64]:
        """Ground distance across the rows, in spacings from row 0."""
        y = np.radians(self.yaw_deg)
        return (right * np.cos(y) - forward * np.sin(y) - self.offset_m) / self.spacing_m

    def rows_at(self, y: float) -> npt.NDArray[np.float64]:
        """x of every row crossing image row ``y`` (inside the frame)."""
        u = np.arange(self.width, dtype=np.float64)
        fwd, right, below = self.ground(u, np.full_like(u, y))
        k = self.across(fwd, right)
        if not below.all():
            return np.zeros(0)
        crossings = np.flatnonzero(np.floor(k[1:]) != np.floor(k[:-1]))
        out = [u[i] + (np.ceil(k[i]) - k[i]) / (k[i + 1] - k[i]) for i in crossings]
        return np.asarray(out)


def render_ground(field: GroundField, seed: int = 0) -> npt.NDArray[np.uint8]:
    """(H, W, 3) uint8 BGR: green rows on soil below the horizon, sky above, noise."""
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0 : field.height, 0 : field.width].astype(np.float64)
    fwd, right, below = field.ground(u, v)
    k = field.across(fwd, right)
    dist_m = np.abs(k - np.round(k)) * field.spacing_m
    plant = (below & (dist_m < field.plant_m / 2.0) & (fwd < 40.0))[..., None]
    sky = np.array([220.0, 190.0, 160.0])
    img = np.where(plant, np.asarray(GREEN_BGR), np.asarray(SOIL_BGR))
    img = np.where(below[..., None], img, sky)
    img = img + rng.normal(0.0, 6.0, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)
