"""Vegetation indices of NoIR camera frames: GNDVI, Infragram NDVI, NDVI; per-frame statistics.

Theory of operation
-------------------
Every index here is a normalised difference ``(a - b) / (a + b)`` of two uint8 bands:

========== ===================== ========================= ============================
index      a (near-infrared)     b (visible)               camera
========== ===================== ========================= ============================
gndvi      red channel (NIR)     green channel             NoIR, no filter (thesis eq. 6)
infragram  red channel (NIR)     blue channel              NoIR + blue filter (Rosco 2007)
ndvi       a separate NIR band   a separate red band       two cameras / a red band
========== ===================== ========================= ============================

Frames follow OpenCV's channel order, BGR or BGRA (``cv2.imread``, ``VideoCapture``); pass
``order="rgb"`` for RGB(A) frames (Picamera2).

Two uint8 bands take only 65,536 value pairs, so the per-frame mean (thesis eq. 7) is
computed exactly from the joint 256x256 histogram of the two bands (one ``cv2.calcHist``
pass, no per-pixel float work) weighted by a float64 table of the index: the result equals
a float64 per-pixel computation to rounding (~1e-15), far inside the 1e-4 contract, and
runs ~15x faster than the straightforward numpy float64 version. In a large frame whose two
bands are adjacent bytes of each pixel (GNDVI: green, then red in BGR), each pixel's pair is
read as one uint16 code ``256 a + b`` (one strided copy), and the 65,536-bin 1D histogram of
the codes (OpenCV's 16-bit path) is the same joint histogram, sooner than the 2D one; two
separate bands are interleaved into codes first (``cv2.merge``). Pixels whose denominator
is zero (a = b = 0, e.g. a black frame) have no defined index: they are excluded from the
mean and counted in ``zero_denominator_pixels``; a frame with no valid pixel has mean 0.0
and ``valid_pixels == 0`` (never NaN). The per-pixel map is float32 (error < 1e-7) with 0.0
at zero denominators.

``scaled_index`` and ``vegetation_bitmap`` reproduce the planthealth project's outputs
(nickarini/planthealth): the index scaled by ``(x - lo) / (hi - lo) * 255`` with
``lo = min(0, min x)``, ``hi = max(0, max x)``, truncated to uint8, and that project's Otsu
variant (background class ``<= t`` when searching, vegetation ``>= t`` when applying).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from typing import Literal

import cv2
import numpy as np
import numpy.typing as npt

from agents.vision.frame import check_band, check_frame

Index = Literal["gndvi", "infragram", "ndvi"]
ChannelOrder = Literal["bgr", "rgb"]
FloatMap = npt.NDArray[np.float32]
U8 = npt.NDArray[np.uint8]

INDICES: tuple[Index, ...] = ("gndvi", "infragram", "ndvi")
DEFAULT_VEGETATION_THRESHOLD = 0.2
# calcHist counts in float32: exact below 2**24 per bin, so big frames go in chunks.
_HIST_CHUNK_PIXELS = 1 << 23
# Below this many pixels a per-pixel float64 pass is cheaper than the histogram.
_DIRECT_PIXELS = 1 << 16
# From this many pixels two bands are histogrammed as uint16 codes (the copy into codes and
# the 16-bit histogram's fixed cost are repaid); below, the 2D histogram is cheaper.
_CODE_PIXELS = 1 << 20
_CHANNEL = {"bgr": {"red": 2, "green": 1, "blue": 0}, "rgb": {"red": 0, "green": 1, "blue": 2}}
_BANDS: dict[str, tuple[str, str]] = {"gndvi": ("red", "green"), "infragram": ("red", "blue")}


@dataclass(frozen=True, slots=True)
class IndexStats:
    """Per-frame statistics of a normalised-difference index.

    ``mean`` is over valid pixels (non-zero denominator), in [-1, 1], 0.0 when none is valid;
    ``vegetation_fraction`` is the share of valid pixels whose index exceeds
    ``vegetation_threshold`` (0.0 when none is valid).
    """

    mean: float
    valid_pixels: int
    zero_denominator_pixels: int
    vegetation_fraction: float
    vegetation_threshold: float
    vegetation_mean: float = 0.0  # mean index of the vegetation pixels (0.0 when none)

    @property
    def total_pixels(self) -> int:
        return self.valid_pixels + self.zero_denominator_pixels


@cache
def _index_table() -> npt.NDArray[np.float64]:
    """(256, 256) float64: ``t[a, b] = (a - b) / (a + b)``, 0.0 at a = b = 0."""
    a = np.arange(256, dtype=np.float64)[:, None]
    b = np.arange(256, dtype=np.float64)[None, :]
    den = a + b
    den[0, 0] = 1.0
    table = (a - b) / den
    table.setflags(write=False)
    return table


def _channels(index: Index, order: ChannelOrder) -> tuple[int, int]:
    if index not in _BANDS:
        raise ValueError(f"index {index!r} needs separate bands; use ndvi_stats(nir, red)")
    if order not in _CHANNEL:
        raise ValueError(f"order must be 'bgr' or 'rgb', got {order!r}")
    nir, vis = _BANDS[index]
    return _CHANNEL[order][nir], _CHANNEL[order][vis]


def _histogram(images: list[U8], channels: list[int]) -> npt.NDArray[np.float64]:
    """(256, 256) float64 joint histogram of two channels of ``images`` (same H, W)."""
    h, w = images[0].shape[:2]
    rows = max(1, _HIST_CHUNK_PIXELS // w)
    if rows >= h:
        return np.asarray(
            cv2.calcHist(images, channels, None, [256, 256], [0, 256, 0, 256]), np.float64
        )
    hist = np.zeros((256, 256), dtype=np.float64)
    for top in range(0, h, rows):
        chunk = [np.ascontiguousarray(im[top : top + rows]) for im in images]
        hist += cv2.calcHist(chunk, channels, None, [256, 256], [0, 256, 0, 256])
    return hist


def _code_histogram(
    codes_of: Callable[[int, int], npt.NDArray[np.uint16]], h: int, w: int
) -> npt.NDArray[np.float64]:
    """(256, 256) float64 histogram of the uint16 codes ``256 hi + lo`` of (H, W) pixels,
    ``codes_of(top, rows)`` giving those of ``rows`` rows from ``top``: ``h[hi, lo]``. In
    chunks whose counts stay exact (calcHist counts in float32)."""
    rows = max(1, _HIST_CHUNK_PIXELS // w)
    hist = np.zeros(65536, dtype=np.float64)
    for top in range(0, h, rows):
        codes = codes_of(top, min(rows, h - top))
        hist += cv2.calcHist([codes], [0], None, [65536], [0, 65536]).reshape(-1)
    return hist.reshape(256, 256)


def _band_codes(a: U8, b: U8) -> Callable[[int, int], npt.NDArray[np.uint16]]:
    def codes(top: int, rows: int) -> npt.NDArray[np.uint16]:
        pairs = cv2.merge([b[top : top + rows], a[top : top + rows]])  # (rows, W, 2): b low
        return np.asarray(pairs.view("<u2").reshape(pairs.shape[:2]))

    return codes


def _channel_codes(frame: U8, low: int) -> Callable[[int, int], npt.NDArray[np.uint16]]:
    """Channels ``low`` and ``low + 1``, side by side in each pixel, read as one uint16."""

    def codes(top: int, rows: int) -> npt.NDArray[np.uint16]:
        pair = frame[top : top + rows, :, low : low + 2]
        return np.ascontiguousarray(pair.view("<u2")[:, :, 0])

    return codes


def joint_histogram(a: U8, b: U8) -> npt.NDArray[np.float64]:
    """(256, 256) float64 counts: ``h[i, j]`` = number of pixels with a = i and b = j."""
    a, b = check_band(a, "a"), check_band(b, "b")
    if a.shape != b.shape:
        raise ValueError(f"bands differ in shape: {a.shape} vs {b.shape}")
    if a.size >= _CODE_PIXELS:
        return _code_histogram(_band_codes(a, b), *a.shape)
    return _histogram([a, b], [0, 1])


def frame_histogram(
    frame: U8, index: Index = "gndvi", order: ChannelOrder = "bgr"
) -> npt.NDArray[np.float64]:
    """(256, 256) float64 joint histogram of the (NIR, visible) channels of a frame."""
    nir, vis = _channels(index, order)
    f = check_frame(frame)
    h, w = f.shape[:2]
    if abs(nir - vis) == 1 and h * w >= _CODE_PIXELS and f.strides[2] == 1:
        # the two channels are adjacent bytes of each pixel: read them as one uint16 code
        hist = _code_histogram(_channel_codes(f, min(nir, vis)), h, w)
        return hist if nir > vis else np.ascontiguousarray(hist.T)
    return _histogram([f], [nir, vis])


@cache
def _weights(threshold: float) -> npt.NDArray[np.float64]:
    """(3, 65536) float64 per value pair: the index, 1 where it exceeds ``threshold`` (the
    vegetation), and the index there; the (0, 0) pair has no index and weighs 0 in each."""
    index = _index_table().ravel()
    mask = (index > threshold).astype(np.float64)
    mask[0] = 0.0
    weights = np.stack([index, mask, mask * index])
    weights.setflags(write=False)
    return weights


def stats_from_histogram(
    hist: npt.NDArray[np.float64], vegetation_threshold: float = DEFAULT_VEGETATION_THRESHOLD
) -> IndexStats:
    """Statistics of ``(a - b) / (a + b)`` from a (256, 256) joint histogram of (a, b)."""
    flat = np.ascontiguousarray(hist, dtype=np.float64).ravel()
    zero = int(flat[0])
    valid = round(float(flat.sum())) - zero
    if valid <= 0:
        return IndexStats(0.0, 0, zero, 0.0, vegetation_threshold)
    # One pass over the counts for the three sums; the (0, 0) cell weighs 0 in each.
    # einsum, not a BLAS product: OpenBLAS would thread it (the one-thread contract).
    weights = _weights(float(vegetation_threshold))
    index_sum, vegetated, veg_sum = (float(x) for x in np.einsum("ij,j->i", weights, flat))
    mean = index_sum / valid
    return IndexStats(
        mean=min(1.0, max(-1.0, mean)),
        valid_pixels=valid,
        zero_denominator_pixels=zero,
        vegetation_fraction=min(1.0, vegetated / valid),
        vegetation_threshold=vegetation_threshold,
        vegetation_mean=min(1.0, max(-1.0, veg_sum / vegetated)) if vegetated else 0.0,
    )


def index_stats(
    frame: U8,
    index: Index = "gndvi",
    *,
    order: ChannelOrder = "bgr",
    vegetation_threshold: float = DEFAULT_VEGETATION_THRESHOLD,
) -> IndexStats:
    """Per-frame mean (eq. 7), zero-denominator count and vegetation fraction of a frame.

    ``frame``: (H, W, 3|4) uint8, BGR(A) unless ``order="rgb"``; ``index``: ``gndvi`` or
    ``infragram`` (use ``ndvi_stats`` for separate bands).
    """
    f = check_frame(frame)
    if f.shape[0] * f.shape[1] < _DIRECT_PIXELS:
        nir, vis = _channels(index, order)
        return _direct_stats(f[:, :, nir], f[:, :, vis], vegetation_threshold)
    return stats_from_histogram(frame_histogram(f, index, order), vegetation_threshold)


def _direct_stats(a: U8, b: U8, vegetation_threshold: float) -> IndexStats:
    """Per-pixel float64 statistics: cheaper than a 65,536-cell histogram for small frames."""
    fa = a.astype(np.float64)
    fb = b.astype(np.float64)
    den = fa + fb
    valid = den > 0
    n = int(np.count_nonzero(valid))
    zero = a.size - n
    if n == 0:
        return IndexStats(0.0, 0, zero, 0.0, vegetation_threshold)
    values = (fa - fb)[valid] / den[valid]
    veg = values[values > vegetation_threshold]
    return IndexStats(
        mean=min(1.0, max(-1.0, float(values.mean()))),
        valid_pixels=n,
        zero_denominator_pixels=zero,
        vegetation_fraction=float(len(veg)) / n,
        vegetation_threshold=vegetation_threshold,
        vegetation_mean=min(1.0, max(-1.0, float(veg.mean()))) if len(veg) else 0.0,
    )


def ndvi_stats(
    nir: U8, red: U8, *, vegetation_threshold: float = DEFAULT_VEGETATION_THRESHOLD
) -> IndexStats:
    """NDVI ``(NIR - R) / (NIR + R)`` statistics from two (H, W) uint8 bands."""
    return stats_from_histogram(joint_histogram(nir, red), vegetation_threshold)


def normalized_difference(a: U8, b: U8) -> FloatMap:
    """(H, W) float32 in [-1, 1]: ``(a - b) / (a + b)`` per pixel, 0.0 where a = b = 0."""
    a, b = check_band(a, "a"), check_band(b, "b")
    if a.shape != b.shape:
        raise ValueError(f"bands differ in shape: {a.shape} vs {b.shape}")
    num = np.asarray(cv2.subtract(a, b, dtype=cv2.CV_32F), np.float32)
    den = np.asarray(cv2.add(a, b, dtype=cv2.CV_32F), np.float32)
    # Where a + b == 0 the numerator is 0 too, so dividing by 1 yields the defined 0.0.
    np.maximum(den, np.float32(1.0), out=den)
    out: FloatMap = np.asarray(cv2.divide(num, den), np.float32).reshape(a.shape)
    return out


def index_map(frame: U8, index: Index = "gndvi", *, order: ChannelOrder = "bgr") -> FloatMap:
    """(H, W) float32 in [-1, 1] map of ``index`` for a (H, W, 3|4) uint8 frame."""
    nir, vis = _channels(index, order)
    f = check_frame(frame)
    return normalized_difference(f[:, :, nir], f[:, :, vis])


def scaled_index(values: FloatMap) -> U8:
    """(H, W) uint8: ``(x - lo) / (hi - lo) * 255`` truncated, ``lo = min(0, min x)``,
    ``hi = max(0, max x)`` (the planthealth scaling); all zeros when the map is constant 0."""
    if values.size == 0:
        raise ValueError("cannot scale an empty map")
    lo = min(0.0, float(values.min()))
    hi = max(0.0, float(values.max()))
    if hi <= lo:
        return np.zeros(values.shape, dtype=np.uint8)
    v32 = values.astype(np.float32, copy=False)
    scaled = (v32 - np.float32(lo)) / np.float32(hi - lo) * np.float32(255.0)
    out: U8 = np.clip(scaled, 0.0, 255.0).astype(np.uint8)
    return out


def otsu_threshold(image: U8) -> int:
    """Otsu's threshold t of a uint8 image: maximises the between-class variance of the
    split ``<= t`` / ``> t`` (the first maximum); 0 for a constant image."""
    image = check_band(image, "image")
    hist = np.bincount(image.ravel(), minlength=256).astype(np.float64)
    levels = np.arange(256, dtype=np.float64)
    w0 = np.cumsum(hist)
    w1 = w0[-1] - w0
    s0 = np.cumsum(hist * levels)
    with np.errstate(divide="ignore", invalid="ignore"):
        m0 = s0 / w0
        m1 = (s0[-1] - s0) / w1
        between = w0 * w1 * (m0 - m1) ** 2
    between[~np.isfinite(between)] = 0.0
    return int(np.argmax(between))


def vegetation_bitmap(scaled: U8) -> tuple[U8, int]:
    """(H, W) uint8 in {0, 255}: planthealth's vegetation mask ``scaled >= t`` and ``t``.

    Faithful to that project, the level t itself (the top of Otsu's background class) counts
    as vegetation; for a two-level image this makes t the lower level and everything
    vegetation. Use ``scaled > t`` for the textbook split."""
    t = otsu_threshold(scaled)
    return np.where(scaled >= t, np.uint8(255), np.uint8(0)).astype(np.uint8), t


def baseline_gndvi_mean(frame: U8) -> float:
    """Straightforward numpy float64 GNDVI mean of a BGR frame: the benchmark's baseline."""
    f = check_frame(frame)
    nir = f[:, :, 2].astype(np.float64)
    green = f[:, :, 1].astype(np.float64)
    den = nir + green
    valid = den > 0
    if not valid.any():
        return 0.0
    return float(((nir - green)[valid] / den[valid]).mean())
