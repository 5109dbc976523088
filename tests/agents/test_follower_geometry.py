"""Line follower: eqs. 19-24 against hand-computed values; the pinhole projection."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fieldgen import Field, render
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.vision import croprow, follower
from agents.vision.croprow import CropRow
from agents.vision.follower import Camera

THESIS_CAMERA = Camera(width_px=320, height_px=240, fov_deg=64.0, tilt_deg=15.0, altitude_m=2.0)


def test_thesis_equations_by_hand() -> None:
    # tan(47 deg) = 1.0723687, tan(17 deg) = 0.3057307 (tables)
    geo = follower.thesis_geometry(THESIS_CAMERA)
    assert geo.d_t == pytest.approx(2.1447374, abs=1e-6)  # (19) 2 * tan(15 + 32)
    assert geo.d_a == pytest.approx(-0.6114614, abs=1e-6)  # (20) 2 * tan(15 - 32)
    assert geo.d_y == pytest.approx(2.7561988, abs=1e-6)  # (21)
    assert geo.metres_per_px == pytest.approx(0.011484162, abs=1e-8)  # (22) d_y / 240
    assert geo.d_x == pytest.approx(3.6749317, abs=1e-6)  # (23) p * 320
    g = follower.thesis_gain(THESIS_CAMERA, row_x_px=200.0)  # (24) p * (160 - 200)
    assert g.lateral_offset_m == pytest.approx(0.45936648, abs=1e-7)
    assert g.gain_right_m == pytest.approx(0.45936648, abs=1e-7)
    assert g.gain_forward_m == pytest.approx(2.7561988, abs=1e-6)
    assert g.heading_error_deg == 0.0
    assert g.projection == "thesis"
    left = follower.thesis_gain(THESIS_CAMERA, row_x_px=100.0, reference_x_px=150.0)
    assert left.lateral_offset_m == pytest.approx(-50 * 0.011484162, abs=1e-7)


def test_thesis_equations_nadir_by_hand() -> None:
    cam = Camera(width_px=640, height_px=480, fov_deg=60.0, tilt_deg=0.0, altitude_m=10.0)
    geo = follower.thesis_geometry(cam)  # tan(30 deg) = 0.5773503
    assert geo.d_t == pytest.approx(5.773503, abs=1e-6)
    assert geo.d_a == pytest.approx(-5.773503, abs=1e-6)
    assert geo.d_y == pytest.approx(11.547005, abs=1e-6)
    assert geo.metres_per_px == pytest.approx(0.024056261, abs=1e-8)
    assert geo.d_x == pytest.approx(15.396007, abs=1e-5)


def test_projection_meets_the_thesis_at_the_edges() -> None:
    cam = THESIS_CAMERA
    geo = follower.thesis_geometry(cam)
    cu = cam.centre_px[0]
    # Image edges: v = -0.5 (top of the first row) and v = h - 0.5 (bottom of the last).
    pts = np.array([[cu, -0.5], [cu, cam.height_px - 0.5], [cu, cam.centre_px[1]]])
    ground, ok = follower.ground_points(cam, pts)
    assert ok.all()
    assert ground[0, 0] == pytest.approx(geo.d_t, abs=1e-9)
    assert ground[1, 0] == pytest.approx(geo.d_a, abs=1e-9)
    assert ground[2] == pytest.approx([2.0 * math.tan(math.radians(15.0)), 0.0], abs=1e-12)


def test_above_the_horizon_is_not_ground() -> None:
    cam = Camera(fov_deg=90.0, tilt_deg=60.0)  # the top of the image looks above the horizon
    _, ok = follower.ground_points(cam, np.array([[160.0, 0.0], [160.0, 239.0]]))
    assert ok.tolist() == [False, True]


def _image_of(cam: Camera, forward: np.ndarray, right: np.ndarray) -> np.ndarray:
    """The inverse projection, written independently: ground (forward, right) -> pixels."""
    b = math.radians(cam.tilt_deg)
    # camera axes in the body frame: x = right, y (image down) = -cos b F + sin b D,
    # z (optical) = sin b F + cos b D; the ground point relative to the camera: (F, R, dz).
    z = np.sin(b) * forward + np.cos(b) * cam.altitude_m
    y = -np.cos(b) * forward + np.sin(b) * cam.altitude_m
    cu, cv = cam.centre_px
    return np.stack([cu + cam.focal_px * right / z, cv + cam.focal_px * y / z], axis=1)


@settings(max_examples=200, deadline=None)
@given(
    tilt=st.floats(0.0, 40.0),
    fov=st.floats(30.0, 80.0),
    alt=st.floats(0.5, 30.0),
    u=st.floats(0.0, 319.0),
    v=st.floats(0.0, 239.0),
)
def test_property_projection_round_trip(
    tilt: float, fov: float, alt: float, u: float, v: float
) -> None:
    cam = Camera(fov_deg=fov, tilt_deg=tilt, altitude_m=alt)
    ground, ok = follower.ground_points(cam, np.array([[u, v]]))
    if not ok[0]:
        return
    back = _image_of(cam, ground[:, 0], ground[:, 1])
    assert back[0] == pytest.approx([u, v], abs=1e-6)


@settings(max_examples=100, deadline=None)
@given(
    lateral=st.floats(-1.5, 1.5),
    heading=st.floats(-30.0, 30.0),
    tilt=st.floats(0.0, 35.0),
    alt=st.floats(1.0, 10.0),
)
def test_property_pinhole_guidance_recovers_ground_line(
    lateral: float, heading: float, tilt: float, alt: float
) -> None:
    cam = Camera(fov_deg=60.0, tilt_deg=tilt, altitude_m=alt)
    psi = math.radians(heading)
    s = np.linspace(-5.0, 40.0, 400)  # along the row, from the perpendicular foot
    forward = -lateral * math.sin(psi) + s * math.cos(psi)
    right = lateral * math.cos(psi) + s * math.sin(psi)
    pix = _image_of(cam, forward, right)
    z = np.sin(math.radians(tilt)) * forward + np.cos(math.radians(tilt)) * alt
    inside = (z > 0) & (pix[:, 0] >= 0) & (pix[:, 0] <= 319) & (pix[:, 1] >= 0) & (pix[:, 1] <= 239)
    if inside.sum() < 10:
        return
    g = follower.pinhole_guidance(cam, CropRow(pix[inside], 1.0, 0))
    assert g is not None
    assert g.lateral_offset_m == pytest.approx(lateral, abs=1e-6)
    assert g.heading_error_deg == pytest.approx(heading, abs=1e-6)


@settings(max_examples=100, deadline=None)
@given(fov=st.floats(20.0, 100.0), alt=st.floats(0.5, 50.0), u=st.floats(0.0, 319.0))
def test_property_flat_equals_pinhole_at_nadir_centre_row(fov: float, alt: float, u: float) -> None:
    cam = Camera(fov_deg=fov, tilt_deg=0.0, altitude_m=alt)
    flat = follower.thesis_gain(cam, u, reference_x_px=cam.centre_px[0]).lateral_offset_m
    ground, _ = follower.ground_points(cam, np.array([[u, cam.centre_px[1]]]))
    assert flat == pytest.approx(ground[0, 1], rel=1e-9, abs=1e-12)


def test_flat_departure_at_the_thesis_set_up() -> None:
    """The docstring's table: 80 px right of centre, centre row, alpha 64, beta 15."""
    cam = THESIS_CAMERA
    u = cam.centre_px[0] + 80.0
    flat = follower.thesis_gain(cam, u, reference_x_px=cam.centre_px[0]).lateral_offset_m
    ground, _ = follower.ground_points(cam, np.array([[u, cam.centre_px[1]]]))
    assert flat / ground[0, 1] - 1.0 == pytest.approx(0.065, abs=0.001)


