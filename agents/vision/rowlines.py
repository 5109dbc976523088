"""Each crop row's own straight line: the vanishing-point comb moved onto the plants.

Theory of operation
-------------------
The search (``agents.vision.vanishing``) gives a comb of straight rows through one
vanishing point, equally spaced. Real rows are not exactly that (sowing, a camera's roll,
lens distortion): in CRDLD's labels adjacent gaps at one image row differ by 10 % in the
median image. Each row is measured where its plants are:

1. Observation: around each row's current x in each 8-row band, the centroid of the
   vegetation index (chromatic excess green, not mean-removed) under a Gaussian window of
   ``SIGMA`` spacings (it sees this row, not its neighbours), and the window's mean
   vegetation (its *mass*). A centroid is biased towards the middle of a window that sees
   only soil or a cut-off row: bands where the window leaves the image do not count.
2. The comb again, by least squares: ``x = c0 + k d0 + t (c1 + k d1)`` is linear in its four
   numbers and is exactly a comb of straight rows meeting at one point (where
   ``d0 + t d1 = 0``); weights are the masses times the spacing (near bands are surer).
3. Each row alone, observed again around the refitted comb: a robust weighted line
   ``x = a + b t`` of its own centroids (Tukey-reweighted, so a weed patch or a gap moves
   it little). A row whose observations cannot fix a line keeps
   the comb's.

Measured on the development data (``uav croprow score``, mean score): CRDLD 0.684 with each
row on its own line (the search's comb alone 0.615, refitted in step 2 0.667). A quadratic
per row loses (CRDLD 0.65): the rows of a forward camera are straight, and a curve follows
leaves.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import cv2
import numpy as np
import numpy.typing as npt

from agents.vision import loess
from agents.vision.vanishing import HEIGHT, N_BANDS, WIDTH, XC, Comb, T  # the comb's bands

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
INTP = npt.NDArray[np.intp]
SIGMA = 0.2  # observation window, in spacings
STEP = 1.0 / 12.0
EDGE = 0.3  # a band counts when the row lies this many spacings inside the image
MIN_SPACING = 3.0  # px: nearer the vanishing point the rows merge
MIN_BANDS = 3  # a row is reported when it is inside the image over this many bands
MAX_ROWS = 12  # on each side of row 0
MAX_SHIFT = 0.35  # spacings a row may move from the comb
BEND_SPAN = 0.22  # LOESS half-width of the common bend, in log(v + 60) (40 px at mid-height)
BEND_NOISE = 1.0  # soft threshold of the bend, in its own scatter
BEND_SHARED = 0.7  # the rows' mean residual over their scatter below which there is none


@dataclass(frozen=True, slots=True)
class Lines:
    """Rows ``ks`` (K,) intp (0: the comb's row nearest the image centre, negative to the
    left), their x (K, 30) float64 at the band centres in work pixels, their window's mean
    vegetation index ``mass`` (K, 30) float64 >= 0 there; the refitted comb's row 0
    ``centre`` (30,) float64 and ``spacing`` (30,) float64 >= 1."""

    ks: INTP
    x: F64
    mass: F64
    centre: F64
    spacing: F64


@cache
def _window() -> tuple[F32, F32]:
    """Sample positions u (m,) in spacings and (m, 2): the normalised Gaussian and u times it
    (one product gives a window's mass and first moment)."""
    u = np.arange(-3.0 * SIGMA, 3.0 * SIGMA + 1e-9, STEP)
    g = np.exp(-0.5 * (u / SIGMA) ** 2)
    g /= g.sum()
    return u.astype(np.float32), np.stack([g, g * u], axis=1).astype(np.float32)


@cache
def _band_index(n: int) -> F32:
    return np.repeat(np.arange(N_BANDS, dtype=np.float32)[:, None], n, axis=1)


def _observe(veg: F32, x: F64, spacing: F64) -> tuple[F64, F64]:
    """Centroids (K, 30) and masses (K, 30) of the vegetation around lines at ``x``."""
    u, moments = _window()
    k, m = x.shape[0], len(u)
    at = x.T.astype(np.float32)[:, :, None] + (spacing.astype(np.float32)[:, None, None] * u)
    sampled = cv2.remap(veg, at.reshape(N_BANDS, k * m), _band_index(k * m), cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_CONSTANT)  # fmt: skip
    mom = (np.asarray(sampled, np.float32).reshape(N_BANDS * k, m) @ moments).astype(np.float64)
    mass = mom[:, 0].reshape(N_BANDS, k)
    shift = mom[:, 1].reshape(N_BANDS, k) / np.maximum(mass, 1e-12)
    return x + (shift * spacing[:, None]).T, mass.T


def masses(veg: F32, x: F64, spacing: F64) -> F64:
    """(K, 30) mean vegetation index of ``veg`` under the observation window around lines
    at ``x`` (K, 30) with ``spacing`` (30,)."""
    return _observe(veg, x, spacing)[1]


def _weights(x: F64, mass: F64, spacing: F64) -> F64:
    """Mass times spacing where the window lies inside the image, else 0."""
    margin = EDGE * spacing
    ok = (x >= margin) & (x <= WIDTH - 1.0 - margin) & (spacing > MIN_SPACING)
    out: F64 = np.where(ok, mass * spacing, 0.0)
    return out


def _tukey(res: F64, w: F64) -> F64:
    """Bisquare weights: the scale is 5 weighted mean absolute residuals (about 4 sigma)."""
    scale = 5.0 * float((w * res).sum()) / max(float(w.sum()), 1e-12) + 1e-6
    out: F64 = w * np.square(np.maximum(1.0 - np.square(res / scale), 0.0))
    return out


_POWERS = np.stack([np.ones_like(T), T, T * T], axis=1)  # (30, 3)
_PAIRS = np.array([(0, 0), (1, 0), (0, 1), (1, 1)])  # (k power, t power) of c0, d0, c1, d1
_NORMAL = (_PAIRS[:, :1] + _PAIRS[:, 0], _PAIRS[:, 1:] + _PAIRS[:, 1])  # s[k power, t power]
_RHS = (_PAIRS[:, 0], _PAIRS[:, 1])


def _solve_comb(obs: F64, w: F64, kp: F64) -> F64 | None:
    """The comb's (c0, d0, c1, d1) by weighted least squares; ``kp`` (3, K): k ** 0..2."""
    s = kp @ (w @ _POWERS)  # s[i, j] = sum w k^i t^j
    r = kp[:2] @ ((w * obs) @ _POWERS[:, :2])
    if not s[0, 0] > 0.0:
        return None
    ok, sol = cv2.solve(s[_NORMAL], r[_RHS][:, None], flags=cv2.DECOMP_LU)  # no linalg wrapper
    out: F64 = np.asarray(sol, np.float64).ravel()
    return out if ok and np.isfinite(out).all() else None


def _fit_comb(obs: F64, w: F64, ks: F64) -> tuple[F64, F64] | None:
    """The least-squares comb: (centre (30,), spacing (30,)) relative to ``XC``, or None
    when the weights cannot fix it. One pass: the rows' own robust lines come after it (a
    Tukey reweighting here changed the CRDLD development score by 0.0006 and cost a sixth
    of this module's time)."""
    coef = _solve_comb(obs, w, np.stack([np.ones_like(ks), ks, ks * ks]))
    if coef is None:
        return None
    return coef[0] + coef[2] * T, coef[1] + coef[3] * T


# The 2x2 normal equations of a weighted line, ``S = [[s0, s1], [s1, s2]]`` from
# ``s = (sum w, sum w t, sum w t^2)``: ``adj(S) = s @ _ADJ``.
_ADJ = np.array([[0, 0, 0, 1], [0, -1, -1, 0], [1, 0, 0, 0]], dtype=np.float64)


def _line_fit(obs: F64, w: F64, x: F64) -> F64:
    """Per row, the weighted line ``a + b t`` of ``obs`` at every band (``x`` where the
    weights cannot fix one)."""
    s = w @ _POWERS  # (K, 3): sum w, w t, w t^2
    r = (w * obs) @ _POWERS[:, :2]
    s0 = s[:, 0]
    det = s0 * s[:, 2] - np.square(s[:, 1])
    ok = det > 1e-6 * np.square(s0)
    adj = (s @ _ADJ).reshape(-1, 2, 2)
    coef = np.einsum("kij,kj->ki", adj, r) / np.where(ok, det, 1.0)[:, None]
    out: F64 = np.where(ok[:, None], coef @ _POWERS[:, :2].T, x)
    return out


@cache
def _layout() -> loess.LoessLayout:
    """LOESS over log(v + 60): a span that shrinks towards the horizon, as the ground does."""
    v = (T * HEIGHT + (HEIGHT - 1) / 2.0).tolist()
    return loess.layout(tuple(np.log(np.asarray(v) + 60.0).tolist()), BEND_SPAN)


def _bend(res: F64, w: F64) -> F64:
    """(30,) the rows' common bend: their weighted mean residual from their lines, band by
    band, smoothed (robust LOESS) and shrunk by its own scatter (soft threshold at
    ``BEND_NOISE`` times it), so that only a bend all rows share and the data carry
    survives: a field that curves, not the leaves of one plant."""
    total = w.sum(axis=0)
    weight = max(float(total.sum()), 1e-12)
    mean = (w * res).sum(axis=0) / np.maximum(total, 1e-12)
    # Not worth a smoothing when the rows' mean residual is mostly their own scatter, as
    # for straight rows (it falls with the square root of the number of rows).
    common = float(np.sqrt((total * mean * mean).sum() / weight))
    if not common > BEND_SHARED * float(np.sqrt((w * res * res).sum() / weight)):
        return np.zeros(N_BANDS)
    smooth = loess.smooth(_layout(), mean, total, 1)
    scatter = float(np.sqrt((total * (mean - smooth) ** 2).sum() / weight))
    out: F64 = np.sign(smooth) * np.maximum(np.abs(smooth) - BEND_NOISE * scatter, 0.0)
    return out


def _rows(comb: Comb, spacing: F64) -> tuple[F64, F64]:
    """The offsets (K,) of the comb's rows that are inside the image over ``MIN_BANDS``
    bands, and their x (K, 30)."""
    kmax = min(MAX_ROWS, int(np.ceil(1.5 * WIDTH / max(comb.spacing, 1.0))))
    ks = np.arange(-kmax, kmax + 1, dtype=np.float64)
    x = comb.rows_x(ks, T)
    inside = (x >= 0.0) & (x <= WIDTH - 1.0) & (spacing > MIN_SPACING)
    seen = inside.sum(axis=1) >= MIN_BANDS
    return ks[seen], x[seen]


def fit(veg: F32, comb: Comb) -> Lines:
    """Fit the rows of ``comb`` to ``veg`` (30, 320) float32 >= 0, the vegetation index of
    the work image's 8-row bands."""
    spacing = np.maximum(comb.spacing * (1.0 + comb.q * T), 1.0)
    ks, x = _rows(comb, spacing)
    if not len(ks):
        centre = comb.rows_x(np.zeros(1), T)[0]
        return Lines(np.zeros(0, np.intp), x, x.copy(), centre, spacing)
    obs, mass = _observe(veg, x, spacing)
    fitted = _fit_comb(obs - XC, _weights(x, mass, spacing), ks)
    if fitted is None:
        centre = comb.rows_x(np.zeros(1), T)[0]
    else:
        centre, spacing = XC + fitted[0], np.maximum(np.abs(fitted[1]), 1.0)
        x = centre[None, :] + ks[:, None] * spacing[None, :]
    obs, mass = _observe(veg, x, spacing)
    w = _weights(x, mass, spacing)
    line = _line_fit(obs, w, x)
    w = _tukey(np.abs(obs - line), w)
    line = _line_fit(obs, w, x)
    bend = _bend(obs - line, w)[None, :]
    # a row moves towards its plants, never onto a neighbour (rows do not cross)
    reach = MAX_SHIFT * spacing[None, :]
    x = np.minimum(np.maximum(line + bend, x + bend - reach), x + bend + reach)
    return Lines(ks.astype(np.intp), x, mass, centre, spacing)
