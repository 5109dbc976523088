"""The vanishing-point comb search and the rows' own lines, on synthetic fields whose rows
are known: the geometry is read from the image (a forward camera's converging rows, a nadir
camera's parallel ones), or narrowed by the camera's tilt and field of view."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fieldgen import Field, GroundField, render, render_ground

from agents.vision import croprow, rowmodel, vanishing


def _comb(frame: np.ndarray, view: croprow.View | None = None) -> vanishing.Comb:
    prof = rowmodel.band_profiles(frame)
    return vanishing.search(prof, view.q_range() if view is not None else None)


def test_convergence_of_a_camera() -> None:
    assert vanishing.convergence(64.0, 0.0) == 0.0  # nadir: parallel rows
    # 60 deg from nadir with a 60 deg field of view: the horizon at the top edge (q = 2)
    assert vanishing.convergence(60.0, 60.0) == pytest.approx(2.0)
    lo, hi = croprow.View(64.0, 15.0).q_range()
    assert lo == 0.0
    assert lo < vanishing.convergence(64.0, 15.0) < hi


@pytest.mark.parametrize(
    ("field", "q"),
    [
        # spacing 80 px at the bottom, 20 at the top: d = D (1 + q t) with D = 50, q = 1.2
        (Field(spacing_bottom=80, spacing_top=20, centre_bottom=150), 1.2),
        (Field(spacing_bottom=60, spacing_top=60, slope=0.3), 0.0),  # parallel, slanted
    ],
)
def test_search_finds_the_comb(field: Field, q: float) -> None:
    comb = _comb(render(field))
    assert comb.q == pytest.approx(q, abs=0.25)
    t = np.array([-0.4, 0.0, 0.45])
    v = t * 240.0 + 119.5
    assert comb.spacing * (1.0 + comb.q * t) == pytest.approx(field.spacing(v), rel=0.1)
    xs = comb.rows_x(np.arange(-12.0, 13.0), t)  # every true row is near a comb row
    for j, y in enumerate(v.tolist()):
        d = float(field.spacing(np.array([y]))[0])
        for x in field.rows_at(y):
            if 0.0 <= x <= 319.0:
                assert float(np.min(np.abs(xs[:, j] - x))) < 0.2 * d
    assert comb.score > 0.3


def test_a_view_narrows_the_search_to_its_geometry() -> None:
    forward = GroundField()  # a field robot's forward camera: the horizon above the frame
    frame = render_ground(forward)
    free = _comb(frame)
    q = vanishing.convergence(forward.fov_deg, forward.tilt_deg)
    assert free.q == pytest.approx(q, abs=0.3)  # read from the image alone
    nadir = _comb(frame, croprow.View(forward.fov_deg, 0.0, pitch_tolerance_deg=5.0))
    assert nadir.q <= vanishing.convergence(forward.fov_deg, 5.0) + 1e-9  # as told
    assert nadir.score < free.score  # and it fits worse than the true geometry


def test_rows_never_cross_and_stay_on_the_plants() -> None:
    field = Field(spacing_bottom=70, spacing_top=35, slope=-0.2, centre_bottom=170)
    det = croprow.detect_rows(render(field))
    xs = np.array([[r.x_at(y) for r in det.rows] for y in (40.0, 120.0, 230.0)])
    assert (np.diff(xs, axis=1) > 0).all()
    for row in det.rows:
        for x, y in row.points[2:-2:4]:
            d = float(field.spacing(np.array([y]))[0])
            assert float(np.min(np.abs(field.rows_at(y) - x))) < max(2.0, 0.1 * d)


def test_an_empty_frame_gives_an_empty_comb() -> None:
    comb = _comb(np.zeros((240, 320, 3), np.uint8))
    assert comb.score == 0.0
    assert math.isfinite(comb.q)
    assert math.isfinite(comb.spacing)
