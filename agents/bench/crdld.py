"""The Crop Row Detection Lincoln Dataset (CRDLD): its labels and its CRDA-like score.

As defined in ../shared/data/README.md. The lower two thirds of the image (rows y >= H/3)
are scored. Each ground-truth row is one connected component of the thresholded label
(> 127) in that band, at least 20 image rows tall; its centre x* at image row y is the mean
x of its pixels there (rows where its run touches the image border are dropped). The local
spacing d at y is the mean gap to its neighbouring ground-truth rows, each neighbour
extended by its straight-line fit x = a + b y.

For each ground-truth row and each of its image rows, the nearest detected row at y scores
``max(0, 1 - ((x - x*) / (0.1 d))**2)`` (no detection at y scores 0); the image's score is
the mean over all (row, y) pairs. A ground-truth row is *found* when a detection lies
within d/2 on at least half its ys; *precision* counts the detected points at those ys
inside the rows' x extent +- d/2 that match a ground-truth row within d/2 one to one.

The same matching serves CRBD (``agents.bench.crbd``), whose ground truth is a comb.
Importing this module is cheap (numpy and OpenCV load inside the functions).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from collections.abc import Sequence

    import numpy as np
    import numpy.typing as npt

    F64 = npt.NDArray[np.float64]

SIGMA = 0.1
MIN_ROW_HEIGHT = 20
THRESHOLD = 127


class CrdldError(Exception):
    """A CRDLD file or folder that cannot be used; the CLI prints it as one line."""


@dataclass(frozen=True, slots=True)
class Truth:
    """Ground-truth rows, left to right: ``ys`` (n,) float64 image rows scored; ``x`` and
    ``d`` (R, n) float64 centre and local spacing, NaN where the row is not scored."""

    ys: F64
    x: F64
    d: F64


@dataclass(frozen=True, slots=True)
class ImageScore:
    """One image: ``score`` in [0, 1]; ``rows`` ground-truth rows and ``found`` of them;
    ``matched`` of ``considered`` detected points (the precision's parts)."""

    score: float
    rows: int
    found: int
    matched: int
    considered: int


def read_label(path: Path) -> Truth:
    """The ground-truth rows of one label image (``label/N.jpg``)."""
    import cv2  # noqa: PLC0415
    import numpy as np  # noqa: PLC0415

    label = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if label is None:
        raise CrdldError(f"cannot decode label {path}")
    return truth_from_label(np.asarray(label, np.uint8))


def truth_from_label(label: npt.NDArray[np.uint8]) -> Truth:
    """The ground-truth rows of a (H, W) uint8 label image (white lines on black)."""
    import cv2  # noqa: PLC0415
    import numpy as np  # noqa: PLC0415

    h, w = label.shape
    y0 = -(-h // 3)
    band = (label[y0:] > THRESHOLD).astype(np.uint8)
    count, comp = cv2.connectedComponents(band, connectivity=8)
    ys = np.arange(y0, h, dtype=np.float64)
    cols = np.arange(w, dtype=np.float64)
    centres = []
    for k in range(1, count):
        mask = comp == k
        present = np.flatnonzero(mask.any(axis=1))
        if present[-1] - present[0] + 1 < MIN_ROW_HEIGHT:
            continue
        n = mask.sum(axis=1)
        x = (mask * cols).sum(axis=1) / np.maximum(n, 1)
        x[(n == 0) | mask[:, 0] | mask[:, -1]] = np.nan
        if np.count_nonzero(np.isfinite(x)) >= 2:
            centres.append(x)
    if not centres:
        empty = np.zeros((0, len(ys)))
        return Truth(ys, empty, empty.copy())
    x = np.array(centres)
    lines = np.array([_line(ys, row) for row in x])  # (R, n) straight-line extensions
    order = np.argsort(lines[:, len(ys) // 2])
    x, lines = x[order], lines[order]
    d = np.full_like(x, np.nan)
    for i in range(len(x)):
        gaps = [np.abs(x[i] - lines[j]) for j in (i - 1, i + 1) if 0 <= j < len(x)]
        if gaps:
            d[i] = np.mean(gaps, axis=0)
    x[~np.isfinite(d)] = np.nan
    return Truth(ys, x, d)


def _line(ys: F64, x: F64) -> F64:
    """The least-squares line x = a + b y through a row's finite points, at every y."""
    import numpy as np  # noqa: PLC0415

    ok = np.isfinite(x)
    b, a = np.polyfit(ys[ok], x[ok], 1)
    out: F64 = a + b * ys
    return out


def rows_at(polylines: Sequence[F64], ys: F64) -> F64:
    """(D, n) float64: x of each detected row ((N, 2) points (x, y), y increasing) at ``ys``,
    NaN outside the row's extent."""
    import numpy as np  # noqa: PLC0415

    out = np.full((len(polylines), len(ys)), np.nan)
    for i, pts in enumerate(polylines):
        if len(pts) < 2:
            continue
        inside = (ys >= pts[0, 1]) & (ys <= pts[-1, 1])
        out[i, inside] = np.interp(ys[inside], pts[:, 1], pts[:, 0])
    return out


def score(truth: Truth, detected: F64) -> ImageScore:
    """Score detected rows (D, n) at ``truth.ys`` (``rows_at``) against the ground truth."""
    import numpy as np  # noqa: PLC0415

    x, d = truth.x, truth.d
    valid = np.isfinite(x)
    if not valid.any():
        return ImageScore(0.0, 0, 0, 0, 0)
    if detected.shape[0]:
        gap = np.abs(detected[None, :, :] - x[:, None, :])
        near = np.where(np.isfinite(gap), gap, np.inf).min(axis=1)
    else:
        near = np.full_like(x, np.inf)
    with np.errstate(invalid="ignore"):
        each = np.clip(1.0 - (near / (SIGMA * d)) ** 2, 0.0, None)
    value = float(np.where(valid, np.nan_to_num(each, nan=0.0), 0.0).sum() / valid.sum())
    counted = valid.sum(axis=1)
    hit = ((near <= d / 2.0) & valid).sum(axis=1)
    found = int(((hit >= 0.5 * counted) & (counted > 0)).sum())
    matched, considered = _precision(x, d, valid, detected)
    return ImageScore(value, int((counted > 0).sum()), found, matched, considered)


def _precision(x: F64, d: F64, valid: npt.NDArray[np.bool_], detected: F64) -> tuple[int, int]:
    """Detected points inside the rows' extent +- d/2, and those matched one to one (nearest
    pairs first) to a ground-truth row within d/2, summed over the image rows."""
    import numpy as np  # noqa: PLC0415

    matched = considered = 0
    for j in np.flatnonzero(valid.any(axis=0)).tolist():
        gx, gd = x[valid[:, j], j], d[valid[:, j], j]
        dx = detected[:, j]
        dx = dx[np.isfinite(dx)]
        dx = dx[(dx >= (gx - gd / 2.0).min()) & (dx <= (gx + gd / 2.0).max())]
        considered += len(dx)
        if not len(dx):
            continue
        dist = np.abs(dx[:, None] - gx[None, :])
        dist[dist > gd[None, :] / 2.0] = np.inf
        for _ in range(min(dist.shape)):
            a, b = np.unravel_index(int(np.argmin(dist)), dist.shape)
            if not np.isfinite(dist[a, b]):
                break
            matched += 1
            dist[a, :] = np.inf
            dist[:, b] = np.inf
    return matched, considered


def image_ids(root: Path) -> list[str]:
    """The image names (``N`` of ``image/N.jpg``) that have a label, in numeric order."""
    images, labels = root / "image", root / "label"
    if not images.is_dir() or not labels.is_dir():
        raise CrdldError(f"{root}: expected the folders image/ and label/")
    names = [p.stem for p in images.glob("*.jpg") if (labels / p.name).exists()]
    if not names:
        raise CrdldError(f"{root}: no image/N.jpg with a label/N.jpg")
    return sorted(names, key=lambda n: (len(n), n))
