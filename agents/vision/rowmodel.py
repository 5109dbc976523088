"""The default crop-row detector: a periodic row model fitted band by band in frequency.

Theory of operation
-------------------
Seen by a camera with no roll, parallel crop rows with a regular spacing cut every image
row v at regularly spaced points ``x_k(v) = c(v) + k * d(v)`` (parallel lines meet any
transversal parallel to the horizon at equal steps), with ``d(v)`` shrinking towards the
vanishing point; curved rows bend ``c(v)`` but keep the comb. That is the benchmark's own
ground-truth model, and this detector estimates exactly ``c(v)`` (a row near the image
centre) and ``d(v)`` (the spacing) for every image row:

1. Work at 320x240 (bigger frames are area-averaged down first; the geometry scales back):
   60 horizontal bands of 4 rows, each band's excess green ``2G - R - B`` (linear, so it
   commutes with the averaging) with its mean removed: ``P`` (60, 320) float32.
2. Spacing, globally: the Hann-windowed spectra of 15 coarse bands are scored with a
   harmonic sum (fundamental + half the 2nd harmonic - the sub-harmonic, so a comb is not
   mistaken for its double) against a grid of perspective models ``d(v)`` linear in v,
   ``d = d_bottom * (r + (1 - r) * v / 240)``; when the best model's half spacing scores
   nearly as well (a comb whose every other tooth is weaker), the finer comb wins.
3. Phase, band by band: each band is resampled in row units ``u = (x - c) / d`` (the rows
   fall on integers) and demodulated with a Gaussian-windowed cosine/sine pair; the phase
   gives the sub-pixel offset of the tooth nearest ``c``, the magnitude its weight. The
   centre row is tracked from the strongest band outwards, then smoothed along v by a
   LOESS in log(v + 60), i.e. with a span that shrinks towards the horizon as the ground
   does (weeds and gaps become outliers; curved rows stay curved).
4. Refinement: around the tracked row each band's local period is the peak of the
   demodulation over frequencies 0.7..1.4 (window of 1.5 spacings: 3-4 rows); a robust
   weighted fit in v (a quadratic when convex, else a line; bands with more periods
   across the image count more) gives ``d(v)`` (``agents.vision.spacing``). Then the centre row
   and both neighbours are demodulated with windows of one spacing centred on each and
   smoothed; the centre row is the result, and the neighbours' distance, averaged with
   the spectral ``d(v)``, is the final spacing.

After step 1 everything works on (60, <= 193) float32 arrays with precomputed kernels; the
only Python loop is the 60-step tracker on floats. No BLAS call is large enough for
OpenBLAS to start threads.

Measured on the 56 CRBD training images (mean CRDA; ``uav croprow crbd`` + ``score``):
0.842 as shipped (median 0.855, 68 % of images >= 0.8). Taking one idea out at a time:
no local spectral spacing refinement 0.801; plain spectrum instead of the harmonic score
0.772; no sub-harmonic penalty 0.832; no "finer comb" rule 0.829; spacing not averaged
with the neighbours' positions 0.836; spacing as a line only 0.838; LOESS in v instead of
log(v + 60) 0.835; no robust LOESS pass 0.838. Tracking from the bottom band instead of
the strongest changes nothing on CRBD (kept for frames whose bottom is bare). Mirrored
images 0.838, 40 % darker 0.841, 4x upscaled 0.842.

Ambiguities decided here: rows are expected within about +-60 degrees of the image's
vertical (the vehicle flies along them) with a spacing at the bottom of the work image of
12..240 px; row k lies exactly at ``c + k d`` (equal spacing), so rows far from the centre
inherit any error of ``d`` (each reported row is then fitted on its own,
``agents.vision.rowfit``).

Confidence is how much of the image the rows really show in: the mean share of the image
height over which the three best-shown rows have their own support (``SUPPORTED``),
mapped so that 0.2 of the height is 0 and 0.8 is 1. Periodicity alone (how far the comb's
spectral peak stands above its surroundings) said nothing on a forward camera, where the
near rows are 1.5-2 spacings apart across the image: below 0.1 on 79 % of CRDLD's images,
rows or not. Measured (``/work`` notes in docs/vision.md): crop frames 0.3-1 (CRDLD
median 0.2, CRBD 0.8), frames without rows (black, bare soil, tarmac, sky, a wall, a lawn,
noise, NoIR photos, defocused fields) below 0.1 in 97 %.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import cv2
import numpy as np
import numpy.typing as npt

from agents.vision import loess, rowfit
from agents.vision import spacing as spacing_model

WORK_WIDTH = 320
WORK_HEIGHT = 240
BAND_ROWS = 4
N_BANDS = WORK_HEIGHT // BAND_ROWS
COARSE = 4  # bands per coarse band for the global spacing search
KEEP = 0.75  # share of the work resolution the integer area-averaging may leave
U_STEP = 1.0 / 16.0  # resampling step in spacings (1/8 aliases plant detail: -0.01 CRDA)
WIDE_SIGMA = 2.0  # first demodulation window, in spacings (1.5: -0.002 CRDA)
ROBUST_CENTRE = 1  # robust LOESS passes for the final centre row
VEG_FLOOR = 0.004  # mean |index| per cell below which a band shows no rows (soil: ~0.0003)
REFINE_FREQS = tuple(np.linspace(0.7, 1.4, 15).tolist())  # local period search, x 1/d
F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]
INTP = npt.NDArray[np.intp]
BAND_CENTRES: F64 = np.arange(N_BANDS, dtype=np.float64) * BAND_ROWS + (BAND_ROWS - 1) / 2.0
_EXG = np.array([[-1.0, 2.0, -1.0]], dtype=np.float32)  # BGR or RGB: R and B weigh alike
_SUM = np.array([[1.0, 1.0, 1.0]], dtype=np.float32)
_DARK = np.float32(3.0 * BAND_ROWS * 4.0)  # a black cell's index is 0, not noise / noise


@dataclass(frozen=True, slots=True)
class SpectralParams:
    """Parameters of the default method (in 320x240 work pixels)."""

    smoothing_span_px: float = 40.0  # LOESS half-width at mid-height
    horizon_offset_px: float = 60.0  # LOESS works in log(v + this): perspective scale
    min_spacing_px: float = 12.0
    max_spacing_px: float = 240.0
    refinements: int = 1


MAX_ROWS = 12  # rows reported on each side of the tracked centre row
SUPPORTED = 0.4  # support at which a row really shows (bare soil: 0..0.3; crop: 0.5..0.7)
CONFIDENCE_ROWS = 3  # the best-shown rows the confidence looks at
CONFIDENCE_FLOOR = 0.2  # share of the height that counts as nothing (0.8 counts as all)


@dataclass(frozen=True, slots=True)
class RowModel:
    """Rows at ``x_k(v) = centre_x[v] + k * spacing[v]`` in 320x240 work coordinates.

    ``centre_x`` (240,) float64: x of the row tracked nearest the image centre, per image
    row; ``spacing`` (240,) float64 >= 1; ``band_coherence`` (60,) float64 in [0, 1], how
    cleanly each 4-row band shows the comb (final demodulation); ``confidence`` in [0, 1]:
    how much of the image the rows really show in (see the module's notes); ``periodicity``
    >= 0: how far the comb's spectral peak stands above the spectrum at 0.7 and 1.4 times
    its frequency (about 1 for texture or blobs, 2-3 for clean nadir rows).

    ``row_offsets`` (K,) intp: the rows reported around the centre row (0), left negative;
    ``row_x`` (K, 240) float64: each one's own x per image row, fitted to its plants
    (``agents.vision.rowfit``), where the periodic model would put it at ``centre_x + k *
    spacing``; ``row_support`` (K, 60) float64 in [0, 1]: per band, the comb's coherence
    times the row's own presence (a row the model draws beside the last real one, or over
    bare soil, has little).
    """

    centre_x: F64
    spacing: F64
    band_coherence: F64
    confidence: float
    periodicity: float
    row_offsets: INTP
    row_x: F64
    row_support: F64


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


def _work_image(img: npt.NDArray[np.uint8]) -> npt.NDArray[np.uint8]:
    """The frame at 320x240: area-averaged down by the largest integer factor common to
    both axes (OpenCV's area resize is fast only for equal integer factors: 512x512 by
    (1, 2) takes 1.3 ms, by (2, 2) 0.09 ms), then bilinearly the rest (a factor under 2
    either way; the 4-row bands average what it leaves), or bilinearly up."""
    h, w = img.shape[:2]
    if (h, w) == (WORK_HEIGHT, WORK_WIDTH):
        return img
    f = _common_divisor(w, h)
    if f > 1:
        img = np.asarray(cv2.resize(img, (w // f, h // f), interpolation=cv2.INTER_AREA), np.uint8)
    if img.shape[:2] == (WORK_HEIGHT, WORK_WIDTH):
        return img
    return np.asarray(
        cv2.resize(img, (WORK_WIDTH, WORK_HEIGHT), interpolation=cv2.INTER_LINEAR), np.uint8
    )


@cache
def _common_divisor(w: int, h: int) -> int:
    """The largest integer f dividing both w and h that keeps at least ``KEEP`` of the work
    resolution on each axis (1 if none)."""
    fits = [
        f
        for f in range(2, min(w, h) + 1)
        if w % f == 0 and h % f == 0 and w / f >= KEEP * WORK_WIDTH and h / f >= KEEP * WORK_HEIGHT
    ]
    return max(fits, default=1)


def band_profiles(frame: npt.NDArray[np.uint8]) -> F32:
    """(60, 320) float32: the mean-removed vegetation index of each 4x1 cell (4 image rows,
    one column) of the 320x240 view, the cell in [0, 2] before the mean is removed.

    The index is chromatic excess green ``(2G - R - B) / (R + G + B)`` clipped at 0: soil,
    stones, straw and shadow all count 0, and a plant counts by the share of the cell it
    covers whatever its brightness (sun, shade, flare, a darker camera). Plain excess green
    weighs a sunlit leaf several times a shaded one and lets bright soil pull a row's centre
    (CRDLD development images: mean 0.494 -> 0.505, the same on CRBD)."""
    img = np.ascontiguousarray(_work_image(frame[:, :, :3]))
    sums = img.reshape(N_BANDS, BAND_ROWS, WORK_WIDTH * 3).sum(axis=1, dtype=np.uint16)
    cells = sums.reshape(N_BANDS, WORK_WIDTH, 3)
    # uint16 in, uint16 out: a negative excess green saturates to 0, which is the clip
    exg = np.asarray(cv2.transform(cells, _EXG), np.float32)
    total = np.asarray(cv2.transform(cells, _SUM), np.float32)
    prof: F32 = exg / (total + _DARK)
    prof -= np.asarray(cv2.reduce(prof, 1, cv2.REDUCE_AVG), np.float32)
    return prof


def _rectify(prof: F32, centre: F64, spacing: F64, u: F32) -> F32:
    """(60, len(u)) float32: bands sampled at x = 160 + centre + u * spacing (0 outside)."""
    c = (centre + WORK_WIDTH / 2.0).astype(np.float32)
    x = c[:, None] + u[None, :] * spacing.astype(np.float32)[:, None]
    out: F32 = np.asarray(
        cv2.remap(prof, x, _band_rows(len(u)), cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT),
        np.float32,
    )
    return out


@cache
def _band_rows(n: int) -> F32:
    return np.repeat(np.arange(N_BANDS, dtype=np.float32)[:, None], n, axis=1)


def _demodulate(prof: F32, centre: F64, spacing: F64, sigma: float) -> tuple[F64, F64, F64]:
    """Per band: offset (in spacings) of the row nearest ``centre``, weight, coherence."""
    k = _kernel(sigma, (1.0,))
    q = _rectify(prof, centre, spacing, k.u)
    out = (q @ k.both).astype(np.float64)
    re, im = out[:, 0], out[:, 1]
    mag = np.hypot(re, im)
    coherence = _coherence(mag, q, k.window)
    # Summing over x, not u, weighs a band by its spacing: wide, near rows are surer.
    return np.arctan2(im, re) * (0.5 / np.pi), mag * spacing, coherence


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
    """Per band and for the rows at ``centre`` + (-1, 0, +1) spacings: offsets (60, 3) in
    spacings, weights (60, 3), and the centre row's coherence (60,)."""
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
    """``a @ x`` without BLAS (a multi-threaded gemv would break the one-thread contract)."""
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
    """(60,) spacing from each band's local period around the centre row, fitted by a
    robust weighted convex quadratic or line in v (bands with more periods count more),
    and the periodicity: how much the comb's peak stands above the spectrum at 0.7 and 1.4
    times its frequency (about 1 for texture or blobs, 2-3 for clean rows)."""
    k = _kernel(1.5, REFINE_FREQS)
    q = _rectify(prof, centre, spacing, k.u)
    nf = k.nf
    # Two products (cosine, sine) of 60 x 145 x 29 each stay under OpenBLAS's threading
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
    w = coherence * (WORK_WIDTH / local) * interior
    contrast = np.minimum(peak * interior / (mag[:, 0] + mag[:, -1] + 1e-9), 3.0)
    strength = peak * spacing
    periodicity = float((contrast * strength).sum()) / (float(strength.sum()) + 1e-12)
    return spacing_model.fit(local, w, spacing, BAND_CENTRES / WORK_HEIGHT), periodicity


