"""A fast robust LOESS smoother for samples at fixed positions (the crop-row band centres).

Local linear (or quadratic) regression with a tricube kernel of half-width ``span`` and
per-sample weights; robustness by Tukey-bisquare reweighting of the residuals (Cleveland
1979). The kernel moments depend only on the sample positions, so they are built once per
layout, and every smoothing is two small matrix-vector products and a closed-form 2x2 (or
3x3) solve: no Python loop over samples. A tiny ridge on the slope (and curvature) makes the
fit degrade to a kernel-weighted mean where data is scarce; where no weight at all lies
within the span, values are interpolated from the neighbours, so the result is always finite.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]
_RIDGE = 1e-6


@dataclass(frozen=True, slots=True)
class LoessLayout:
    """Kernel moments for samples at ``x`` (n,), evaluated at ``x`` itself.

    ``moments`` (2 * degree + 1) * n rows: rows p*n..(p+1)*n hold ``K * t**p`` with
    ``t = (x_j - x_q) / span`` and K the tricube kernel.
    """

    x: F64
    span: float
    degree: int
    moments: F64
    n: int


@cache
def layout(x: tuple[float, ...], span: float, degree: int = 1) -> LoessLayout:
    """The layout for sample positions ``x`` (a tuple, for caching), half-width, degree."""
    if degree not in (1, 2):
        raise ValueError(f"LOESS degree must be 1 or 2, got {degree}")
    xs = np.asarray(x, dtype=np.float64)
    t = (xs[None, :] - xs[:, None]) / span
    kern = np.clip(1.0 - np.abs(t) ** 3, 0.0, None) ** 3
    moments = np.concatenate([kern * t**p for p in range(2 * degree + 1)], axis=0)
    return LoessLayout(x=xs, span=span, degree=degree, moments=moments, n=len(xs))


BLAS_MAX = 8192  # OpenBLAS runs a gemv on one thread up to about 9k elements


def _matvec(a: F64, x: F64) -> F64:
    """``a @ x``; without BLAS when it is large: a multi-threaded BLAS gemv would break the
    one-thread contract and stall on a busy machine (small ones: BLAS, 10x less overhead)."""
    if a.size <= BLAS_MAX:
        small: F64 = a @ x
        return small
    out: F64 = np.einsum("ij,j->i", a, x)
    return out


def _linear(lay: LoessLayout, y: F64, w: F64) -> tuple[F64, F64]:
    n = lay.n
    m = _matvec(lay.moments, w).reshape(3, n)
    r = _matvec(lay.moments[: 2 * n], w * y).reshape(2, n)
    m2 = m[2] + m[0] * _RIDGE
    det = m[0] * m2 - m[1] * m[1]
    return (r[0] * m2 - m[1] * r[1]) / np.maximum(det, 1e-300), m[0]


def _quadratic(lay: LoessLayout, y: F64, w: F64) -> tuple[F64, F64]:
    n = lay.n
    m = _matvec(lay.moments, w).reshape(5, n)
    r = _matvec(lay.moments[: 3 * n], w * y).reshape(3, n)
    scale = m[0] * _RIDGE
    a00, a01, a02 = m[0], m[1], m[2]
    a11, a12, a22 = m[2] + scale, m[3], m[4] + scale
    c0 = a11 * a22 - a12 * a12
    c1 = a01 * a22 - a12 * a02
    c2 = a01 * a12 - a11 * a02
    det = a00 * c0 - a01 * c1 + a02 * c2
    num = r[0] * c0 - a01 * (r[1] * a22 - a12 * r[2]) + a02 * (r[1] * a12 - a11 * r[2])
    return num / np.maximum(det, 1e-300), m[0]


def _fit(lay: LoessLayout, y: F64, w: F64) -> F64:
    fit, mass = (_linear if lay.degree == 1 else _quadratic)(lay, y, w)
    ok = mass > 1e-9 * max(float(mass.max()), 1e-300)
    if ok.all():
        return fit
    if not ok.any():
        total = float(w.sum())
        return np.full(lay.n, float((w * y).sum()) / total if total > 0 else 0.0)
    out: F64 = np.interp(lay.x, lay.x[ok], fit[ok])
    return out


def smooth(lay: LoessLayout, y: F64, w: F64, robust_iterations: int = 1) -> F64:
    """Robust LOESS of ``y`` (n,) with weights ``w`` (n,) >= 0 at the layout's positions:
    (n,) float64, finite."""
    ww = np.asarray(w, dtype=np.float64)
    yy = np.asarray(y, dtype=np.float64)
    fit = _fit(lay, yy, ww)
    for _ in range(robust_iterations):
        res = np.abs(yy - fit)
        used = res[ww > 0]
        if used.size == 0:
            break
        s = 6.0 * float(np.partition(used, used.size // 2)[used.size // 2]) + 1e-9
        ww = w * np.square(np.maximum(1.0 - np.square(res / s), 0.0))
        fit = _fit(lay, yy, ww)
    return fit
