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

1. For every row k and every pair of 4-row bands, the pair's vegetation profile is
   resampled in row units around the row's current position and demodulated with a
   Gaussian-windowed cosine/sine pair of one spacing's period (window sigma: half a
   spacing, so it sees this row and not its neighbours); the phase is the row's offset
   there, the magnitude its weight. One remap and one small product for all rows.
2. Per row, the offsets (in spacings) are fitted by a robust weighted line in v (one
   Tukey-bisquare reweighting), so one weedy or empty band moves little, and clipped to
   ``MAX_SHIFT`` spacings: a row is moved towards its plants, never onto a neighbour. The
   line is evaluated at every band.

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
ROBUST_PASSES = 1
PAIR = 2  # bands measured together
PRESENT = 0.3  # a row with this share of the strongest row's vegetation is there


@cache
def _kernel() -> tuple[F32, F32]:
    """Sample positions u (m,) in spacings, and (m, 2) the windowed cosine and sine."""
    u = np.arange(-3.0 * SIGMA, 3.0 * SIGMA + 1e-9, U_STEP)
    g = np.exp(-0.5 * (u / SIGMA) ** 2)
    both = np.stack([g * np.cos(2.0 * np.pi * u), g * np.sin(2.0 * np.pi * u)], axis=1)
    return u.astype(np.float32), np.ascontiguousarray(both, np.float32)


@cache
def _heights(n: int, height: float) -> F64:
    """(n,): the centres of n equal bands over ``height`` image rows, mapped to [-1, 1]."""
    step = height / n
    v = np.arange(n, dtype=np.float64) * step + (step - 1.0) / 2.0
    out: F64 = (v - height / 2.0) / (height / 2.0)
    return out


@cache
def _rows_index(n_bands: int, n: int) -> F32:
    return np.repeat(np.arange(n_bands, dtype=np.float32)[:, None], n, axis=1)


def refine(prof: F32, centre: F64, spacing: F64, ks: INTP, band_rows: int) -> tuple[F64, F64]:
    """Rows ``ks`` (offsets from the centre row), each fitted to its own plants: their x
    (K, n) float64 at the n band centres, in the profile's columns, and their presence
    (K, n) float64 in [0, 1]: the row's own demodulated vegetation over 0.3 of the band's
    strongest row's (``PRESENT``), capped at 1. Measured on pairs of bands (``PAIR``: a
    line per row needs no more, and it halves the work), evaluated at every band.

    A periodic model draws a row beside the last real one too; demodulated at the comb's
    period its phase points at the real neighbour one spacing away (phase cannot tell), but
    its magnitude is the neighbour's seen through the window's tail (e^-2 = 0.14 of it).

    ``prof`` (n, W) float32 mean-removed vegetation profiles, n even; ``centre`` (n,) x of
    row 0 in columns; ``spacing`` (n,) > 0; ``ks`` (K,) int. Finite for finite input."""
    n, k = prof.shape[0], len(ks)
    pairs = n // PAIR
    coarse = prof.reshape(pairs, PAIR, prof.shape[1]).sum(axis=1)
    c = centre.reshape(pairs, PAIR).mean(axis=1)
    d = spacing.reshape(pairs, PAIR).mean(axis=1)
    u, both = _kernel()
    m = len(u)
    base = c[None, :] + ks[:, None].astype(np.float64) * d[None, :]  # (K, pairs)
    at = base.T.astype(np.float32)[:, :, None] + d.astype(np.float32)[:, None, None] * u
    sampled = cv2.remap(coarse, at.reshape(pairs, k * m), _rows_index(pairs, k * m),
                        cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)  # fmt: skip
    z = (np.asarray(sampled, np.float32).reshape(pairs * k, m) @ both).astype(np.float64)
    re, im = z[:, 0].reshape(pairs, k).T, z[:, 1].reshape(pairs, k).T
    offset = np.arctan2(im, re) * (0.5 / np.pi)  # (K, pairs) in spacings
    mag = np.hypot(re, im)
    inter, slope = _robust_lines(offset, mag * d[None, :], _heights(pairs, n * band_rows))
    t = _heights(n, n * band_rows)
    shift = np.minimum(np.maximum(inter[:, None] + slope[:, None] * t, -MAX_SHIFT), MAX_SHIFT)
    out: F64 = centre[None, :] + (ks[:, None] + shift) * spacing[None, :]
    presence = np.minimum(mag / (PRESENT * mag.max(axis=0, initial=0.0) + 1e-12), 1.0)
    return out, np.repeat(presence, PAIR, axis=1)


def _robust_lines(y: F64, w: F64, t: F64) -> tuple[F64, F64]:
    """Per row, the Tukey-reweighted least-squares line ``inter + slope t`` of ``y`` (K, n)
    with weights ``w`` (K, n) >= 0 at heights ``t`` (n,): (K,) each; the weighted mean
    (slope 0) where a row's weight cannot fix a slope, 0 where it has none."""
    k = len(y)
    powers = np.stack([np.ones_like(t), t, t * t], axis=1)
    ww = w
    inter = slope = np.zeros(k)
    for i in range(ROBUST_PASSES + 1):
        mom = np.concatenate([ww, ww * y]) @ powers  # (2K, 3): sums of w t^p and w y t^p
        s0, s1, s2 = mom[:k, 0], mom[:k, 1], mom[:k, 2]
        r0, r1 = mom[k:, 0], mom[k:, 1]
        det = s0 * s2 - s1 * s1
        ok = det > 1e-9 * s0 * s0
        slope = np.where(ok, (s0 * r1 - s1 * r0) / np.where(ok, det, 1.0), 0.0)
        inter = (r0 - slope * s1) / np.maximum(s0, 1e-300)
        if i == ROBUST_PASSES:
            break
        res = np.abs(y - inter[:, None] - slope[:, None] * t)
        # 5 weighted mean absolute residuals: about 4 sigmas, as 6 medians would be, without
        # a median per row
        scale = 5.0 * np.einsum("kn,kn->k", ww, res) / np.maximum(s0, 1e-300) + 1e-6
        ww = w * np.square(np.maximum(1.0 - np.square(res / scale[:, None]), 0.0))
    return inter, slope
