"""Row support: where the rows really show in a frame, and guidance from that part only.

At a row's start the camera sees only the far ends of the rows; the periodic row model
still draws every row down through the bare soil in front of them. Those frames come from
the simulator's renderer of the default field, so the truth is known.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from agents.vision import croprow, follower
from vehicles.sim.fieldmodel import FieldGeometry, default_field
from vehicles.sim.render import Renderer, View

CAMERA = follower.Camera(320, 240, 64.0, 15.0, 2.0)


@cache
def renderer() -> Renderer:
    return Renderer(default_field())


def view(s: float, row: int, row_right_m: float) -> View:
    """The camera 2 m up at ``s`` along row ``row``, facing along the rows, the row
    ``row_right_m`` to its right."""
    geo = FieldGeometry(default_field())
    north, east = geo.to_ned(s, float(geo.row_y(row, max(s, 0.0))) - row_right_m)
    return View(float(north), float(east), -2.0, 0.0, 15.0)


def centre_row(s: float, row: int, row_right_m: float = 0.0) -> croprow.CropRow:
    # every comb, however little of the image it shows in (as the follower asks)
    det = croprow.detect_rows(renderer().render(view(s, row, row_right_m)).rgb, min_confidence=0.0)
    assert det.centre_row is not None
    return det.centre_row


def test_support_grows_as_the_row_start_comes_into_view() -> None:
    shares = [centre_row(s, 2).support_share() for s in (-1.6, -1.0, -0.4, 0.0, 3.0)]
    assert shares == sorted(shares)
    assert shares[0] < 0.3  # only the top of the image shows plants
    assert shares[-1] >= 0.9  # along the row: everywhere


def test_support_is_high_at_the_top_and_low_at_the_bottom_before_the_row() -> None:
    row = centre_row(-1.2, 1)
    real = row.supported()
    top = row.points[:, 1] < 40.0
    bottom = row.points[:, 1] > 160.0
    assert real[top].mean() > 0.8
    assert real[bottom].mean() < 0.2


@pytest.mark.parametrize("s", [-0.8, -0.4, 0.0])  # the row start 1.3..0.5 m ahead
@pytest.mark.parametrize("row", [1, 2])
@pytest.mark.parametrize("row_right_m", [-0.15, 0.0, 0.15])
def test_guidance_at_a_row_start_comes_from_the_real_rows(
    s: float, row: int, row_right_m: float
) -> None:
    r = centre_row(s, row, row_right_m)
    g = follower.follow(croprow.RowDetection(320, 240, "default", (r,), 0, r.confidence), CAMERA)
    assert g is not None
    assert g.support == pytest.approx(r.support_share())
    assert g.lateral_offset_m == pytest.approx(row_right_m, abs=0.05)


def test_rows_without_support_information_fit_every_point() -> None:
    """The thesis method's lines carry no support: all their points are fitted."""
    pts = np.array([[160.0, 0.0], [160.0, 239.0]])
    g = follower.follow(
        croprow.RowDetection(320, 240, "thesis", (croprow.CropRow(pts, 1.0, 0),), 0, 1.0),
        CAMERA,
    )
    assert g is not None
    assert g.support == 1.0
    assert g.lateral_offset_m == pytest.approx(0.0, abs=0.01)