@cache
def _flat_rows(n: int) -> INTP:
    return np.arange(N_BANDS) * n


@cache
def _layout(span_px: float, horizon_px: float) -> loess.LoessLayout:
    """LOESS over log(v + horizon): the image-row extent of a stretch of ground shrinks
    towards the horizon, so the smoothing span does too (``span_px`` at mid-height)."""
    z = np.log(BAND_CENTRES + horizon_px)
    return loess.layout(tuple(z.tolist()), span_px / (WORK_HEIGHT / 2.0 + horizon_px))


def _to_rows(values: F64) -> F64:
    """(240,) from (60,) band values: linear between band centres, extended linearly over
    the 1.5 rows beyond the first and last centres (one product with a cached matrix)."""
    out: F64 = np.einsum("ij,j->i", _interpolation(), values)
    return out


@cache
def _interpolation() -> F64:
    """(240, 60): row values from band values, as ``_to_rows`` describes."""
    eye = np.eye(N_BANDS)
    rows = np.arange(WORK_HEIGHT, dtype=np.float64)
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


def fit_rows(frame: npt.NDArray[np.uint8], params: SpectralParams | None = None) -> RowModel:
    """Fit the periodic row model to a (H, W, 3|4) uint8 colour frame of any size."""
    p = params or SpectralParams()
    prof = band_profiles(frame)
    lay = _layout(p.smoothing_span_px, p.horizon_offset_px)
    coarse = prof.reshape(N_BANDS // COARSE, COARSE, WORK_WIDTH).sum(axis=1)
    spacing = spacing_model.search(coarse, BAND_CENTRES, p.min_spacing_px, p.max_spacing_px)
    offset, weight, coherence = _demodulate(prof, np.zeros(N_BANDS), spacing, WIDE_SIGMA)
    centre = loess.smooth(lay, _track(offset * spacing, spacing, weight), weight, 0)
    periodicity = 0.0
    for _ in range(max(1, p.refinements)):
        spacing, periodicity = _refine_spacing(prof, centre, spacing)
        offset3, weight3, coherence = _demodulate_rows(prof, centre, spacing)
        robust = (0, ROBUST_CENTRE, 0)
        rows = [
            loess.smooth(lay, centre + (j + offset3[:, i]) * spacing, weight3[:, i], robust[i])
            for i, j in enumerate((-1, 0, 1))
        ]
        # The neighbours' own positions measure the spacing independently of the spectral
        # peak; the two estimates are averaged (CRBD: 0.836 -> 0.842 mean CRDA).
        spacing = np.maximum(0.5 * spacing + 0.25 * (rows[2] - rows[0]), 2.0)
        centre = rows[1]
    spacing_rows = np.maximum(_to_rows(spacing), 1.0)
    # Rows visible over a quarter of the height are visible somewhere below that quarter.
    k_max = min(int(WORK_WIDTH / float(spacing_rows[WORK_HEIGHT // 4])) + 1, MAX_ROWS)
    ks = np.arange(-k_max, k_max + 1)
    drawn = centre[None, :] + WORK_WIDTH / 2.0 + ks[:, None] * spacing[None, :]
    seen = ((drawn >= 0.0) & (drawn <= WORK_WIDTH - 1.0)).mean(axis=1) >= 0.2
    ks = ks[seen | (ks == 0)]  # rows out of view over most of the height are not reported
    own, presence = rowfit.refine(prof, centre + WORK_WIDTH / 2.0, spacing, ks, BAND_ROWS)
    support = coherence[None, :] * presence
    return RowModel(
        centre_x=_to_rows(centre) + WORK_WIDTH / 2.0,
        spacing=spacing_rows,
        band_coherence=coherence,
        confidence=_confidence(support, own),
        periodicity=periodicity,
        row_offsets=ks,
        row_x=own @ _interpolation().T,
        row_support=support,
    )


def _confidence(support: F64, x: F64) -> float:
    """From the rows' own support (K, 60) and x (K, 60) at the band centres: the mean share
    of the height where the three best-shown rows show inside the image, 0.2 -> 0, 0.8 -> 1."""
    inside = (x >= 0.0) & (x <= WORK_WIDTH - 1.0)
    shares = np.count_nonzero((support >= SUPPORTED) & inside, axis=1) / N_BANDS
    top = sorted(shares.tolist())[-CONFIDENCE_ROWS:]
    best = sum(top) / len(top) if top else 0.0
    return min(1.0, max(0.0, (best - CONFIDENCE_FLOOR) / (1.0 - 2.0 * CONFIDENCE_FLOOR)))
