"""The tracked centre row and the spacing along the image height: the comb followed band
by band, free to bend.

Theory of operation
-------------------
The spectral spacing search (``agents.vision.spacing``: perspective models scored over
coarse band spectra) gives a first spacing ``d(v)``; starting instead from the
vanishing-point comb's (``agents.vision.vanishing``) scores CRBD 0.827 against 0.843, since
the comb's spacing is a straight line in v and CRBD's lens bends it. Rows bend too: a field that
curves or slopes bends them most in the far field, where the ground per image row is
longest. The row nearest the image centre and the spacing are therefore followed band by
band (8 image rows) in the 320x240 work image:

1. Each band is resampled in row units ``u = (x - c) / d`` (the rows fall on integers) and
   demodulated with a Gaussian-windowed cosine/sine pair two spacings wide; the phase gives
   the sub-pixel offset of the comb tooth nearest ``c``, the magnitude its weight. The centre
   row is tracked from the strongest band outwards, then smoothed along v by a robust
   LOESS in log(v + 60), a span that shrinks towards the horizon as the ground does (weeds
   and gaps become outliers; curved rows stay curved).
2. Around the tracked row each band's local period is the peak of the demodulation over
   frequencies 0.7..1.4 (a window of 1.5 spacings); a robust weighted fit in v (a quadratic
   when convex, else a line; ``agents.vision.spacing``) gives ``d(v)``.
3. The centre row and both neighbours are demodulated with windows of one spacing centred
   on each and smoothed; the centre row is the result, and the neighbours' distance,
   averaged with ``d(v)``, is the final spacing.

Everything works on (30, <= 193) float32 arrays with precomputed kernels; the only Python
loop is the 30-step tracker on floats. CRBD's 56 training images: mean CRDA 0.843.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import cv2
import numpy as np
import numpy.typing as npt

from agents.vision import loess
from agents.vision import spacing as spacing_model

WIDTH = 320
HEIGHT = 240
BAND_ROWS = 8
N_BANDS = HEIGHT // BAND_ROWS
U_STEP = 1.0 / 16.0  # resampling step in spacings (1/8 aliases plant detail: -0.01 CRDA)
WIDE_SIGMA = 2.0  # first demodulation window, in spacings (1.5: -0.002 CRDA)
ROBUST_CENTRE = 1  # robust LOESS passes for the final centre row
VEG_FLOOR = 0.004  # mean |index| per cell below which a band shows no rows (soil: ~0.0003)
REFINE_FREQS = tuple(np.linspace(0.7, 1.4, 15).tolist())  # local period search, x 1/d
SPAN_PX = 40.0  # LOESS half-width at mid-height
HORIZON_PX = 60.0  # LOESS works in log(v + this): perspective scale
F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]
INTP = npt.NDArray[np.intp]
BAND_CENTRES: F64 = np.arange(N_BANDS, dtype=np.float64) * BAND_ROWS + (BAND_ROWS - 1) / 2.0


@dataclass(frozen=True, slots=True)
class _Kernel:
    u: F32  # (m,) sample positions in spacings
    both: F32  # (m, 2f): Gaussian x cosine (f columns), Gaussian x sine (f columns)
    cos: F32  # (m, f) contiguous copies of the two halves
    sin: F32
    window: F32  # (m,) the Gaussian
    nf: int


@cache
def _kernel(sigma: float, freqs: tuple[float, ...]) -> _Kernel:
    u = np.arange(-3.0 * sigma, 3.0 * sigma + 1e-9, U_STEP)
    g = np.exp(-0.5 * (u / sigma) ** 2)
    arg = 2.0 * np.pi * u[:, None] * np.asarray(freqs)[None, :]
    cos = (g[:, None] * np.cos(arg)).astype(np.float32)
    sin = (g[:, None] * np.sin(arg)).astype(np.float32)
    return _Kernel(
        u=u.astype(np.float32),
        both=np.ascontiguousarray(np.concatenate([cos, sin], axis=1)),
        cos=cos,
        sin=sin,
        window=g.astype(np.float32),
        nf=len(freqs),
    )


def _rectify(prof: F32, centre: F64, spacing: F64, u: F32) -> F32:
    """(30, len(u)) float32: bands sampled at x = 160 + centre + u * spacing (0 outside)."""
    c = (centre + WIDTH / 2.0).astype(np.float32)
    x = c[:, None] + u[None, :] * spacing.astype(np.float32)[:, None]
    out: F32 = np.asarray(
        cv2.remap(prof, x, _band_rows(len(u)), cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT),
        np.float32,
    )
    return out


@cache
def _band_rows(n: int) -> F32:
    return np.repeat(np.arange(N_BANDS, dtype=np.float32)[:, None], n, axis=1)


def _demodulate(prof: F32, centre: F64, spacing: F64, sigma: float) -> tuple[F64, F64]:
    """Per band: offset (in spacings) of the row nearest ``centre``, and its weight."""
    k = _kernel(sigma, (1.0,))
    q = _rectify(prof, centre, spacing, k.u)
    out = (q @ k.both).astype(np.float64)
    re, im = out[:, 0], out[:, 1]
    # Summing over x, not u, weighs a band by its spacing: wide, near rows are surer.
    return np.arctan2(im, re) * (0.5 / np.pi), np.hypot(re, im) * spacing


@cache
def _row_kernels(sigma: float) -> _Kernel:
    """Kernels for the rows at u = -1, 0, +1: Gaussian windows centred on each row times
    the comb's cosine and sine (their phase reads each row's own offset)."""
    u = np.arange(-1.0 - 3.0 * sigma, 1.0 + 3.0 * sigma + 1e-9, U_STEP)
    cols = []
    for shift in (-1.0, 0.0, 1.0):
        g = np.exp(-0.5 * ((u - shift) / sigma) ** 2)
        cols += [g * np.cos(2.0 * np.pi * u), g * np.sin(2.0 * np.pi * u)]
    both = np.stack(cols, axis=1).astype(np.float32)
    g0 = np.exp(-0.5 * (u / sigma) ** 2).astype(np.float32)
    return _Kernel(u.astype(np.float32), both, both[:, 2:3], both[:, 3:4], g0, 3)


def _demodulate_rows(prof: F32, centre: F64, spacing: F64) -> tuple[F64, F64, F64]:
    """Per band and for the rows at ``centre`` + (-1, 0, +1) spacings: offsets (30, 3) in
    spacings, weights (30, 3), and the centre row's coherence (30,)."""
    k = _row_kernels(1.0)
    q = _rectify(prof, centre, spacing, k.u)
    out = (q @ k.both).astype(np.float64)
    re, im = out[:, 0::2], out[:, 1::2]
    mag = np.hypot(re, im)
    coherence = _coherence(mag[:, 1], q, k.window)
    return np.arctan2(im, re) * (0.5 / np.pi), mag * spacing[:, None], coherence


