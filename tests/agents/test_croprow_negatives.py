"""Frames with no crop rows: no rows (confidence under the detector's 0.1) in at least
95 % of them. Made ones always; NoIR photos, field edges and defocused fields from the
shared data when it is there."""

from __future__ import annotations

import pytest
from fieldgen import DATA

from agents.bench import negatives
from agents.vision import croprow, follower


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
