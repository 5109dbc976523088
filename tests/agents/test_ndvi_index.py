"""NDVI indices: exactness against float64, known values, edge cases, the real samples."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from fieldgen import DATA
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from agents.vision import ndvi
from agents.vision.frame import FrameError

frames = hnp.arrays(
    np.uint8,
    st.tuples(st.integers(1, 24), st.integers(1, 24), st.sampled_from([3, 4])),
    elements=st.integers(0, 255),
)


def _reference(a: np.ndarray, b: np.ndarray, threshold: float) -> tuple[float, int, int, float]:
    fa, fb = a.astype(np.float64), b.astype(np.float64)
    den = fa + fb
    valid = den > 0
    if not valid.any():
        return 0.0, 0, int(a.size), 0.0
    v = (fa - fb)[valid] / den[valid]
    return float(v.mean()), int(valid.sum()), int((~valid).sum()), float((v > threshold).mean())


@settings(max_examples=150, deadline=None)
@given(frame=frames, index=st.sampled_from(["gndvi", "infragram"]))
def test_stats_match_float64_reference(frame: np.ndarray, index: ndvi.Index) -> None:
    other = 1 if index == "gndvi" else 0
    mean, valid, zero, veg = _reference(frame[:, :, 2], frame[:, :, other], 0.2)
    got = ndvi.index_stats(frame, index)
    assert abs(got.mean - mean) <= 1e-12
    assert (got.valid_pixels, got.zero_denominator_pixels) == (valid, zero)
    assert got.vegetation_fraction == pytest.approx(veg, abs=1e-12)
    assert -1.0 <= got.mean <= 1.0
    assert 0.0 <= got.vegetation_fraction <= 1.0
    # The histogram path (used for frames >= 65,536 pixels) agrees as well.
    hist = ndvi.stats_from_histogram(ndvi.frame_histogram(frame, index))
    assert abs(hist.mean - mean) <= 1e-12
    assert hist.valid_pixels == valid


@settings(max_examples=100, deadline=None)
@given(frame=frames)
def test_map_within_1e4_of_float64_and_bounded(frame: np.ndarray) -> None:
    m = ndvi.index_map(frame, "gndvi")
    r, g = frame[:, :, 2].astype(np.float64), frame[:, :, 1].astype(np.float64)
    den = r + g
    ref = np.where(den > 0, (r - g) / np.where(den > 0, den, 1), 0.0)
    assert m.dtype == np.float32
    assert m.shape == frame.shape[:2]
    assert np.abs(m - ref).max() <= 1e-4
    assert np.isfinite(m).all()
    assert (np.abs(m) <= 1.0).all()


def test_every_value_pair_within_1e4() -> None:
    a, b = np.meshgrid(np.arange(256, dtype=np.uint8), np.arange(256, dtype=np.uint8))
    got = ndvi.normalized_difference(a, b)
    fa, fb = a.astype(np.float64), b.astype(np.float64)
    ref = np.where(fa + fb > 0, (fa - fb) / np.maximum(fa + fb, 1), 0.0)
    assert np.abs(got - ref).max() < 1e-6


def test_known_value_and_channel_order() -> None:
    frame = np.zeros((300, 300, 3), np.uint8)  # 90,000 px: the histogram path
    frame[:, :, 2] = 200  # red = NIR
    frame[:, :, 1] = 100
    frame[:, :, 0] = 50
    assert ndvi.index_stats(frame, "gndvi").mean == pytest.approx(1 / 3, abs=1e-12)
    assert ndvi.index_stats(frame, "infragram").mean == pytest.approx(0.6, abs=1e-12)
    rgb = frame[:, :, ::-1].copy()
    assert ndvi.index_stats(rgb, "infragram", order="rgb").mean == pytest.approx(0.6, abs=1e-12)
    assert ndvi.index_stats(frame, "gndvi").vegetation_fraction == 1.0
    nir, red = frame[:, :, 2], frame[:, :, 0]
    assert ndvi.ndvi_stats(nir, red).mean == pytest.approx(0.6, abs=1e-12)


@pytest.mark.parametrize("size", [(1, 1), (240, 320), (600, 800)])
def test_black_and_saturated(size: tuple[int, int]) -> None:
    black = np.zeros((*size, 3), np.uint8)
    s = ndvi.index_stats(black)
    assert (s.mean, s.valid_pixels, s.zero_denominator_pixels) == (0.0, 0, size[0] * size[1])
    assert s.vegetation_fraction == 0.0
    assert not math.isnan(s.mean)
    assert (ndvi.index_map(black) == 0).all()
    white = np.full((*size, 4), 255, np.uint8)  # BGRA
    s = ndvi.index_stats(white)
    assert (s.mean, s.valid_pixels, s.zero_denominator_pixels) == (0.0, size[0] * size[1], 0)


def test_huge_frame_counts_stay_exact() -> None:
    # 4200 x 4100 = 17.2 M pixels in one histogram cell: beyond float32's exact 2**24.
    frame = np.empty((4200, 4100, 3), np.uint8)
    frame[...] = (0, 7, 9)
    s = ndvi.index_stats(frame)
    assert s.valid_pixels == 4200 * 4100
    assert s.mean == pytest.approx(2 / 16, abs=1e-12)


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros((0, 4, 3), np.uint8),
        np.zeros((4, 4), np.uint8),
        np.zeros((4, 4, 3), np.float64),
        np.zeros((4, 4, 5), np.uint8),
        "frame",
    ],
    ids=["empty", "single-channel", "float", "five-channel", "str"],
)
def test_wrong_kinds(bad: object) -> None:
    with pytest.raises(FrameError):
        ndvi.index_stats(bad)  # type: ignore[arg-type]
    with pytest.raises(FrameError):
        ndvi.index_map(bad)  # type: ignore[arg-type]


def test_wrong_arguments() -> None:
    frame = np.zeros((4, 4, 3), np.uint8)
    with pytest.raises(ValueError, match="separate bands"):
        ndvi.index_stats(frame, "ndvi")
    with pytest.raises(ValueError, match="order"):
        ndvi.index_stats(frame, order="hsv")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="shape"):
        ndvi.ndvi_stats(np.zeros((4, 4), np.uint8), np.zeros((4, 5), np.uint8))
    with pytest.raises(FrameError):
        ndvi.ndvi_stats(np.zeros((4, 4, 3), np.uint8), np.zeros((4, 4), np.uint8))


def test_otsu_and_scaling_edge_cases() -> None:
    assert ndvi.otsu_threshold(np.full((5, 5), 7, np.uint8)) == 0
    assert (ndvi.scaled_index(np.zeros((3, 3), np.float32)) == 0).all()
    two = np.array([[0, 0, 200, 200]], np.uint8)
    assert ndvi.otsu_threshold(two) == 0  # the first of the equal maxima
    bitmap, t = ndvi.vegetation_bitmap(two)
    assert t == 0
    assert bitmap.tolist() == [[255, 255, 255, 255]]
    three = np.array([[10, 10, 20, 200, 210]], np.uint8)
    assert ndvi.otsu_threshold(three) == 20
    assert ndvi.vegetation_bitmap(three)[0].tolist() == [[0, 0, 255, 255, 255]]


PLANTHEALTH = DATA / "nir" / "planthealth"


@pytest.mark.skipif(not PLANTHEALTH.is_dir(), reason="shared NIR data absent")
def test_reproduces_planthealth_outputs() -> None:
    image = cv2.imread(str(PLANTHEALTH / "infrablue.png"), cv2.IMREAD_UNCHANGED)
    ref_ndvi = cv2.imread(str(PLANTHEALTH / "ndvi.png"), cv2.IMREAD_GRAYSCALE)
    ref_bitmap = cv2.imread(str(PLANTHEALTH / "bitmap.png"), cv2.IMREAD_GRAYSCALE)
    scaled = ndvi.scaled_index(ndvi.index_map(image, "infragram"))
    assert np.array_equal(scaled, ref_ndvi)
    bitmap, threshold = ndvi.vegetation_bitmap(scaled)
    assert threshold == 179
    assert np.array_equal(bitmap, ref_bitmap)
    assert (bitmap > 0).mean() == pytest.approx(0.476, abs=5e-4)


ASTROPI = DATA / "nir" / "astropi"


@pytest.mark.skipif(not ASTROPI.is_dir(), reason="shared NIR data absent")
def test_near_black_astropi_zero_denominators() -> None:
    frame = cv2.imread(str(ASTROPI / "cslab3ogel_Files_RawData_raw_image_200.jpeg"))
    s = ndvi.index_stats(frame, "infragram")
    assert s.zero_denominator_pixels == 2_278_920  # the README's "2.28 M pixels"
    assert s.total_pixels == frame.shape[0] * frame.shape[1]
    mean, valid, zero, _ = _reference(frame[:, :, 2], frame[:, :, 0], 0.2)
    assert abs(s.mean - mean) < 1e-12
    assert (s.valid_pixels, s.zero_denominator_pixels) == (
        valid,
        zero,
    )


@pytest.mark.skipif(not ASTROPI.is_dir(), reason="shared NIR data absent")
def test_gndvi_equals_baseline_on_real_photo() -> None:
    frame = cv2.imread(str(ASTROPI / "photo_004.jpg"))
    assert ndvi.index_stats(frame).mean == pytest.approx(ndvi.baseline_gndvi_mean(frame), abs=1e-12)