def test_follow_a_detected_row() -> None:
    frame = render(Field(centre_bottom=200.0, spacing_bottom=100.0, spacing_top=100.0))
    det = croprow.detect_rows(frame)
    pin = follower.follow(det, THESIS_CAMERA)
    flat = follower.follow(det, THESIS_CAMERA, "thesis")
    assert pin is not None
    assert flat is not None
    assert pin.lateral_offset_m > 0
    assert flat.lateral_offset_m > 0
    assert flat.lateral_offset_m == pytest.approx(40.0 * 0.011484162, abs=0.01)
    assert pin.confidence == det.centre_row.confidence  # type: ignore[union-attr]
    # A vertical image line off-centre is a ground line that diverges to the right.
    assert pin.heading_error_deg > 0


def test_follow_without_rows_and_bad_cameras() -> None:
    det = croprow.detect_rows(np.zeros((240, 320, 3), np.uint8))
    assert follower.follow(det, THESIS_CAMERA) is None
    det = croprow.detect_rows(render(Field()))
    with pytest.raises(ValueError, match="camera is"):
        follower.follow(det, Camera(width_px=640, height_px=480))
    for bad in ({"fov_deg": 0.0}, {"tilt_deg": 95.0}, {"altitude_m": 0.0}, {"width_px": 0}):
        with pytest.raises(ValueError, match="must be"):
            Camera(**bad)  # type: ignore[arg-type]
    flat_row = CropRow(np.array([[10.0, 5.0]]), 1.0, 0)
    assert follower.pinhole_guidance(THESIS_CAMERA, flat_row) is None
