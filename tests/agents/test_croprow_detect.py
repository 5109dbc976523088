"""Crop-row detection: synthetic fields with known rows, properties, bad input, CRBD."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fieldgen import DATA, Field, render
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agents.vision import croprow, hough
from agents.vision.frame import FrameError

CASES = {
    "vertical": Field(),
    "perspective": Field(centre_bottom=130, spacing_bottom=90, spacing_top=20, slope=0.2),
    "curved": Field(curvature=0.002, spacing_bottom=70, spacing_top=30),
    "slanted": Field(slope=0.35, spacing_bottom=60, spacing_top=60),
    "dense": Field(spacing_bottom=30, spacing_top=12, plant_share=0.3),
}


def _nearest_row_error(field: Field, x: float, y: float) -> float:
    return float(np.min(np.abs(field.rows_at(y) - x)))


@pytest.mark.parametrize("name", sorted(CASES))
def test_default_finds_known_rows(name: str) -> None:
    field = CASES[name]
    det = croprow.detect_rows(render(field))
    assert det.found
    assert det.model is not None
    for y in (20.0, 120.0, 220.0):
        row_x = det.model.centre_x[int(y)]
        assert _nearest_row_error(field, row_x, y) < 1.0
        true_d = float(field.spacing(np.array([y]))[0])
        assert det.model.spacing[int(y)] == pytest.approx(true_d, rel=0.03)
    # Every reported row lies on a true row (within 8 % of a spacing). A row is its own
    # straight line plus the rows' common bend: on a field that curves as strongly as
    # "curved" (the centre sweeps 115 px) the centre row and its neighbours stay within a
    # fifth of a spacing over the lower two thirds; the model's centre row above follows
    # the curve all the way.
    rows, top, share = det.rows, 0.0, 0.08
    if name == "curved":
        assert det.centre is not None
        rows, top, share = det.rows[det.centre - 1 : det.centre + 2], 80.0, 0.2
    for row in rows:
        for x, y in row.points[::5]:
            if y < top:
                continue
            d = float(field.spacing(np.array([y]))[0])
            assert _nearest_row_error(field, x, y) < max(2.0, share * d)


def test_centre_row_is_nearest_to_image_centre() -> None:
    field = Field(centre_bottom=110.0, spacing_bottom=80, spacing_top=80)  # rows at 30, 110, 190
    det = croprow.detect_rows(render(field))
    assert det.centre_row is not None
    assert det.centre_row.x_at(119.5) == pytest.approx(190.0, abs=1.0)  # |190-159.5| < |110-159.5|
    xs = [r.x_at(119.5) for r in det.rows]
    assert xs == sorted(xs)
    assert all(0.0 <= r.confidence <= 1.0 for r in det.rows)


def test_adjacent_rows_are_left_centre_right() -> None:
    field = CASES["perspective"]
    det = croprow.detect_rows(render(field))
    cols = croprow.adjacent_rows(det)
    assert cols.shape == (240, 3)
    assert np.isfinite(cols).all()
    assert (cols[:, 0] < cols[:, 1]).all()
    assert (cols[:, 1] < cols[:, 2]).all()
    for y in (10, 120, 230):
        for x in cols[y]:
            assert _nearest_row_error(field, float(x), float(y)) < 1.5


@pytest.mark.parametrize("size", [(640, 480), (1920, 1080), (133, 100)])
def test_geometry_scales_back_to_the_frame(size: tuple[int, int]) -> None:
    w, h = size
    field = Field(
        width=w, height=h, centre_bottom=w * 0.45, spacing_bottom=w / 4, spacing_top=w / 8
    )
    det = croprow.detect_rows(render(field, noise=3.0))
    assert det.found
    assert (det.width, det.height) == (w, h)
    row = det.centre_row
    assert row is not None
    for y in (h * 0.25, h * 0.5, h * 0.9):
        assert _nearest_row_error(field, row.x_at(y), y) < max(1.0, w / 320 * 1.5)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    centre=st.floats(100.0, 220.0),
    spacing=st.floats(35.0, 110.0),
    ratio=st.floats(0.3, 1.0),
    slope=st.floats(-0.3, 0.3),
    seed=st.integers(0, 1000),
)
def test_property_rows_recovered(
    centre: float, spacing: float, ratio: float, slope: float, seed: int
) -> None:
    field = Field(
        centre_bottom=centre, spacing_bottom=spacing, spacing_top=spacing * ratio, slope=slope
    )
    det = croprow.detect_rows(render(field, seed=seed))
    assert det.found
    assert det.model is not None
    assert np.isfinite(det.model.centre_x).all()
    assert np.isfinite(det.model.spacing).all()
    for y in (60.0, 200.0):
        d = float(field.spacing(np.array([y]))[0])
        assert _nearest_row_error(field, det.model.centre_x[int(y)], y) < 0.05 * d
        assert det.model.spacing[int(y)] == pytest.approx(d, rel=0.05)


def test_thesis_method_finds_the_rows() -> None:
    field = Field(spacing_bottom=80, spacing_top=80)
    det = croprow.detect_rows(render(field), "thesis")
    assert det.found
    assert det.lines
    # The author's coarse bins (20 px, 3 deg) and averaging merges put lines near rows only.
    assert min(_nearest_row_error(field, r.x_at(119.5), 119.5) for r in det.rows) < 20.0
    fine = hough.ThesisParams(rho_px=1.0, theta_deg=1.0, merge="strongest")
    det = croprow.detect_rows(render(field), "thesis", thesis=fine)
    xs = sorted(r.x_at(119.5) for r in det.rows)
    assert any(abs(x - 160.0) < 2.0 for x in xs)


@pytest.mark.parametrize(
    "frame",
    [
        np.zeros((240, 320, 3), np.uint8),
        np.full((240, 320, 3), 255, np.uint8),
        np.zeros((1, 1, 3), np.uint8),
        np.full((1, 1, 3), 200, np.uint8),
        np.dstack(
            [np.full((240, 320), 40), np.full((240, 320), 160), np.full((240, 320), 60)]
        ).astype(np.uint8),
        np.random.default_rng(1).integers(0, 256, (240, 320, 3), dtype=np.uint8),
    ],
    ids=["black", "saturated", "1x1-black", "1x1-grey", "uniform-green", "noise"],
)
@pytest.mark.parametrize("method", croprow.METHODS)
def test_legal_frames_without_rows(
    frame: np.ndarray, method: croprow.Method, request: pytest.FixtureRequest
) -> None:
    det = croprow.detect_rows(frame, method)
    cols = croprow.adjacent_rows(det)
    assert cols.shape == (frame.shape[0], 3)
    assert np.isfinite(cols).all()
    assert math.isfinite(det.confidence)
    if method == "thesis" and request.node.callspec.id.split("-", 1)[1] in (
        "uniform-green",
        "noise",
    ):
        # Faithful thesis behaviour: an all-foreground frame has one run per image row whose
        # midpoints form a vertical line; random foreground pixels collect 30 votes too.
        return
    assert det.rows == ()
    assert det.centre is None
    assert not det.found


def test_huge_and_bgra_frames() -> None:
    import cv2

    field = Field(centre_bottom=150, spacing_bottom=90, spacing_top=40)
    big = cv2.resize(render(field, noise=2.0), (4000, 3000), interpolation=cv2.INTER_LINEAR)
    det = croprow.detect_rows(big)
    assert det.found
    assert det.centre_row is not None
    x = det.centre_row.x_at(1500.0) / 12.5  # back to the 320 x 240 field
    assert _nearest_row_error(field, x, 1500.0 / 12.5) < 1.5
    bgra = np.dstack([render(Field()), np.full((240, 320), 255, np.uint8)])
    assert croprow.detect_rows(bgra).found


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros((0, 0, 3), np.uint8),
        np.zeros((240, 320), np.uint8),
        np.zeros((240, 320, 3), np.float32),
        np.zeros((240, 320, 2), np.uint8),
        [[1, 2, 3]],
        None,
    ],
    ids=["empty", "single-channel", "float", "two-channel", "list", "none"],
)
def test_wrong_kinds_raise_frame_error(bad: object) -> None:
    with pytest.raises(FrameError):
        croprow.detect_rows(bad)  # type: ignore[arg-type]
    assert issubclass(FrameError, ValueError)


def test_unknown_method() -> None:
    with pytest.raises(ValueError, match="unknown crop-row method"):
        croprow.detect_rows(render(Field()), "magic")  # type: ignore[arg-type]


@pytest.mark.skipif(not (DATA / "crbd-train").is_dir(), reason="shared CRBD data absent")
def test_crbd_images_give_rows() -> None:
    import cv2

    paths = sorted((DATA / "crbd-train" / "images").iterdir())
    found = [croprow.detect_rows(cv2.imread(str(p))).found for p in paths]
    # Two of the 56 (sparse seedlings in 001, big weeds in 137) fall below the default
    # confidence; the benchmark tool asks for a guess on every image regardless.
    assert sum(found) >= 0.9 * len(paths)