def _coherence(mag: F64, q: F32, window: F32) -> F64:
    """Per band, the share of the windowed vegetation that the comb explains, in [0, 1].
    The vegetation is counted at least ``VEG_FLOOR`` per cell: a band of bare soil has
    index 0 but for sensor noise, and noise alone can look coherent."""
    floor = VEG_FLOOR * float(window.sum())
    out: F64 = np.minimum(mag / (_matvec(np.abs(q), window) + floor), 1.0)
    return out


def _matvec(a: F32, x: F32) -> F32:
    """``a @ x`` (BLAS only while small enough to stay on one thread, ``loess.BLAS_MAX``)."""
    if a.size <= loess.BLAS_MAX:
        small: F32 = a @ x
        return small
    out: F32 = np.einsum("ij,j->i", a, x)
    return out


def _track(offset: F64, spacing: F64, weight: F64) -> F64:
    """Per band, the comb tooth continuing the row found nearest x = 160 in the strongest
    band; weak bands (< 20 % of the strongest) do not steer the track."""
    off, d, w = offset.tolist(), spacing.tolist(), weight.tolist()
    start = int(np.argmax(weight))
    out = [0.0] * N_BANDS
    out[start] = off[start] - round(off[start] / d[start]) * d[start]
    gate = 0.2 * w[start]
    for step in (-1, 1):
        cur = out[start]
        for b in range(start + step, N_BANDS if step > 0 else -1, step):
            out[b] = off[b] + round((cur - off[b]) / d[b]) * d[b]
            if w[b] > gate:
                cur = out[b]
    return np.asarray(out)


