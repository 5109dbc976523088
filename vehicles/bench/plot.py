"""The latency figure (the thesis' Fig. 39): latency against the number of agents.

Drawn with OpenCV (already a dependency) on a log-scale latency axis, so the fabric's
sub-millisecond figures and the thesis' 237.82 ms fit on one chart.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:
    from vehicles.bench.stats import Row

W, H = 960, 600
LEFT, RIGHT, TOP, BOTTOM = 90, 230, 50, 70
FONT = cv2.FONT_HERSHEY_SIMPLEX
BLACK, GREY = (0, 0, 0), (200, 200, 200)
Series = tuple[str, tuple[int, int, int], list[tuple[int, float]]]
Scale = Callable[[float], int]


def _axes(counts: Sequence[int], lo: float, hi: float) -> tuple[Scale, Scale]:
    span_x = max(counts[-1] - counts[0], 1)

    def x_of(n: float) -> int:
        return int(LEFT + (n - counts[0]) / span_x * (W - LEFT - RIGHT))

    def y_of(ms: float) -> int:
        frac = (math.log10(max(ms, lo)) - math.log10(lo)) / (math.log10(hi) - math.log10(lo))
        return int(H - BOTTOM - frac * (H - TOP - BOTTOM))

    return x_of, y_of


def latency_figure(rows: Sequence[Row], path: str, thesis_mean_ms: float) -> None:
    counts = [r.agents for r in rows]
    series: list[Series] = [
        ("zenoh floor mean", (160, 160, 160), [(r.agents, r.floor.mean) for r in rows]),
        ("executed mean", (200, 90, 0), [(r.agents, r.executed.mean) for r in rows]),
        ("executed p99", (240, 170, 90), [(r.agents, r.executed.p99) for r in rows]),
        ("acked mean", (0, 140, 0), [(r.agents, r.acked.mean) for r in rows]),
    ]
    if rows and rows[0].thesis:
        series.append(("thesis-tcp executed mean", (0, 0, 200),
                       [(r.agents, r.thesis["executed"].mean) for r in rows]))  # fmt: skip
    values = [v for _, _, pts in series for _, v in pts if v > 0 and not math.isnan(v)]
    lo = 10 ** math.floor(math.log10(min(values, default=0.1)))
    hi = 10 ** math.ceil(math.log10(max(thesis_mean_ms, *values)))
    x_of, y_of = _axes(counts, lo, hi)
    img = np.full((H, W, 3), 255, np.uint8)
    _grid(img, counts, lo, hi, x_of, y_of)
    y_thesis = y_of(thesis_mean_ms)
    cv2.line(img, (LEFT, y_thesis), (W - RIGHT, y_thesis), (0, 0, 120), 1, cv2.LINE_AA)
    cv2.putText(img, f"thesis, RPi 3: {thesis_mean_ms} ms", (LEFT + 8, y_thesis - 6), FONT,
                0.45, (0, 0, 120), 1, cv2.LINE_AA)  # fmt: skip
    for i, (label, colour, pts) in enumerate(series):
        xy = [(x_of(n), y_of(v)) for n, v in pts if not math.isnan(v)]
        for a, b in itertools.pairwise(xy):
            cv2.line(img, a, b, colour, 2, cv2.LINE_AA)
        for p in xy:
            cv2.circle(img, p, 3, colour, -1, cv2.LINE_AA)
        y = TOP + 20 + 22 * i
        cv2.line(img, (W - RIGHT + 15, y - 4), (W - RIGHT + 40, y - 4), colour, 2)
        cv2.putText(img, label, (W - RIGHT + 46, y), FONT, 0.42, BLACK, 1, cv2.LINE_AA)
    cv2.putText(img, "publish -> executed latency vs concurrent agents (log scale)",
                (LEFT, 30), FONT, 0.6, BLACK, 1, cv2.LINE_AA)  # fmt: skip
    cv2.putText(img, "agents", ((W - RIGHT + LEFT) // 2 - 25, H - 25), FONT, 0.5, BLACK, 1)
    cv2.putText(img, "ms", (LEFT - 60, TOP - 14), FONT, 0.5, BLACK, 1)
    if not cv2.imwrite(path, img):
        raise OSError(f"cannot write {path}")


def _grid(
    img: np.ndarray, counts: Sequence[int], lo: float, hi: float, x_of: Scale, y_of: Scale
) -> None:
    decade = lo
    while decade <= hi * 1.001:
        y = y_of(decade)
        cv2.line(img, (LEFT, y), (W - RIGHT, y), GREY, 1)
        cv2.putText(img, f"{decade:g}", (LEFT - 60, y + 4), FONT, 0.45, BLACK, 1, cv2.LINE_AA)
        decade *= 10
    for n in counts:
        x = x_of(n)
        cv2.line(img, (x, H - BOTTOM), (x, H - BOTTOM + 5), BLACK, 1)
        cv2.putText(img, str(n), (x - 5, H - BOTTOM + 22), FONT, 0.45, BLACK, 1, cv2.LINE_AA)
    cv2.rectangle(img, (LEFT, TOP), (W - RIGHT, H - BOTTOM), BLACK, 1)
