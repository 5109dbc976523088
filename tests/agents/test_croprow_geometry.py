"""Both camera geometries through one detector: a forward-tilted ground camera whose rows
meet at a vanishing point (CRDLD's), and a UAV's nadir camera with parallel rows (the
simulator's). Nothing tells the detector which it is looking at."""

from __future__ import annotations

import numpy as np
import pytest
from fieldgen import GroundField, render_ground

from agents.vision import croprow, follower
from vehicles.sim.fieldmodel import FieldGeometry, default_field
from vehicles.sim.render import Renderer, View

FORWARD = {
    "horizon above the frame": GroundField(),
    "horizon in the frame": GroundField(tilt_deg=62.0),
    "rows turned 8 deg": GroundField(yaw_deg=8.0, offset_m=0.2),
    "wide rows": GroundField(spacing_m=0.7, offset_m=0.3),
}
NADIR = {
    "nadir": GroundField(320, 240, 0.0, 48.0, 2.0, 0.75, 0.1, 0.0, 0.15),
    "nadir, rows turned 10 deg": GroundField(320, 240, 0.0, 48.0, 2.0, 0.75, 0.2, 10.0, 0.15),
    "thesis camera (15 deg)": GroundField(320, 240, 15.0, 64.0, 2.0, 0.75, 0.1, 0.0, 0.15),
}


def _share_on_true_rows(field: GroundField, row: croprow.CropRow) -> float:
    """Share of the row's points in the lower two thirds within 0.1 spacing of a true row."""
    near = []
    for x, y in row.points:
        truth = field.rows_at(float(y))
        if y < field.height / 3.0 or len(truth) < 2:
            continue
        d = float(np.min(np.diff(truth)))
        near.append(float(np.min(np.abs(truth - x))) < 0.1 * d)
    return float(np.mean(near)) if near else 1.0


@pytest.mark.parametrize("name", sorted(FORWARD) + sorted(NADIR))
def test_rows_lie_on_the_true_rows(name: str) -> None:
    field = {**FORWARD, **NADIR}[name]
    det = croprow.detect_rows(render_ground(field))
    assert det.found
    assert det.confidence >= 0.5
    assert len(det.rows) >= 3
    centre = det.centre_row
    assert centre is not None
    for row in det.rows:  # the outermost rows leave the frame early: fewer, sideways points
        near_centre = abs(row.offset - centre.offset) <= 1
        assert _share_on_true_rows(field, row) >= (0.9 if near_centre else 0.8)


@pytest.mark.parametrize("name", sorted(FORWARD))
def test_forward_rows_converge(name: str) -> None:
    """The detector's rows meet towards the horizon, as the true ones do."""
    field = FORWARD[name]
    det = croprow.detect_rows(render_ground(field))
    centre = det.centre_row
    assert centre is not None
    left = [r for r in det.rows if r.offset == centre.offset - 1]
    assert left
    near = centre.x_at(field.height - 1.0) - left[0].x_at(field.height - 1.0)
    far = centre.x_at(field.height / 3.0) - left[0].x_at(field.height / 3.0)
    assert far < 0.7 * near


@pytest.mark.parametrize("row_right_m", [-0.2, 0.0, 0.25])
def test_simulator_nadir_frame_gives_the_row_offset(row_right_m: float) -> None:
    """The simulator's default field seen straight down from 2 m: the follower's lateral
    offset of the centre row is the truth within 5 cm."""
    geo = FieldGeometry(default_field())
    north, east = geo.to_ned(3.0, float(geo.row_y(2, 3.0)) - row_right_m)
    image = Renderer(default_field()).render(View(float(north), float(east), -2.0, 0.0, 0.0)).rgb
    det = croprow.detect_rows(image)
    assert det.found
    g = follower.follow(det, follower.Camera(image.shape[1], image.shape[0], 64.0, 0.0, 2.0))
    assert g is not None
    assert g.lateral_offset_m == pytest.approx(row_right_m, abs=0.05)
