"""CRBD: the CRDA score from its definition, the files, the two CLI commands, the data."""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np
import pytest
from fieldgen import DATA, Field, render

from agents.bench import crbd, score

CRBD = DATA / "crbd-train"


def _truth(n: int = 200, c0: float = -10.0, d0: float = 30.0) -> crbd.GroundTruth:
    v = np.arange(240 - n, 240, dtype=np.float64)
    return crbd.GroundTruth(c0 + 0.05 * (v - 240), d0 + 0.3 * v, 240 - n)


def _perfect(truth: crbd.GroundTruth, shift: int = 0) -> np.ndarray:
    out = np.zeros((240, 3))
    v0 = truth.first_row
    for j, i in enumerate((-1, 0, 1)):
        out[v0:, j] = truth.centre + (shift + i) * truth.spacing + 160.0
    return out


def test_perfect_detection_scores_one() -> None:
    truth = _truth()
    assert crbd.crda(_perfect(truth), truth) == pytest.approx(1.0)
    for s in (-3, 2, 3):  # any three adjacent rows among the nine around the centre
        assert crbd.crda(_perfect(truth, s), truth) == pytest.approx(1.0)
    assert crbd.crda(_perfect(truth, 4), truth) < 0.01


def test_constant_error_of_five_percent_scores_three_quarters() -> None:
    truth = _truth()
    result = _perfect(truth)
    result[truth.first_row :] += 0.05 * truth.spacing[:, None]
    assert crbd.crda(result, truth) == pytest.approx(0.75)


def test_rows_above_the_ground_truth_do_not_count_and_garbage_scores_zero() -> None:
    truth = _truth(n=100)
    result = _perfect(truth)
    result[: truth.first_row] = 1e6
    assert crbd.crda(result, truth) == pytest.approx(1.0)
    assert crbd.crda(np.full((240, 3), np.nan), truth) == 0.0
    assert crbd.crda(np.full((240, 3), -500.0), truth) == 0.0


def test_files_round_trip(tmp_path: Path) -> None:
    result = _perfect(_truth())
    crbd.write_result(tmp_path / "r.txt", result)
    lines = (tmp_path / "r.txt").read_text().splitlines()
    assert len(lines) == 240
    assert all(len(line.split()) == 3 for line in lines)
    assert np.allclose(crbd.read_result(tmp_path / "r.txt"), result, atol=1e-3)
    (tmp_path / "g.crp").write_text("".join(f"{-1.5 + k}\t{20 + k}\n" for k in range(10)))
    gt = crbd.read_ground_truth(tmp_path / "g.crp")
    assert gt.first_row == 230
    assert gt.centre[0] == -1.5
    assert gt.spacing[-1] == 29


@pytest.mark.parametrize("text", ["", "1 2 3\n", "a\tb\n", "1\t2\n" * 241])
def test_bad_ground_truth(tmp_path: Path, text: str) -> None:
    (tmp_path / "bad.crp").write_text(text)
    with pytest.raises(crbd.CrbdError):
        crbd.read_ground_truth(tmp_path / "bad.crp")


def test_bad_result(tmp_path: Path) -> None:
    (tmp_path / "r.txt").write_text("1 2 3\n" * 10)
    with pytest.raises(crbd.CrbdError):
        crbd.read_result(tmp_path / "r.txt")
    with pytest.raises(crbd.CrbdError):
        crbd.read_result(tmp_path / "missing.txt")


def _cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="uav croprow")
    sub = parser.add_subparsers(dest="croprow_command", required=True)
    crbd.add_crbd_parser(sub)
    score.add_parser(sub)
    args = parser.parse_args(argv)
    code: int = args.func(args)
    return code


def test_cli_detect_and_score(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    images, gt, out = tmp_path / "images", tmp_path / "gt", tmp_path / "out"
    images.mkdir()
    gt.mkdir()
    field = Field(centre_bottom=150.0, spacing_bottom=80.0, spacing_top=40.0)
    cv2.imwrite(str(images / "crop_row_001.JPG"), render(field), [cv2.IMWRITE_JPEG_QUALITY, 95])
    cv2.imwrite(str(images / "crop_row_002.png"), render(field, seed=3))
    (images / "notes.txt").write_text("not an image")
    v = np.arange(240, dtype=np.float64)
    lines = [f"{c - 160.0}\t{d}\n" for c, d in zip(field.centre(v), field.spacing(v), strict=True)]
    for name in ("crop_row_001", "crop_row_002", "crop_row_003"):
        (gt / f"{name}.crp").write_text("".join(lines))
    assert _cli(["crbd", str(images), "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["crop_row_001.txt", "crop_row_002.txt"]
    assert crbd.read_result(out / "crop_row_001.txt").shape == (240, 3)
    capsys.readouterr()
    assert _cli(["score", str(out), str(gt)]) == 0
    text = capsys.readouterr().out
    assert "mean CRDA" in text
    assert "median CRDA" in text
    assert "share >= 0.8" in text
    assert "missing       1" in text
    summary = crbd.score_folder(out, gt)
    assert summary.scores["crop_row_001"] > 0.9
    assert summary.scores["crop_row_003"] == 0.0
    assert _cli(["crbd", str(images), "--out", str(out), "--method", "thesis"]) == 0


def test_cli_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _cli(["crbd", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
    assert _cli(["score", str(tmp_path), str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2
    assert all(line.startswith("uav: error: ") for line in err)


@pytest.mark.skipif(not CRBD.is_dir(), reason="shared CRBD data absent")
def test_default_method_crda_on_the_training_images(tmp_path: Path) -> None:
    crbd.detect_folder(CRBD / "images", tmp_path, "default")
    summary = crbd.score_folder(tmp_path, CRBD / "gt")
    assert len(summary.scores) == 56
    assert not summary.missing
    assert summary.mean >= 0.80
    assert summary.median >= 0.78


@pytest.mark.skipif(not CRBD.is_dir(), reason="shared CRBD data absent")
def test_thesis_method_runs_on_the_training_images(tmp_path: Path) -> None:
    crbd.detect_folder(CRBD / "images", tmp_path, "thesis")
    summary = crbd.score_folder(tmp_path, CRBD / "gt")
    assert len(summary.scores) == 56
    assert 0.0 <= summary.mean < 0.5  # the author's coarse parameters: far below default
