"""The field's ground texture, rasterised once: RGB, NoIR and the class map of the truth.

Theory of operation
-------------------
The ground (rows plus ``margin_m``) becomes three rasters at ``texture_m_per_px`` per
texel; column j covers field ``s`` about ``s_min + (j + 0.5) res``, row i field ``y`` about
``y_min + (i + 0.5) res`` (see ``vehicles.sim.fieldmodel`` for the coordinates):

- ``rgb`` (Ny, Nx, 3) uint8 BGR: soil (value noise of ``grain_m`` and clods), weeds, then the
  crop plants (leaves as ellipses, shaded per leaf, tinted towards ``stressed_bgr`` as the
  zone's index falls), times the along-field light gain.
- ``nir`` (Ny, Nx, 3) uint8 in OpenCV order as a NoIR camera with a blue filter records
  it: channel 2 (red) = near-infrared, channel 1 = green, channel 0 = blue (= green).
- ``classes`` (Ny, Nx) uint8: what each texel is (``CLASS_*``: soil, weed, sky, crop outside
  every zone, crop of zone k), and ``class_index[c]`` the class's true index (the
  ``ndvi`` section of the field).

The NoIR pair of a texel is chosen so that its index is the class's true value: for the
brightness ``n`` the texel would have (surface ``nir`` x shading x light), the integers
``(R, G)`` near ``(n, n (1 - v) / (1 + v))`` that minimise ``|(R - G)/(R + G) - v|`` are
looked up in a per-class table (``pair_table``); the worst such error over the used pairs is
``max_pair_error`` (about 1e-4). So on every texel GNDVI (R - G)/(R + G) and Infragram
(R - B)/(R + B) both equal the class's value within ``max_pair_error``, whatever the light;
so does NDVI with a red band whose level is G (the renderer's ``red`` frame: one truth map,
every index).
Everything is deterministic from ``FieldSpec.seed``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from vehicles.sim.fieldmodel import FieldGeometry, FieldSpec

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]

CLASS_SOIL, CLASS_WEED, CLASS_SKY, CLASS_CROP = 0, 1, 2, 3
KIND_SOIL, KIND_WEED, KIND_SKY, KIND_CROP = 0, 1, 2, 3
MAX_ZONES = 250
SKY_BGR = (235.0, 205.0, 160.0)
SKY_NIR = 200.0
SKY_INDEX = 0.0
_SHIFT = 4  # sub-pixel bits of the drawing calls
_PAIR_SEARCH = 25  # brightness steps tried either side of the wanted NIR level


@dataclass(frozen=True, slots=True)
class Plant:
    """One crop plant: ``row``, field ``s_m``, ``y_m`` of its centre, canopy ``size_m``."""

    row: int
    s_m: float
    y_m: float
    size_m: float


def pair_table(value: float) -> tuple[U8, U8, F64]:
    """For a true index ``value``: (256,) uint8 NIR and visible levels and (256,) float64
    their index error, indexed by the wanted NIR brightness 0..255 (see the module doc).

    For a brightness n the best visible level is ``rint(n r)``, ``r = (1 - v)/(1 + v)``; the
    brightness itself may move by up to ``_PAIR_SEARCH`` levels to find a better pair (the
    nearest of equally good ones wins). Values whose ``r`` is a fraction with a small
    denominator (0.6 = 1/4, 0.5 = 1/3, 0.3 = 7/13, 0.1 = 9/11) are met exactly. For
    negative values the brightness is capped so that the visible level fits in 255."""
    ratio = (1.0 - value) / (1.0 + value)
    top = 255.0 if ratio <= 1.0 else max(1.0, math.floor(255.0 / ratio))  # keeps G <= 255
    want = np.rint(np.clip(np.arange(256, dtype=np.float64), 1.0, top))
    best_err = np.full(256, np.inf)
    best_n = np.zeros(256)
    best_g = np.zeros(256)
    for k in sorted(range(-_PAIR_SEARCH, _PAIR_SEARCH + 1), key=abs):
        n = np.clip(want + k, 1.0, top)
        g = np.clip(np.rint(n * ratio), 0.0, 255.0)
        err = np.abs((n - g) / (n + g) - value)
        better = err < best_err - 1e-12
        best_err = np.where(better, err, best_err)
        best_n = np.where(better, n, best_n)
        best_g = np.where(better, g, best_g)
    return best_n.astype(np.uint8), best_g.astype(np.uint8), best_err


def _value_noise(shape: tuple[int, int], cells_px: float, rng: np.random.Generator) -> F32:
    """(H, W) float32 smooth noise, zero mean, unit std, features ``cells_px`` apart."""
    h, w = shape
    gh, gw = max(2, math.ceil(h / cells_px) + 2), max(2, math.ceil(w / cells_px) + 2)
    grid = rng.standard_normal((gh, gw)).astype(np.float32)
    big = cv2.resize(
        grid, (round(gw * cells_px), round(gh * cells_px)), interpolation=cv2.INTER_CUBIC
    )
    out = np.ascontiguousarray(big[:h, :w], dtype=np.float32)
    out -= out.mean()
    out /= max(float(out.std()), 1e-6)
    return out


class FieldTexture:
    """The rasters of one field; build once (about a second for the default field)."""

    def __init__(self, spec: FieldSpec, geometry: FieldGeometry | None = None) -> None:
        if len(spec.ndvi.zones) > MAX_ZONES:
            raise ValueError(f"at most {MAX_ZONES} NDVI zones, got {len(spec.ndvi.zones)}")
        self.spec = spec
        self.geometry = geometry or FieldGeometry(spec)
        self.res_m = spec.texture_m_per_px
        s0, y0, s1, y1 = self.geometry.extent()
        self.s_min, self.y_min = s0, y0
        self.shape = (math.ceil((y1 - y0) / self.res_m), math.ceil((s1 - s0) / self.res_m))
        rng = np.random.default_rng(spec.seed)
        self.class_index, self.class_kind, self.class_names = self._classes()
        self.plants = self._layout(rng)
        soil = self._soil(rng)
        weed_shade = self._draw(self._weeds(rng), leaves=4)
        crop_shade = self._draw(self.plants, leaves=spec.plants.leaves, rng=rng)
        self.classes = self._class_map(weed_shade, crop_shade)
        gain = self.geometry.light_gain(self._s_axis()).astype(np.float32)[None, :]
        self.rgb = self._rgb(soil, weed_shade, crop_shade, gain)
        self.nir, self.max_pair_error = self._nir(soil, weed_shade, crop_shade, gain)

    # ---- grid ----------------------------------------------------------------------

    def _s_axis(self) -> F64:
        return np.asarray(self.s_min + (np.arange(self.shape[1]) + 0.5) * self.res_m, np.float64)

    def field_to_texel_matrix(self) -> F64:
        """(3, 3) float64 affine map of homogeneous field (s, y, 1) to texel (col, row, 1)."""
        k = 1.0 / self.res_m
        return np.array(
            [[k, 0.0, -self.s_min * k - 0.5], [0.0, k, -self.y_min * k - 0.5], [0.0, 0.0, 1.0]]
        )

    def _px(self, s: float, y: float) -> tuple[int, int]:
        """Fixed-point (``_SHIFT`` bits) texel coordinates of a field point, for cv2 drawing."""
        k = (1 << _SHIFT) / self.res_m
        return round((s - self.s_min) * k - (1 << (_SHIFT - 1))), round(
            (y - self.y_min) * k - (1 << (_SHIFT - 1))
        )

    # ---- classes and layout --------------------------------------------------------

    def _classes(self) -> tuple[F64, U8, tuple[str, ...]]:
        nd = self.spec.ndvi
        values = [nd.soil, nd.weed, SKY_INDEX, nd.crop] + [z.ndvi for z in nd.zones]
        kinds = [KIND_SOIL, KIND_WEED, KIND_SKY, KIND_CROP] + [KIND_CROP] * len(nd.zones)
        names = ["soil", "weed", "sky", "crop"] + [
            f"crop:{z.name or f'zone{i}'}" for i, z in enumerate(nd.zones)
        ]
        return np.array(values), np.array(kinds, dtype=np.uint8), tuple(names)

    def _layout(self, rng: np.random.Generator) -> tuple[Plant, ...]:
        """Every crop plant: evenly spaced with jitter, minus random and explicit gaps."""
        p, geo = self.spec.plants, self.geometry
        gaps = [(row, start, start + length) for row, start, length in p.gaps]
        lo, hi = sorted(p.gap_length_m)
        for _ in range(p.random_gaps):
            length = float(rng.uniform(lo, hi))
            row = int(rng.integers(geo.row_count))
            start = float(rng.uniform(0.0, max(geo.length_m - length, 0.0)))
            gaps.append((row, start, start + length))
        plants = []
        count = max(1, math.floor(geo.length_m / p.spacing_m))
        for row in range(geo.row_count):
            s = (np.arange(count) + 0.5) * p.spacing_m + rng.normal(0, p.jitter_m, count)
            y = geo.row_y(row, s) + rng.normal(0.0, p.jitter_m, count)
            size = p.size_m * (1.0 + p.size_jitter * rng.uniform(-1.0, 1.0, count))
            keep = rng.random(count) >= p.gap_probability
            for si, yi, zi, ok in zip(s, y, size, keep, strict=True):
                in_gap = any(r == row and a <= si < b for r, a, b in gaps)
                if ok and not in_gap and 0.0 <= si <= geo.length_m:
                    plants.append(Plant(row, float(si), float(yi), float(zi)))
        return tuple(plants)

    def _weeds(self, rng: np.random.Generator) -> tuple[Plant, ...]:
        w = self.spec.weeds
        s0, y0 = self.s_min, self.y_min
        s1, y1 = s0 + self.shape[1] * self.res_m, y0 + self.shape[0] * self.res_m
        n = int(rng.poisson(w.density_per_m2 * (s1 - s0) * (y1 - y0)))
        s, y = rng.uniform(s0, s1, n), rng.uniform(y0, y1, n)
        size = w.size_m * (1.0 + w.size_jitter * rng.uniform(-1.0, 1.0, n))
        return tuple(
            Plant(-1, float(a), float(b), float(c)) for a, b, c in zip(s, y, size, strict=True)
        )

    # ---- rasters -------------------------------------------------------------------

    def _soil(self, rng: np.random.Generator) -> F32:
        """(Ny, Nx) float32 soil brightness factor around 1."""
        sp = self.spec.soil
        cells = sp.grain_m / self.res_m
        noise = (
            0.55 * _value_noise(self.shape, cells, rng)
            + 0.35 * _value_noise(self.shape, cells * 4.0, rng)
            + 0.25 * _value_noise(self.shape, cells * 16.0, rng)
        )
        out = 1.0 + sp.texture * noise / 0.72
        area = self.shape[0] * self.shape[1] * self.res_m**2
        for _ in range(int(rng.poisson(sp.clods_per_m2 * area))):
            centre = (int(rng.integers(self.shape[1])), int(rng.integers(self.shape[0])))
            radius = max(1, round(float(rng.uniform(0.005, 0.025)) / self.res_m))
            shade = float(1.0 + sp.texture * rng.uniform(-2.0, 1.5))
            cv2.circle(out, centre, radius, shade, -1, cv2.LINE_8)
        return np.asarray(np.clip(out, 0.2, 2.0), dtype=np.float32)

    def _draw(
        self, plants: tuple[Plant, ...], leaves: int, rng: np.random.Generator | None = None
    ) -> F32:
        """(Ny, Nx) float32 leaf shading in [0.75, 1.1] where a plant covers, 0 elsewhere."""
        shade = np.zeros(self.shape, dtype=np.float32)
        rng = rng or np.random.default_rng(self.spec.seed + 1)
        for plant in plants:
            base = float(rng.uniform(0.0, 360.0))
            for i in range(leaves):
                angle = base + i * 360.0 / leaves + float(rng.uniform(-15.0, 15.0))
                length = plant.size_m / 2.0 * float(rng.uniform(0.7, 1.0))
                a = math.radians(angle)
                cs, cy = (
                    plant.s_m + 0.5 * length * math.cos(a),
                    plant.y_m + 0.5 * length * math.sin(a),
                )
                axes = (
                    max(1, round(length / 2.0 / self.res_m * (1 << _SHIFT))),
                    max(1, round(length * 0.16 / self.res_m * (1 << _SHIFT))),
                )
                value = float(rng.uniform(0.75, 1.1))
                cv2.ellipse(
                    shade, self._px(cs, cy), axes, angle, 0, 360, value, -1, cv2.LINE_8, _SHIFT
                )
        return shade

    def _class_map(self, weed_shade: F32, crop_shade: F32) -> U8:
        """(Ny, Nx) uint8 class of every texel: crop over weed over soil; zones on crop."""
        crop_class = np.full(self.shape, CLASS_CROP, dtype=np.uint8)
        to_texel = self.field_to_texel_matrix()
        for i, zone in enumerate(self.spec.ndvi.zones):
            pts = zone.vertices() @ to_texel[:2, :2].T + to_texel[:2, 2]
            poly = np.rint(pts * (1 << _SHIFT)).astype(np.int32)
            cv2.fillPoly(crop_class, [poly], CLASS_CROP + 1 + i, cv2.LINE_8, _SHIFT)
        classes = np.full(self.shape, CLASS_SOIL, dtype=np.uint8)
        classes[weed_shade > 0] = CLASS_WEED
        crop = crop_shade > 0
        classes[crop] = crop_class[crop]
        return classes

    def _stress(self) -> F32:
        """(n_classes,) float32 in [0, 1]: how far each class's index is below ``ndvi.crop``."""
        nd = self.spec.ndvi
        span = max(nd.crop - nd.soil, 1e-6)
        stress: F32 = np.clip((nd.crop - self.class_index) / span, 0.0, 1.0).astype(np.float32)
        return stress

    def _rgb(self, soil: F32, weed_shade: F32, crop_shade: F32, gain: F32) -> U8:
        sp = self.spec
        out = soil[..., None] * np.asarray(sp.soil.colour_bgr, np.float32)
        weed = weed_shade > 0
        out[weed] = weed_shade[weed][:, None] * np.asarray(sp.weeds.colour_bgr, np.float32)
        crop = crop_shade > 0
        stress = self._stress()[self.classes[crop]][:, None]
        healthy = np.asarray(sp.plants.colour_bgr, np.float32)
        stressed = np.asarray(sp.plants.stressed_bgr, np.float32)
        out[crop] = crop_shade[crop][:, None] * (healthy + (stressed - healthy) * stress)
        out *= gain[..., None]
        return np.clip(np.rint(out), 0, 255).astype(np.uint8)

    def _nir(self, soil: F32, weed_shade: F32, crop_shade: F32, gain: F32) -> tuple[U8, float]:
        sp = self.spec
        level = soil * np.float32(sp.soil.nir)
        weed, crop = weed_shade > 0, crop_shade > 0
        level[weed] = weed_shade[weed] * np.float32(sp.weeds.nir)
        level[crop] = crop_shade[crop] * np.float32(sp.plants.nir)
        wanted = np.clip(np.rint(level * gain), 1, 255).astype(np.intp)
        tables = [pair_table(float(value)) for value in self.class_index]
        n_tab = np.stack([t[0] for t in tables])
        g_tab = np.stack([t[1] for t in tables])
        err_tab = np.stack([t[2] for t in tables])
        flat = self.classes.astype(np.intp) * 256 + wanted
        nir = np.empty((*self.shape, 3), dtype=np.uint8)
        nir[..., 2] = n_tab.ravel()[flat]
        nir[..., 1] = g_tab.ravel()[flat]
        nir[..., 0] = nir[..., 1]
        used = np.bincount(flat.ravel(), minlength=err_tab.size) > 0
        return nir, float(err_tab.ravel()[used].max())

    # ---- what lies beyond the texture ----------------------------------------------

    def border_rgb(self) -> tuple[float, float, float]:
        """The BGR colour of the ground outside the texture (plain soil, unit light)."""
        b, g, r = self.spec.soil.colour_bgr
        return (float(b), float(g), float(r))

    def border_nir(self) -> tuple[float, float, float]:
        """The NoIR pixel of the ground outside the texture (soil)."""
        n_lut, g_lut, _ = pair_table(self.spec.ndvi.soil)
        level = round(self.spec.soil.nir)
        return (float(g_lut[level]), float(g_lut[level]), float(n_lut[level]))

    def sky_pixels(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """The BGR and NoIR pixels of the sky (above the horizon)."""
        n_lut, g_lut, _ = pair_table(SKY_INDEX)
        level = round(SKY_NIR)
        return SKY_BGR, (float(g_lut[level]), float(g_lut[level]), float(n_lut[level]))
