"""The crop-row loop steers only on frames the detector is confident of: a frame without
crop rows gives the mission no row (it holds its line), a field gives it one."""

from __future__ import annotations

import pytest

from agents.bench import negatives
from agents.croprow.loop import see
from agents.vision import follower
from vehicles.sim.fieldmodel import FieldGeometry, default_field
from vehicles.sim.render import Renderer, View

CAMERA = (64.0, 15.0, 2.0)  # the thesis camera: field of view, tilt, height


@pytest.mark.parametrize(
    "name", ["bare soil", "tarmac", "brick wall", "lawn", "black", "tree line"]
)
def test_a_frame_without_rows_steers_nothing(name: str) -> None:
    det, _, guidance = see(negatives.synthetic(0)[name], CAMERA)
    assert det.confidence < follower.STEER_MIN_CONFIDENCE
    assert guidance is None


def test_a_field_frame_steers() -> None:
    geo = FieldGeometry(default_field())
    north, east = geo.to_ned(3.0, float(geo.row_y(2, 3.0)) - 0.1)
    frame = Renderer(default_field()).render(View(float(north), float(east), -2.0, 0.0, 15.0))
    det, g, guidance = see(frame.rgb, CAMERA)
    assert det.confidence >= follower.STEER_MIN_CONFIDENCE
    assert g is not None
    assert guidance is not None
    assert guidance.confidence == det.confidence
    assert guidance.lateral_offset_m == pytest.approx(0.1, abs=0.05)


def test_a_field_out_of_focus_holds_instead_of_steering() -> None:
    """The same field frame thrown out of focus: the detector still draws its best comb
    (for viewers) but is not confident of it, and the mission gets no row to steer on."""
    import cv2

    geo = FieldGeometry(default_field())
    north, east = geo.to_ned(3.0, float(geo.row_y(2, 3.0)) - 0.1)
    frame = Renderer(default_field()).render(View(float(north), float(east), -2.0, 0.0, 15.0))
    blurred = cv2.GaussianBlur(frame.rgb, (0, 0), frame.rgb.shape[1] / 8.0)
    det, _, guidance = see(blurred, CAMERA)
    assert det.confidence < follower.STEER_MIN_CONFIDENCE
    assert guidance is None
