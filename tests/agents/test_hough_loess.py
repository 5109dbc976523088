"""The thesis pipeline's pieces (run midpoints, line filter) and the LOESS smoother."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from agents.vision import hough, loess


def _naive_midpoints(mask: np.ndarray) -> np.ndarray:
    out = np.zeros(mask.shape, np.uint8)
    for y, row in enumerate(mask):
        x = 0
        while x < len(row):
            if row[x]:
                start = x
                while x < len(row) and row[x]:
                    x += 1
                out[y, (start + x - 1) // 2] = 255
            else:
                x += 1
    return out


@settings(max_examples=200, deadline=None)
@given(mask=hnp.arrays(np.bool_, st.tuples(st.integers(1, 12), st.integers(1, 40))))
def test_run_midpoints_match_a_naive_scan(mask: np.ndarray) -> None:
    assert np.array_equal(hough.run_midpoints(mask), _naive_midpoints(mask))


def test_excess_green_is_clamped() -> None:
    px = np.array([[[0, 255, 0], [255, 0, 255], [100, 120, 90]]], np.uint8)  # BGR
    assert hough.excess_green(px).tolist() == [[255, 0, 50]]


def test_line_filter_merges_crossing_and_close_lines() -> None:
    p = hough.ThesisParams()
    a = hough.Line(100.0, 140.0, 240)
    crossing = hough.Line(140.0, 100.0, 240)  # crosses a at mid-height
    close = hough.Line(110.0, 150.0, 240)  # parallel, 10 px away < d_max
    far = hough.Line(200.0, 240.0, 240)
    out = hough.filter_lines([a, crossing, close, far], 320, p)
    assert len(out) == 2
    assert out[0].members == 3
    assert out[0].x_top == pytest.approx((100 + 140 + 110) / 3)  # averaged
    strongest = hough.filter_lines(
        [a, crossing, close, far], 320, hough.ThesisParams(merge="strongest")
    )
    assert (strongest[0].x_top, strongest[0].x_bottom) == (100.0, 140.0)
    outside = hough.Line(400.0, -100.0, 240)  # meets a outside the image? no: inside
    assert len(hough.filter_lines([a, outside], 320, p)) == 1
    parallel_far = hough.Line(130.0, 170.0, 240)  # 30 px: kept apart
    assert len(hough.filter_lines([a, parallel_far], 320, p)) == 2


def test_hough_on_an_empty_image() -> None:
    assert hough.hough_lines(np.zeros((240, 320), np.uint8), hough.ThesisParams()) == []


X = np.arange(60, dtype=np.float64) * 4.0 + 1.5  # 60 bands of 4 rows
LAYOUT = loess.layout(tuple(X.tolist()), 40.0)


@pytest.mark.parametrize("degree", [1, 2])
def test_loess_reproduces_lines_and_rejects_outliers(degree: int) -> None:
    lay = loess.layout(tuple(X.tolist()), 40.0, degree)
    y = 3.0 + 0.5 * X
    assert np.allclose(loess.smooth(lay, y, np.ones_like(X), 0), y, atol=1e-3)  # tiny ridge
    noisy = y.copy()
    noisy[20] += 100.0
    fit = loess.smooth(lay, noisy, np.ones_like(X), 2)
    assert abs(fit[20] - y[20]) < 1.0


@settings(max_examples=100, deadline=None)
@given(
    y=hnp.arrays(np.float64, 60, elements=st.floats(-1e3, 1e3)),
    w=hnp.arrays(np.float64, 60, elements=st.floats(0.0, 1.0)),
)
def test_loess_is_always_finite(y: np.ndarray, w: np.ndarray) -> None:
    fit = loess.smooth(LAYOUT, y, w, 1)
    assert fit.shape == (60,)
    assert np.isfinite(fit).all()


def test_loess_bad_degree() -> None:
    with pytest.raises(ValueError, match="degree"):
        loess.layout((0.0, 1.0), 1.0, 3)
