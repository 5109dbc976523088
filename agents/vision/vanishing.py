"""Straight crop rows through one vanishing point: the default detector's global search.

Theory of operation
-------------------
Parallel, equally spaced rows on flat ground, seen by a pinhole camera without roll, are
straight image lines through one vanishing point, and they cut every image row at equal
steps that shrink linearly towards the horizon. In 320x240 work coordinates, with
``t = (v - 119.5) / 240`` (-0.5 at the top, +0.5 at the bottom) and ``xc = 159.5``::

    x_k(t) = xc + s t + (u0 + k D) (1 + q t)

``D`` is the spacing at mid-height, ``q`` the convergence (0: parallel rows, a nadir
camera; 2: the vanishing point at the top edge; the camera's tilt beta from nadir and
vertical field of view alpha give ``q = 2 tan(alpha / 2) tan(beta)``), ``s`` the slope of
the row through the image centre in pixels per image height, ``u0`` the offset of row 0.
This is the comb ``c(t) + k d(t)`` with ``c`` and ``d`` linear, so every row meets the others
where ``d`` vanishes.

The search finds the comb that best explains the vegetation of 30 bands of 8 work rows
(the chromatic excess green, mean removed, Tukey-windowed), in three steps:

1. Incoherent: for a grid of (q, D), each band's spectrum magnitude at the model's period
   ``d_b = D (1 + q t_b)`` plus half its 2nd harmonic minus the stronger of its two
   sub-harmonics (so a comb is not read as its own double or triple), summed over the
   bands where the period is measurable (4 to 160 px, and ``1 + q t_b >= 0.2``: near the
   vanishing point the rows merge). Scores are whitened by ``1 / D``: the spectrum of
   soil, light and canopy falls with frequency, and unweighted the widest comb wins.
2. Coherent, for the best ``TOP`` (q, D): the bands' complex responses summed with the
   phase each band's rows have for a slope ``s = sigma D`` (``exp(2 pi i sigma tau_b)``,
   ``tau_b = t_b / (1 + q t_b)``), over a grid of sigma; the fundamental plus half the 2nd
   harmonic. Straight rows add up only at their own slope: this is the matched filter of
   the whole row pattern, which stays sharp where a band alone holds less than two rows
   (a forward camera's near field).
3. A local refinement of (q, D, sigma) around the best; ``u0`` is the phase of the sum.

Measured on the development data (``uav croprow score``; the comb alone, before each row
is fitted to its plants): CRDLD 0.615 mean score. The sub-harmonic penalty belongs in
step 1 only: in step 2 it costs CRDLD 0.02.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import cv2
import numpy as np
import numpy.typing as npt

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
C64 = npt.NDArray[np.complex64]
INTP = npt.NDArray[np.intp]
WIDTH = 320
HEIGHT = 240
XC = (WIDTH - 1) / 2.0
N_BANDS = 30
BAND_ROWS = HEIGHT // N_BANDS
T: F64 = (np.arange(N_BANDS) * BAND_ROWS + (BAND_ROWS - 1) / 2.0 - (HEIGHT - 1) / 2.0) / HEIGHT
FFT_SIZE = 1024
N_BINS = FFT_SIZE // 4 + 2  # periods down to 4 px, and a zero bin for what is not measured
Q_MIN, Q_MAX, Q_STEP = -0.2, 3.2, 0.2  # convergence: slightly diverging .. beyond the top
D_MIN, D_MAX, N_D = 8.0, 320.0, 40  # spacing at mid-height, work pixels
SIGMA_MAX, SIGMA_STEP = 8.0, 0.2  # slope in spacings per image height (the row fit refines)
PERIOD_MIN, PERIOD_MAX = 4.0, WIDTH / 2.0  # measurable periods in a band (>= 2 per width)
A_MIN = 0.2  # bands nearer the vanishing point than this share of mid-height scale: merged
HARMONIC = 0.5  # weight of the 2nd harmonic
TOP = 8  # (q, D) kept from the incoherent grid for the coherent scan
WHITEN = 1.0  # scores times D ** -WHITEN


@dataclass(frozen=True, slots=True)
class Comb:
    """Straight rows ``x_k(t) = xc + slope t + (offset + k spacing) (1 + q t)`` in work
    pixels (see the module's notes); ``score`` >= 0: the coherent response per unit of
    vegetation (0 for a frame without any)."""

    q: float
    spacing: float
    slope: float
    offset: float
    score: float

    def rows_x(self, ks: F64, t: F64) -> F64:
        """(K, n) x of rows ``ks`` at heights ``t``."""
        a = 1.0 + self.q * t
        out: F64 = XC + self.slope * t + (self.offset + ks[:, None] * self.spacing) * a
        return out


def convergence(fov_deg: float, tilt_deg: float) -> float:
    """The convergence ``q`` of rows on flat ground for a camera tilted ``tilt_deg`` from
    nadir with vertical field of view ``fov_deg``: the horizon, where they meet, lies
    ``(H / 2) / (tan(alpha / 2) tan(beta))`` above the image centre."""
    return 2.0 * math.tan(math.radians(fov_deg) / 2.0) * math.tan(math.radians(tilt_deg))


@dataclass(frozen=True, slots=True)
class _Grid:
    """The search's tables for one range of convergences (built once, kept)."""

    qs: F64  # (nq,)
    ds: F64  # (nD,)
    # Linear interpolation between spectrum bins as a take and a weighted sum: flat
    # (band, bin) indices of the bins below and above each period (the zero bin if not
    # measurable) and their weights, (nq * nD, bands, 2)
    at: INTP  # (nq * nD, NB / 2, 2) each band pair's mean period, for the incoherent score
    wt: F32
    at12: INTP  # (nq * nD, 2, NB, 2) each band's period: the fundamental, the 2nd harmonic
    wt12: F32
    whiten: F64  # (nq * nD,) D ** -WHITEN
    # (nq, 2, NB, n): exp(2 pi i sigma tau_b) over the sigma grid, and its square (for the
    # 2nd harmonic)
    phases: C64


@cache
def _window() -> F32:
    """A Tukey window (flat middle half): a Hann window would hide a forward camera's
    outer rows, which are half the evidence when only three rows are in view."""
    x = np.linspace(0.0, 1.0, WIDTH)
    w = np.ones(WIDTH)
    edge = x < 0.25
    w[edge] = 0.5 * (1.0 + np.cos(4.0 * np.pi * (x[edge] - 0.25)))
    edge = x > 0.75
    w[edge] = 0.5 * (1.0 + np.cos(4.0 * np.pi * (x[edge] - 0.75)))
    return w.astype(np.float32)


@cache
def _sigmas() -> F64:
    n = round(2.0 * SIGMA_MAX / SIGMA_STEP)
    return np.linspace(-SIGMA_MAX, SIGMA_MAX, n + 1)


def _bins(periods: F64, m: float, bands: int = N_BANDS) -> tuple[INTP, F32]:
    """(..., bands, 2) flat (band, bin) indices of the bins below and above harmonic ``m`` of
    each band's period (bands last) and their interpolation weights; unmeasurable periods
    (and negative ones) point at the zero bin."""
    ok = (periods >= PERIOD_MIN) & (periods <= PERIOD_MAX)
    pos = np.where(ok, m * FFT_SIZE / np.where(ok, periods, 1.0), N_BINS - 1)
    pos = np.minimum(pos, N_BINS - 1)
    lo = np.minimum(pos.astype(np.intp), N_BINS - 2)
    frac = np.where(ok, pos - lo, 0.0)
    lo = np.where(ok, lo, N_BINS - 1) + np.arange(bands) * N_BINS
    at = np.stack([lo, np.where(ok, lo + 1, lo)], axis=-1)
    wt = np.stack([1.0 - frac, frac], axis=-1).astype(np.float32)
    return at, wt


def _periods(q: F64, d: F64) -> F64:
    """(n, NB) each band's period for combs (q, D) (n,), negative where the band is too
    near the vanishing point to measure (``A_MIN``)."""
    a = 1.0 + q[:, None] * T[None, :]
    out: F64 = np.where(a >= A_MIN, d[:, None] * a, -1.0)
    return out


@cache
def _grid(lo: float, hi: float) -> _Grid:
    n = max(1, round((hi - lo) / Q_STEP) + 1)
    qs = np.linspace(lo, hi, n) if n > 1 else np.array([0.5 * (lo + hi)])
    ds = np.geomspace(D_MIN, D_MAX, N_D)
    qq, dd = (g.ravel() for g in np.meshgrid(qs, ds, indexing="ij"))
    periods = _periods(qq, dd)
    # the incoherent score reads pairs of bands (the spectra's magnitudes, summed) at the
    # pair's mean period: half the work, the same ranking
    pair = np.where((periods[:, 0::2] > 0) & (periods[:, 1::2] > 0),
                    0.5 * (periods[:, 0::2] + periods[:, 1::2]), -1.0)  # fmt: skip
    at, wt = _bins(pair, 1.0, N_BANDS // 2)
    (at1, wt1), (at2, wt2) = _bins(periods, 1.0), _bins(periods, 2.0)
    tau = T[None, :] / np.maximum(1.0 + qs[:, None] * T[None, :], 1e-3)
    turn = 2j * np.pi * tau[:, None, :, None] * _sigmas()[None, None, None, :]
    phases = np.exp(np.array([1.0, 2.0])[None, :, None, None] * turn).astype(np.complex64)
    return _Grid(qs, ds, at, wt, np.stack([at1, at2], axis=1), np.stack([wt1, wt2], axis=1),
                 dd**-WHITEN, phases)  # fmt: skip


def _spectra(prof: F32) -> tuple[C64, float]:
    """The bands' spectra referred to the image centre (NB, N_BINS) complex64 (bin 0, the
    mean, and the last bin 0), and the total vegetation (sum of |profile| over the windowed
    bands)."""
    bands = prof * _window()
    buf = np.zeros((N_BANDS, FFT_SIZE), np.float32)
    buf[:, :WIDTH] = bands
    # the packed real transform: Re0, (Re_k, Im_k) for k = 1 .., so bins 1.. are complex pairs
    packed = np.asarray(cv2.dft(buf, flags=cv2.DFT_ROWS), np.float32)
    z = np.zeros((N_BANDS, N_BINS), np.complex64)
    # bin 0 stays 0, and the last bin is zeroed by the shift
    np.multiply(packed[:, 1 : 2 * N_BINS - 1].view(np.complex64), _centre_shift()[1:], out=z[:, 1:])
    return z, float(cv2.norm(bands, cv2.NORM_L1))


@cache
def _centre_shift() -> C64:
    """exp(+2 pi i f xc) (0 for the zero bin): phases from the image centre, not x = 0."""
    f = np.arange(N_BINS) / FFT_SIZE
    out: C64 = np.exp(2j * np.pi * f * XC).astype(np.complex64)
    out[-1] = 0.0
    return out


@cache
def _harmonics() -> tuple[INTP, INTP, INTP]:
    """Flat (band pair, bin) indices of each bin's 2nd harmonic and its two sub-harmonics
    (the zero bin beyond the range)."""
    bins = np.arange(N_BINS)
    double = np.where(2 * bins < N_BINS - 1, 2 * bins, N_BINS - 1)
    row = (np.arange(N_BANDS // 2) * N_BINS)[:, None]
    half, third = (np.rint(bins / m).astype(np.intp) for m in (2.0, 3.0))
    return row + double, row + half, row + third


def _incoherent(z: C64, grid: _Grid) -> F64:
    """(nq * nD,) the whitened harmonic score of every grid comb (see the module's notes)."""
    mag = np.abs(z)
    mag = mag[0::2] + mag[1::2]
    double, half, third = _harmonics()
    harm = mag + HARMONIC * mag.take(double) - np.maximum(mag.take(half), mag.take(third))
    score = np.einsum("ijk,ijk->i", harm.take(grid.at), grid.wt)
    out: F64 = score * grid.whiten
    return out


_HARMONIC_WEIGHTS = np.array([1.0, HARMONIC], dtype=np.float32)


def _scan(z: C64, grid: _Grid, top: INTP) -> tuple[int, int, float, complex]:
    """The coherent score over the sigma grid for the grid combs ``top``: the best one's
    index in ``top``, its sigma index, score and fundamental sum."""
    # each band's response at the comb's period and at its 2nd harmonic, (top, 2, NB)
    at = np.einsum("ihjk,ihjk->ihj", z.take(grid.at12[top]), grid.wt12[top])
    sums = np.matmul(at[:, :, None, :], grid.phases[top // len(grid.ds)])[:, :, 0, :]
    score = np.einsum("ihs,h->is", np.abs(sums), _HARMONIC_WEIGHTS) * grid.whiten[top][:, None]
    k, j = divmod(int(np.argmax(score)), score.shape[1])
    return k, j, float(score[k, j]), complex(sums[k, 0, j])


def search(prof: F32, q_range: tuple[float, float] | None = None) -> Comb:
    """The straight comb that best explains ``prof`` (30, 320) float32, the work image's
    mean-removed vegetation index in 8-row bands. ``q_range``: the convergences to search
    (from the camera's tilt and field of view when known; default -0.2 .. 3.2)."""
    lo, hi = q_range if q_range is not None else (Q_MIN, Q_MAX)
    lo, hi = max(min(lo, hi), Q_MIN), min(max(lo, hi), Q_MAX)
    grid = _grid(round(lo, 2), round(max(hi, lo), 2))
    z, total = _spectra(prof)
    if not total > 0.0:
        return Comb(float(grid.qs[len(grid.qs) // 2]), WIDTH / 4.0, 0.0, 0.0, 0.0)
    inc = _incoherent(z, grid)
    top = np.argpartition(inc, -TOP)[-TOP:] if len(inc) > TOP else np.arange(len(inc))
    k, j, score, s1 = _scan(z, grid, top)
    iq, idd = divmod(int(top[k]), len(grid.ds))
    d = float(grid.ds[idd])
    sigma = -SIGMA_MAX + SIGMA_STEP * j
    offset = -float(np.angle(s1)) / (2.0 * np.pi) * d
    return Comb(float(grid.qs[iq]), d, sigma * d, offset, score * d**WHITEN / total)
