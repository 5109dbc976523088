"""Each crop row's own line: the periodic model's rows moved onto the plants they stand for.

Theory of operation
-------------------
The periodic model (``agents.vision.rowmodel``) puts row k at ``c(v) + k d(v)``: equal
spacing, which is what a pinhole camera without roll makes of parallel rows sown at one
spacing. Real rows are not that regular: sowing, a camera's roll, lens distortion and
terrain move single rows by up to a fifth of a spacing (CRDLD's labelled rows: adjacent
gaps at one image row differ by 10 % in the median image, by more than 20 % in one image
in seven). A detection is only useful within about a tenth of a spacing, so each reported
row is fitted on its own:

1. For every row k and every 4-row band, the band's vegetation profile is resampled in
   row units around the row's current position and demodulated with a Gaussian-windowed
   cosine/sine pair of one spacing's period (window sigma: half a spacing, so it sees
   this row and not its neighbours); the phase is the row's offset in that band, the
   magnitude its weight. One remap and two small products for all rows and bands.
2. Per row, the offsets (in spacings) are fitted by a robust weighted line in v
   (Tukey bisquare, two passes), so one weedy or empty band moves nothing, and clipped
   to ``MAX_SHIFT`` spacings: a row is moved towards its plants, never onto a neighbour.

The offset is fitted in spacings, not pixels: a constant offset in spacings is a straight
row through the same vanishing point at a slightly different angle, and its slope in v
lets a row's own vanishing point differ from the model's.
"""

from __future__ import annotations

from functools import cache

import cv2
import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]
INTP = npt.NDArray[np.intp]
SIGMA = 0.5  # demodulation window, in spacings
MAX_SHIFT = 0.35  # spacings a row may move from the periodic model
U_STEP = 1.0 / 16.0
ROBUST_PASSES = 2
PRESENT = 0.3  # a row with this share of the strongest row's vegetation is there


@cache
def _kernel() -> tuple[F32, F32, F32]:
    """Sample positions u (spacings) and the windowed cosine and sine over them."""
    u = np.arange(-3.0 * SIGMA, 3.0 * SIGMA + 1e-9, U_STEP)
    g = np.exp(-0.5 * (u / SIGMA) ** 2)
    return (
        u.astype(np.float32),
        (g * np.cos(2.0 * np.pi * u)).astype(np.float32),
        (g * np.sin(2.0 * np.pi * u)).astype(np.float32),
    )


@cache
def _design(n_bands: int, height: float, band_rows: int) -> F64:
    """(n, 2): 1 and the band centre's height in [-1, 1], the robust line's design."""
    v = np.arange(n_bands, dtype=np.float64) * band_rows + (band_rows - 1) / 2.0
    t = (v - height / 2.0) / (height / 2.0)
    return np.stack([np.ones_like(t), t], axis=1)


def _rows_index(n_bands: int, n: int) -> F32:
    return np.repeat(np.arange(n_bands, dtype=np.float32)[:, None], n, axis=1)


def refine(prof: F32, centre: F64, spacing: F64, ks: INTP, band_rows: int) -> tuple[F64, F64]:
    """Rows ``ks`` (offsets from the centre row), each fitted to its own plants: their x
    (K, n) float64 at the n band centres, in the profile's columns, and their presence
    (K, n) float64 in [0, 1]: the row's own demodulated vegetation over 0.3 of the band's
    strongest row's (``PRESENT``), capped at 1.

    A periodic model draws a row beside the last real one too; demodulated at the comb's
    period its phase points at the real neighbour one spacing away (phase cannot tell), but
    its magnitude is the neighbour's seen through the window's tail (e^-2 = 0.14 of it).

    ``prof`` (n, W) float32 mean-removed vegetation profiles; ``centre`` (n,) x of row 0 in
    columns; ``spacing`` (n,) > 0; ``ks`` (K,) int. Finite whatever the input."""
    n = prof.shape[0]
    u, cos, sin = _kernel()
    m = len(u)
    base = centre[None, :] + ks[:, None].astype(np.float64) * spacing[None, :]  # (K, n)
    mapx = base[:, :, None] + u[None, None, :].astype(np.float64) * spacing[None, :, None]
    mapx = np.ascontiguousarray(mapx.transpose(1, 0, 2).reshape(n, len(ks) * m), np.float32)
    rows = _rows_index(n, len(ks) * m)
    sampled = cv2.remap(prof, mapx, rows, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    q = np.asarray(sampled, np.float32).reshape(n * len(ks), m)
    re = (q @ cos).reshape(n, len(ks)).T.astype(np.float64)
    im = (q @ sin).reshape(n, len(ks)).T.astype(np.float64)
    offset = np.arctan2(im, re) * (0.5 / np.pi)  # (K, n) in spacings
    mag = np.hypot(re, im)
    weight = mag * spacing[None, :]  # wide near bands are surer
    lines = _robust_lines(offset, weight, _design(n, n * band_rows, band_rows))
    shift = np.clip(lines, -MAX_SHIFT, MAX_SHIFT)
    out: F64 = np.nan_to_num(base + shift * spacing[None, :], nan=0.0, posinf=0.0, neginf=0.0)
    strongest = mag.max(axis=0, initial=0.0)
    presence: F64 = np.minimum(mag / (PRESENT * strongest + 1e-12), 1.0)
    return out, np.nan_to_num(presence, nan=0.0)


def _robust_lines(y: F64, w: F64, design: F64) -> F64:
    """(K, n): per row, the Tukey-reweighted least-squares line of ``y`` (K, n) with
    weights ``w`` (K, n) >= 0 over the design (n, 2); 0 where a row has no weight."""
    ww = w
    fit = np.zeros_like(y)
    for _ in range(ROBUST_PASSES + 1):
        s0 = ww.sum(axis=1)
        s1 = ww @ design[:, 1]
        s2 = ww @ (design[:, 1] ** 2)
        r0 = (ww * y).sum(axis=1)
        r1 = (ww * y) @ design[:, 1]
        det = s0 * s2 - s1 * s1
        ok = det > 1e-9 * np.maximum(s0 * s0, 1e-300)
        slope = np.where(ok, (s0 * r1 - s1 * r0) / np.where(ok, det, 1.0), 0.0)
        mean = np.where(s0 > 0, r0 / np.where(s0 > 0, s0, 1.0), 0.0)
        inter = np.where(ok, (r0 - slope * s1) / np.where(s0 > 0, s0, 1.0), mean)
        fit = inter[:, None] + slope[:, None] * design[None, :, 1]
        res = np.abs(y - fit)
        # 5 weighted mean absolute residuals: about 4 sigmas, as 6 medians would be, without
        # a median per row
        scale = 5.0 * (ww * res).sum(axis=1) / np.maximum(ww.sum(axis=1), 1e-300) + 1e-6
        ww = w * np.square(np.clip(1.0 - np.square(res / scale[:, None]), 0.0, None))
    return fit
