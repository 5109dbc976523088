"""The fast NDVI paths equal a straightforward reference on the real NoIR images.

The reference is the plain one: per-pixel float64 indices with numpy, and the joint
histogram as ``np.bincount`` of ``256 a + b``. Each real image is taken at its own size and
scaled to 1080p (the size ``uav bench vision`` times), through every path: the 2D
histogram of a frame, the uint16-code histogram of two bands, and the small direct path.
Skips cleanly when ``../shared/data`` is absent.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from fieldgen import DATA

from agents.vision import ndvi

NIR = DATA / "nir"
IMAGES = [
    "astropi/photo_004.jpg",
    "astropi/cslab3ogel_Files_RawData_raw_image_200.jpeg",
    "infragram/blue-filtered-plant.jpeg",
    "planthealth/infrablue.png",
]
pytestmark = pytest.mark.skipif(not NIR.is_dir(), reason="shared NIR data absent")


Stats = tuple[float, int, int, float, float]  # mean, valid, zero, fraction, vegetation mean


def reference(a: np.ndarray, b: np.ndarray, threshold: float) -> Stats:
    fa, fb = a.astype(np.float64), b.astype(np.float64)
    den = fa + fb
    valid = den > 0
    n = int(valid.sum())
    if n == 0:
        return 0.0, 0, int(a.size), 0.0, 0.0
    v = (fa - fb)[valid] / den[valid]
    veg = v[v > threshold]
    return float(v.mean()), n, int(a.size) - n, len(veg) / n, float(veg.mean()) if len(veg) else 0.0


def assert_same(got: ndvi.IndexStats, want: Stats) -> None:
    mean, valid, zero, fraction, veg_mean = want
    assert (got.valid_pixels, got.zero_denominator_pixels) == (valid, zero)
    assert abs(got.mean - mean) <= 1e-12
    assert abs(got.vegetation_fraction - fraction) <= 1e-12
    assert abs(got.vegetation_mean - veg_mean) <= 1e-12


def frames(name: str) -> list[np.ndarray]:
    image = cv2.imread(str(NIR / name), cv2.IMREAD_COLOR)
    assert image is not None, name
    return [image, cv2.resize(image, (1920, 1080), interpolation=cv2.INTER_AREA)]


@pytest.mark.parametrize("name", IMAGES)
@pytest.mark.parametrize("index", ["gndvi", "infragram"])
def test_index_stats_equal_the_float64_reference(name: str, index: ndvi.Index) -> None:
    vis = 1 if index == "gndvi" else 0
    for frame in frames(name):
        for threshold in (0.2, -0.3, 0.55):
            want = reference(frame[:, :, 2], frame[:, :, vis], threshold)
            assert_same(ndvi.index_stats(frame, index, vegetation_threshold=threshold), want)


@pytest.mark.parametrize("name", IMAGES)
def test_two_band_histogram_and_stats_equal_the_reference(name: str) -> None:
    for frame in frames(name):
        nir, red = np.ascontiguousarray(frame[:, :, 2]), np.ascontiguousarray(frame[:, :, 1])
        counts = np.bincount((nir.astype(np.int64) * 256 + red).ravel(), minlength=65536)
        hist = ndvi.joint_histogram(nir, red)
        assert hist.shape == (256, 256)
        assert np.array_equal(hist.ravel(), counts.astype(np.float64))
        assert np.array_equal(ndvi.frame_histogram(frame), hist)  # the 2D path agrees
        assert_same(ndvi.ndvi_stats(nir, red), reference(nir, red, 0.2))


def test_the_code_histogram_of_a_crop_and_of_big_bands(tmp_path: Path) -> None:
    frame = frames(IMAGES[0])[0]
    crop = frame[100:1900, 50:2500]  # strided views: not contiguous rows
    nir, red = crop[:, :, 2], crop[:, :, 1]
    counts = np.bincount((nir.astype(np.int64) * 256 + red).ravel(), minlength=65536)
    assert np.array_equal(ndvi.joint_histogram(nir, red).ravel(), counts.astype(np.float64))
    # beyond one chunk (2**23 pixels): counts stay exact past float32's 2**24 per bin
    big = np.full((4200, 4100), 7, np.uint8)
    hist = ndvi.joint_histogram(big, np.full_like(big, 9))
    assert hist[7, 9] == 4200 * 4100
    assert hist.sum() == 4200 * 4100


def test_bgra_and_rgb_frames_take_the_same_paths_to_the_same_results() -> None:
    frame = frames(IMAGES[0])[1]  # 1080p: the uint16-code path
    want = reference(frame[:, :, 2], frame[:, :, 1], 0.2)
    bgra = cv2.cvtColor(frame, cv2.COLOR_BGR2BGRA)
    rgb = cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
    rgba = cv2.cvtColor(frame, cv2.COLOR_BGR2RGBA)
    assert_same(ndvi.index_stats(bgra), want)
    assert_same(ndvi.index_stats(rgb, order="rgb"), want)
    assert_same(ndvi.index_stats(rgba, order="rgb"), want)
    assert np.array_equal(ndvi.frame_histogram(rgb, order="rgb"), ndvi.frame_histogram(frame))
    flipped = frame[::-1, ::-1]  # negative strides: a view, not a copy
    assert_same(ndvi.index_stats(flipped), want)
