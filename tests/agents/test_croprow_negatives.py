"""Frames with no crop rows: no rows (confidence under the detector's 0.1) in at least
95 % of them. Made ones always; NoIR photos, field edges and defocused fields from the
shared data when it is there."""

from __future__ import annotations

import numpy as np
import pytest
from fieldgen import DATA, GroundField, render_ground

from agents.bench import negatives
from agents.vision import croprow, follower, rowmodel


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_made_negatives_show_no_rows(seed: int) -> None:
    for name, frame in negatives.synthetic(seed).items():
        det = croprow.detect_rows(frame)
        assert not det.found, f"{name}: rows at confidence {det.confidence:.2f}"
        assert det.confidence < follower.STEER_MIN_CONFIDENCE


@pytest.mark.skipif(not DATA.is_dir(), reason="shared data absent")
def test_all_negatives_show_no_rows_in_95_percent() -> None:
    """Made ones and those cut from the shared data together (the hardest: a row of trees
    at CRDLD's field edge, green vertical stripes)."""
    frames = negatives.from_data(DATA)
    assert len(frames) >= 20
    for seed in (0, 1, 2):
        frames.update({f"{k} {seed}": v for k, v in negatives.synthetic(seed).items()})
    found = [name for name, frame in frames.items() if croprow.detect_rows(frame).found]
    assert len(found) <= 0.05 * len(frames), found


def test_rows_do_not_show_in_the_sky(monkeypatch: pytest.MonkeyPatch) -> None:
    """A tree line against the sky is green stripes with gaps, as rows are, but its gaps are
    sky: the bands that show the sky hold no row. Without that rule it would pass for a
    field."""
    frame = negatives.synthetic(0)["tree line"]
    assert rowmodel.sky_bands(rowmodel._cells(frame)).all()
    assert not croprow.detect_rows(frame).found
    monkeypatch.setattr(rowmodel, "sky_bands", lambda sums: np.zeros(rowmodel.N_BANDS, bool))
    assert croprow.detect_rows(frame).found


def test_sky_above_the_rows_is_found_and_the_rows_stay() -> None:
    """A forward camera tilted up to see the horizon: the top band is sky, the field below
    keeps its rows; a nadir view has no sky."""
    field = render_ground(GroundField(tilt_deg=62.0))
    sky = rowmodel.sky_bands(rowmodel._cells(field))
    assert sky[0]
    assert not sky[2:].any()
    assert croprow.detect_rows(field).confidence >= 0.5
    nadir = render_ground(GroundField(320, 240, 0.0, 48.0, 2.0, 0.75, 0.1, 0.0, 0.15))
    assert not rowmodel.sky_bands(rowmodel._cells(nadir)).any()
