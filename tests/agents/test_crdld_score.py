"""CRDLD: its labels and score from their definition, the score command on both datasets,
and the detector's floor on the development images."""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np
import pytest
from fieldgen import DATA, Field, GroundField, render, render_ground

from agents.bench import crbd, crdld, score

CRDLD_DEV = DATA / "crdld-dev"
CRBD = DATA / "crbd-train"


def _label(lines: list[tuple[int, int]], size: int = 512) -> np.ndarray:
    """Lines from (x, 511) at the bottom to (x_top, 0), 6 px wide, as the labels draw them."""
    label = np.zeros((size, size), np.uint8)
    for bottom, top in lines:
        cv2.line(label, (bottom, size - 1), (top, 0), 255, 6)
    return label


LINES = [(96, 236), (256, 256), (416, 276)]  # spacing 160 at the bottom, 20 at the top


def _truth() -> crdld.Truth:
    return crdld.truth_from_label(_label(LINES))


def _rows_of(truth: crdld.Truth, shift: float = 0.0) -> np.ndarray:
    return np.where(np.isfinite(truth.x), truth.x + shift * truth.d, np.nan)


def test_label_rows_and_spacing() -> None:
    t = _truth()
    assert t.x.shape[0] == 3
    assert t.ys[0] == 171  # the lower two thirds of 512 rows
    bottom = t.x[:, -1]
    assert bottom == pytest.approx([96.0, 256.0, 416.0], abs=1.0)
    assert t.d[1, -1] == pytest.approx(160.0, abs=1.5)  # the middle row: both neighbours


def test_perfect_offset_and_missing_detections() -> None:
    t = _truth()
    assert crdld.score(t, _rows_of(t)).score == pytest.approx(1.0)
    assert crdld.score(t, _rows_of(t, 0.05)).score == pytest.approx(0.75, abs=0.01)
    assert crdld.score(t, _rows_of(t, 0.2)).score == 0.0
    none = crdld.score(t, np.zeros((0, len(t.ys))))
    assert none.score == 0.0
    assert none.found == 0
    only_middle = crdld.score(t, _rows_of(t)[1:2])
    assert only_middle.score == pytest.approx(1.0 / 3.0, abs=0.02)
    assert only_middle.found == 1


def test_precision_counts_extra_rows() -> None:
    t = _truth()
    exact = crdld.score(t, _rows_of(t))
    assert exact.matched == exact.considered
    halves = np.concatenate([_rows_of(t), _rows_of(t, 0.5)[:2]])
    doubled = crdld.score(t, halves)
    assert doubled.score == pytest.approx(1.0)  # the score alone does not see them
    assert doubled.matched / doubled.considered == pytest.approx(0.6, abs=0.05)


def test_polylines_are_read_at_the_scored_rows() -> None:
    pts = np.array([[10.0, 200.0], [20.0, 300.0]])
    xs = crdld.rows_at([pts], np.array([100.0, 200.0, 250.0, 300.0, 400.0]))
    assert np.isnan(xs[0, 0])
    assert xs[0, 1:4] == pytest.approx([10.0, 15.0, 20.0])
    assert np.isnan(xs[0, 4])


def _cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="uav croprow")
    sub = parser.add_subparsers(dest="croprow_command", required=True)
    score.add_parser(sub)
    args = parser.parse_args(argv)
    code: int = args.func(args)
    return code


