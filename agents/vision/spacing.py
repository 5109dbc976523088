"""Row spacing along the image height: the global perspective search over band spectra,
and the robust fit of local spacings (a convex quadratic in v, else a line).

The search scores, for a grid of perspective models ``d(v) = d_bottom (r + (1 - r) v / H)``,
the harmonic sum ``S(f) + S(2f)/2 - S(f/2)`` of every coarse band's normalised spectrum at
the model's frequency ``f = 1 / d(v)``, over the bands where the model's spacing fits at
least ``MIN_PERIODS`` times across the image (a band with fewer periods cannot measure
one; the model's line carries the spacing there from the bands that can): the 2nd
harmonic rewards a real comb, the sub-harmonic penalty stops a comb from being read as its
double; and when the best model's half spacing scores at least ``FINER_COMB_SHARE`` of the
best, the finer comb wins (rows of alternating vigour otherwise read as double spacing).
The fit is described at ``fit``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import cv2
import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]
INTP = npt.NDArray[np.intp]
FFT_SIZE = 1024
FINER_COMB_SHARE = 0.8
# A band measures a period only if it holds this many of them: with fewer, the windowed
# spectrum's peak is too broad and leans on the low-frequency texture of soil and light
# (a forward camera's near rows are 1.5-2 spacings apart across the whole image). Mean
# CRBD training CRDA / CRDLD development score: 2.0 0.843 / 0.527, 2.25 0.843 / 0.536,
# 2.5 0.838 / 0.546, 3.0 0.829 / 0.556; 2.25 is the most that costs CRBD nothing.
MIN_PERIODS = 2.25
N_DBOT = 40
N_RATIO = 22
ITERATIONS = 3


@dataclass(frozen=True, slots=True)
class _Grid:
    hann: F32
    dbottom: F64  # (n,) candidate spacing at the bottom
    ratio: F64  # (n,) candidate top/bottom spacing ratio
    flat: INTP  # (15, n) nearest-bin flat indices into the coarse harmonic spectrum
    measurable: F32  # (15, n) 1 where the model's spacing fits MIN_PERIODS times in the band
    harmonic_idx: INTP  # (3, bins): 2nd harmonic and the two bins around the sub-harmonic
    harmonic_w: F32  # (3, bins): +0.5 (when inside), -0.5, -0.5


@cache
def _grid(
    min_spacing: float, max_spacing: float, centres: tuple[float, ...], height: float, width: int
) -> _Grid:
    n_coarse = len(centres)
    v = np.asarray(centres)
    dbot = np.exp(np.linspace(math.log(min_spacing), math.log(max_spacing), N_DBOT))
    db, rr = (a.ravel() for a in np.meshgrid(dbot, np.linspace(0.0, 1.05, N_RATIO), indexing="ij"))
    d = db[:, None] * (rr[:, None] + (1.0 - rr[:, None]) * v[None, :] / height)
    nbins = FFT_SIZE // 2
    pos = np.clip(np.rint(FFT_SIZE / np.maximum(d, 2.0)), 1, nbins - 1).astype(np.intp)
    bins = np.arange(nbins)
    return _Grid(
        hann=np.hanning(width).astype(np.float32),
        dbottom=db,
        ratio=rr,
        flat=np.ascontiguousarray((pos + np.arange(n_coarse)[None, :] * nbins).T),
        measurable=np.ascontiguousarray((d <= width / MIN_PERIODS).T.astype(np.float32)),
        harmonic_idx=np.stack([np.minimum(2 * bins, nbins - 1), bins // 2, (bins + 1) // 2]),
        harmonic_w=np.stack(
            [0.5 * (2 * bins < nbins), np.full(nbins, -0.5), np.full(nbins, -0.5)]
        ).astype(np.float32),
    )


def _magnitudes(coarse: F32) -> F32:
    """(15, 512) float32 |DFT| of the zero-padded rows, bins 0..511 (cv2's packed real DFT)."""
    buf = np.zeros((coarse.shape[0], FFT_SIZE), dtype=np.float32)
    buf[:, : coarse.shape[1]] = coarse
    packed = cv2.dft(buf, flags=cv2.DFT_ROWS)  # [Re0, Re1, Im1, Re2, Im2, ..., Re(N/2)]
    sq = packed * packed
    mag = np.empty((coarse.shape[0], FFT_SIZE // 2), dtype=np.float32)
    mag[:, 0] = sq[:, 0]
    mag[:, 1:] = sq[:, 1:-1:2] + sq[:, 2::2]
    out: F32 = np.sqrt(mag, out=mag)
    return out


def search(coarse: F32, band_centres: F64, min_spacing: float, max_spacing: float) -> F64:
    """Spacing at every band centre from the best perspective model of the coarse bands.

    ``coarse`` (m, W) float32: mean-removed profiles of m equal coarse bands covering a work
    image of height ``n * (band_centres[1] - band_centres[0])``; ``band_centres`` (n,) the
    rows where the spacing is wanted. Returns (n,) float64 >= 2.
    """
    height = float(len(band_centres) * (band_centres[1] - band_centres[0]))
    step = height / coarse.shape[0]
    centres = tuple((np.arange(coarse.shape[0]) * step + (step - 1.0) / 2.0).tolist())
    tab = _grid(min_spacing, max_spacing, centres, height, coarse.shape[1])
    spec = _magnitudes((coarse * tab.hann).astype(np.float32))
    spec /= spec.max(axis=1, keepdims=True) + np.float32(1e-9)
    harm = spec + np.einsum("bkn,kn->bn", spec.take(tab.harmonic_idx, axis=1), tab.harmonic_w)
    score = (harm.ravel().take(tab.flat) * tab.measurable).sum(axis=0)
    best = int(np.argmax(score))
    ratio = tab.dbottom / tab.dbottom[best]
    finer = np.where((ratio > 0.4) & (ratio < 0.6), score, -np.inf)
    alt = int(np.argmax(finer))
    if np.isfinite(finer[alt]) and finer[alt] >= FINER_COMB_SHARE * score[best]:
        best = alt
    db, r = float(tab.dbottom[best]), float(tab.ratio[best])
    out: F64 = db * (r + (1.0 - r) * band_centres / height)
    return np.maximum(out, 2.0)


def _powers(t: F64) -> F64:
    """(5, n): t**0..t**4."""
    return np.stack([np.ones_like(t), t, t * t, t**3, t**4])


def _solve3(s: list[float], r: list[float]) -> tuple[float, float, float] | None:
    """Solve the Hankel system [[s0 s1 s2] [s1 s2 s3] [s2 s3 s4]] c = r by Cramer's rule."""
    s0, s1, s2, s3, s4 = s
    c0 = s2 * s4 - s3 * s3
    c1 = s1 * s4 - s3 * s2
    c2 = s1 * s3 - s2 * s2
    det = s0 * c0 - s1 * c1 + s2 * c2
    if not abs(det) > 1e-12 * max(abs(s0), 1e-300) ** 3:
        return None
    a = (r[0] * c0 - s1 * (r[1] * s4 - s3 * r[2]) + s2 * (r[1] * s3 - s2 * r[2])) / det
    b = (s0 * (r[1] * s4 - s3 * r[2]) - r[0] * c1 + s2 * (s1 * r[2] - r[1] * s2)) / det
    c = (s0 * (s2 * r[2] - r[1] * s3) - s1 * (s1 * r[2] - r[1] * s2) + r[0] * c2) / det
    return a, b, c


def fit(y: F64, w: F64, fallback: F64, t: F64) -> F64:
    """Tukey-reweighted least-squares fit of local spacings ``y`` (n,) with weights ``w`` at
    heights ``t`` (n,) = v / H: a quadratic in v when it bends upwards (convex), else a
    line; ``fallback`` (n,) when the data cannot support either. Returns (n,) >= 2.

    A line is the spacing of equally spaced rows on flat ground seen by a pinhole camera
    without roll. Lens distortion and terrain bend it either way (the CRBD ground truth is
    convex in 35 of 56 images), but a concave fit is the dangerous one: with noisy bands near
    the horizon it collapses the spacing towards the top. On the 56 training images (mean
    CRDA, before the neighbours' positions were averaged in): line 0.828, free quadratic
    0.828, convex-or-line 0.836; as shipped, line only 0.838 against 0.842.
    """
    pw = _powers(t)
    ww = w
    model: F64 = fallback
    quadratic = True
    for _ in range(ITERATIONS):
        if np.count_nonzero(ww) < 4:
            return fallback
        sums = (pw @ ww).tolist()
        rhs = (pw[:3] @ (ww * y)).tolist()
        coef = _solve3(sums, rhs) if quadratic else None
        if coef is None or coef[2] < 0.0:
            quadratic = False  # once concave, a line for good
            coef = _solve2(sums[:3], rhs[:2])
            if coef is None:
                return fallback
        model = coef[0] + coef[1] * pw[1] + coef[2] * pw[2]
        ww = _tukey(y, model, ww, w)
    if not np.all(np.isfinite(model)):
        return fallback
    out: F64 = np.maximum(model, 2.0)
    return out


def _solve2(s: list[float], r: list[float]) -> tuple[float, float, float] | None:
    """The least-squares line from the moments ``s = (s0, s1, s2)``, ``r = (r0, r1)``."""
    s0, s1, s2 = s
    det = s0 * s2 - s1 * s1
    if not det > 1e-12 * s0 * s0:
        return None
    slope = (s0 * r[1] - s1 * r[0]) / det
    return (r[0] - slope * s1) / s0, slope, 0.0


def _tukey(y: F64, fit: F64, current: F64, base: F64) -> F64:
    """Bisquare weights for the relative residuals of ``fit`` (scale: 4 robust sigmas)."""
    res = np.abs(y - fit) / np.maximum(fit, 1.0)
    s = 1.4826 * _median(res[current > 0]) + 1e-3
    out: F64 = base * np.square(np.maximum(1.0 - np.square(res * (0.25 / s)), 0.0))
    return out


def _median(values: F64) -> float:
    """Median (upper for even counts) by partition: cheaper than np.median on tiny arrays."""
    k = len(values) // 2
    return float(np.partition(values, k)[k])