def _refine_spacing(prof: F32, centre: F64, spacing: F64) -> tuple[F64, float]:
    """(30,) spacing from each band's local period around the centre row, fitted by a
    robust weighted convex quadratic or line in v (bands with more periods count more),
    and the periodicity: how much the comb's peak stands above the spectrum at 0.7 and 1.4
    times its frequency (about 1 for texture or blobs, 2-3 for clean rows)."""
    k = _kernel(1.5, REFINE_FREQS)
    q = _rectify(prof, centre, spacing, k.u)
    nf = k.nf
    # Two products (cosine, sine) of 30 x 145 x 29 each stay under OpenBLAS's threading
    # threshold (m n k <= 262,144): one thread, as the benchmark promises.
    mag = np.hypot(q @ k.cos, q @ k.sin).astype(np.float64)
    top = np.argmax(mag, axis=1)
    j = np.minimum(np.maximum(top, 1), nf - 2)  # np.clip costs ~10 us a call
    a, b, c = (mag.take(_flat_rows(nf) + j + o) for o in (-1, 0, 1))
    den = a - 2.0 * b + c
    shift = np.minimum(np.maximum(0.5 * (a - c) / np.where(den < -1e-12, den, -1e-12), -1.0), 1.0)
    step = (REFINE_FREQS[-1] - REFINE_FREQS[0]) / (nf - 1)
    local = spacing / (REFINE_FREQS[0] + (j + shift) * step)
    peak = mag.take(_flat_rows(nf) + top)
    coherence = peak / (_matvec(np.abs(q), k.window) + 1e-9)
    interior = (top > 0) & (top < nf - 1)
    w = coherence * (WIDTH / local) * interior
    contrast = np.minimum(peak * interior / (mag[:, 0] + mag[:, -1] + 1e-9), 3.0)
    strength = peak * spacing
    periodicity = float((contrast * strength).sum()) / (float(strength.sum()) + 1e-12)
    return spacing_model.fit(local, w, spacing, BAND_CENTRES / HEIGHT), periodicity


@cache
def _flat_rows(n: int) -> INTP:
    return np.arange(N_BANDS) * n


@cache
def _layout(span_px: float, horizon_px: float) -> loess.LoessLayout:
    """LOESS over log(v + horizon): the image-row extent of a stretch of ground shrinks
    towards the horizon, so the smoothing span does too (``span_px`` at mid-height)."""
    z = np.log(BAND_CENTRES + horizon_px)
    return loess.layout(tuple(z.tolist()), span_px / (HEIGHT / 2.0 + horizon_px))


def to_rows(values: F64) -> F64:
    """(240,) from (30,) band values: linear between band centres, extended linearly over
    the 3.5 rows beyond the first and last centres (one product with a cached matrix)."""
    out: F64 = interpolation() @ values  # (240, 30): 7,200 elements, one BLAS thread
    return out


@cache
def interpolation() -> F64:
    """(240, 30): row values from band values, as ``to_rows`` describes."""
    eye = np.eye(N_BANDS)
    rows = np.arange(HEIGHT, dtype=np.float64)
    m = np.stack([np.interp(rows, BAND_CENTRES, eye[j]) for j in range(N_BANDS)], axis=1)
    half = (BAND_ROWS - 1) / 2.0
    n = BAND_ROWS // 2
    top = (half - np.arange(n)) / BAND_ROWS  # rows above the first centre
    bottom = (np.arange(n) + 1.0 + half - n) / BAND_ROWS
    m[:n, 0] += top
    m[:n, 1] -= top
    m[-n:, -1] += bottom
    m[-n:, -2] -= bottom
    return m


@dataclass(frozen=True, slots=True)
class Centreline:
    """``centre`` (30,) float64: x of the tracked row at the band centres, relative to
    x = 160; ``spacing`` (30,) float64 >= 2; ``coherence`` (30,) float64 in [0, 1]: how
    cleanly each band shows the comb; ``periodicity`` >= 0 (``_refine_spacing``)."""

    centre: F64
    spacing: F64
    coherence: F64
    periodicity: float


def follow(prof: F32, spacing: F64) -> Centreline:
    """Track and refine the centre row of ``prof`` (30, 320) float32 (mean-removed
    vegetation bands) from the spacing ``spacing`` (30,) of a comb."""
    lay = _layout(SPAN_PX, HORIZON_PX)
    offset, weight = _demodulate(prof, np.zeros(N_BANDS), spacing, WIDE_SIGMA)
    centre = loess.smooth(lay, _track(offset * spacing, spacing, weight), weight, 0)
    spacing, periodicity = _refine_spacing(prof, centre, spacing)
    offset3, weight3, coherence = _demodulate_rows(prof, centre, spacing)
    row = loess.smooth(lay, centre + offset3[:, 1] * spacing, weight3[:, 1], ROBUST_CENTRE)
    # The neighbours' own positions measure the spacing independently of the spectral
    # peak; the two estimates are averaged (CRBD: 0.836 -> 0.842 mean CRDA).
    gap = (2.0 + offset3[:, 2] - offset3[:, 0]) * spacing
    gap = loess.smooth(lay, gap, np.minimum(weight3[:, 0], weight3[:, 2]), 0)
    spacing = np.maximum(0.5 * spacing + 0.25 * gap, 2.0)
    return Centreline(row, spacing, coherence, periodicity)