def _crdld_folder(root: Path) -> None:
    (root / "image").mkdir(parents=True)
    (root / "label").mkdir()
    for i, field in enumerate((GroundField(), GroundField(yaw_deg=6.0, offset_m=0.2))):
        cv2.imwrite(str(root / "image" / f"{i}.jpg"), render_ground(field, seed=i))
        label = np.zeros((field.height, field.width), np.uint8)
        for y in range(field.height // 4, field.height):
            for x in field.rows_at(float(y)):
                cv2.circle(label, (round(x), y), 3, 255, -1)
        cv2.imwrite(str(root / "label" / f"{i}.jpg"), label)


def test_score_command_on_a_crdld_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _crdld_folder(tmp_path / "crdld")
    out = tmp_path / "overlays"
    argv = ["score", "--dataset", "crdld", str(tmp_path / "crdld"), "--overlays", str(out)]
    assert _cli(argv) == 0
    text = capsys.readouterr().out
    for needle in ("mean score", "median score", "share < 0.5", "rows found", "precision"):
        assert needle in text
    mean = float(next(line for line in text.splitlines() if line.startswith("mean")).split()[-1])
    assert mean > 0.8  # synthetic rows, the forward camera's geometry
    assert "confidence >=" in text
    assert "by what the image shows" in text
    pngs = sorted(out.glob("*.png"))
    assert len(pngs) == 2
    assert cv2.imread(str(pngs[0])).shape[1] <= 320


def test_typical_failures_tile_each_groups_median_failure(tmp_path: Path) -> None:
    """One tile per group with failures, the group's median failure; none without any."""
    from agents.bench import overlay

    _crdld_folder(tmp_path / "crdld")
    items = score.samples("crdld", tmp_path / "crdld")
    done = [score.score_one(s, "default") for s in items]
    by_name = {s.name: s for s in items}

    def see(r: overlay.Scored) -> tuple[object, object, object]:
        frame = score.load(by_name[r.name])
        return frame, by_name[r.name].truth, score.detect(frame, "default")

    assert overlay.typical(done, 0.0, see) is None  # nothing scores under 0
    picture = overlay.typical(done, 1.01, see)  # everything fails: both in one group
    assert picture is not None
    assert picture.shape == (overlay.TILE, overlay.COLUMNS * overlay.TILE, 3)
    assert picture[:, overlay.TILE :].max() == 0  # one tile, the rest blank


def test_score_command_on_a_crbd_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    images, gt = tmp_path / "images", tmp_path / "gt"
    images.mkdir()
    gt.mkdir()
    field = Field(centre_bottom=150.0, spacing_bottom=80.0, spacing_top=40.0)
    cv2.imwrite(str(images / "crop_row_001.png"), render(field))
    v = np.arange(240, dtype=np.float64)
    lines = [f"{c - 160.0}\t{d}\n" for c, d in zip(field.centre(v), field.spacing(v), strict=True)]
    (gt / "crop_row_001.crp").write_text("".join(lines))
    assert _cli(["score", "--dataset", "crbd", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "mean CRDA" in text
    mean = float(next(line for line in text.splitlines() if line.startswith("mean")).split()[-1])
    assert mean > 0.9


def test_score_command_errors_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert _cli(["score", "--dataset", "crdld", str(tmp_path)]) == 2
    assert _cli(["score", "--dataset", "crbd", str(tmp_path), str(tmp_path)]) == 2
    assert _cli(["score", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3
    assert all(line.startswith("uav: error: ") for line in err)


@pytest.mark.skipif(not CRDLD_DEV.is_dir(), reason="shared CRDLD data absent")
def test_default_method_on_the_crdld_development_images() -> None:
    """Floors at what the detector reaches on the 100 development images (mean 0.684,
    median 0.728, 97 % of the rows found, precision 0.89) less a margin of 0.05."""
    results = [score.score_one(s, "default") for s in score.samples("crdld", CRDLD_DEV)]
    assert len(results) == 100
    values = [r.score for r in results]
    assert np.mean(values) >= 0.63
    assert np.median(values) >= 0.67
    assert sum(r.found for r in results) / sum(r.rows for r in results) >= 0.92
    assert sum(r.matched for r in results) / sum(r.considered for r in results) >= 0.83


@pytest.mark.skipif(not CRBD.is_dir(), reason="shared CRBD data absent")
def test_crbd_through_the_score_command_matches_the_crda_files(tmp_path: Path) -> None:
    results = [score.score_one(s, "default") for s in score.samples("crbd", CRBD)]
    crbd.detect_folder(CRBD / "images", tmp_path, "default")
    summary = crbd.score_folder(tmp_path, CRBD / "gt")
    assert len(results) == 56
    # the result files keep three decimals
    assert np.mean([r.score for r in results]) == pytest.approx(summary.mean, abs=1e-3)
