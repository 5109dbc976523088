"""The Crop Row Benchmark Dataset (CRBD): its files, the CRDA score, and two CLI commands.

- ``uav croprow crbd IMAGES_DIR --out DIR [--method M]`` writes ``DIR/crop_row_NNN.txt`` for
  every image ``crop_row_NNN.*``: 240 lines of 3 x values (the centre row and its left and
  right neighbours, left to right) for image rows 0..239 in 320x240 pixel coordinates.
- ``uav croprow score RESULTS_DIR GT_DIR`` prints the mean and median CRDA and the share
  of images scoring >= 0.8 (``print_summary``; the command is ``agents.bench.score``'s,
  whose ``--dataset crbd DIR`` detects and scores in one go, with more).

CRDA (Vidovic, Cupec, Hocenski 2016), as defined in the data README: for every image row v
with ground truth (the last N rows; ``c`` the centre row's x relative to the image centre,
``d`` the spacing) and each reported row i in {-1, 0, +1}, the score is
``max(1 - ((u* - u) / (0.1 d))**2, 0)`` with ``u* = c + (s + i) d + 160``; the image's CRDA
is the mean over all (v, i), maximised over the shift s in -3..3. A missing result scores 0.

Importing this module is cheap (numpy and OpenCV load inside the functions), because the
``uav`` command imports every subcommand's module at start.
"""

from __future__ import annotations

import argparse
import logging
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np
    import numpy.typing as npt

    F64 = npt.NDArray[np.float64]

LOG = logging.getLogger(__name__)
IMAGE_PATTERN = re.compile(r"^(crop_row_\d+)\.(jpe?g|png)$", re.IGNORECASE)
ROWS = 240
WIDTH = 320
SIGMA = 0.1
SHIFTS = range(-3, 4)
GOOD_CRDA = 0.8


class CrbdError(Exception):
    """A CRBD file or folder that cannot be used; the CLI prints it as one line."""


@dataclass(frozen=True, slots=True)
class GroundTruth:
    """``centre`` and ``spacing`` (N,) float64 for image rows ``first_row``..239."""

    centre: F64
    spacing: F64
    first_row: int


@dataclass(frozen=True, slots=True)
class Summary:
    """Scores of a results folder against the ground truth (``scores``: name -> CRDA)."""

    scores: dict[str, float]
    missing: tuple[str, ...]

    @property
    def mean(self) -> float:
        return sum(self.scores.values()) / len(self.scores) if self.scores else 0.0

    @property
    def median(self) -> float:
        vals = sorted(self.scores.values())
        if not vals:
            return 0.0
        mid = len(vals) // 2
        return vals[mid] if len(vals) % 2 else (vals[mid - 1] + vals[mid]) / 2.0

    @property
    def share_good(self) -> float:
        vals = self.scores.values()
        return sum(v >= GOOD_CRDA for v in vals) / len(vals) if vals else 0.0


def image_paths(images_dir: Path) -> list[Path]:
    """The ``crop_row_NNN.*`` images of a folder (extension matched case-insensitively)."""
    if not images_dir.is_dir():
        raise CrbdError(f"not a folder: {images_dir}")
    return sorted(p for p in images_dir.iterdir() if IMAGE_PATTERN.match(p.name))


def _read_table(path: Path, columns: int, what: str) -> F64:
    """Whitespace-separated numbers, ``columns`` per line, as (N, columns) float64."""
    import numpy as np  # noqa: PLC0415 (cheap module import for the CLI)

    try:
        text = path.read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError) as exc:
        raise CrbdError(f"cannot read {what} {path}: {exc}") from exc
    rows = [line.split() for line in text.splitlines() if line.strip()]
    if not rows or any(len(r) != columns for r in rows):
        raise CrbdError(f"{path}: expected lines of {columns} numbers")
    try:
        data = np.array([[float(x) for x in r] for r in rows], dtype=np.float64)
    except ValueError as exc:
        raise CrbdError(f"{path}: {exc}") from exc
    if not np.isfinite(data).all():
        raise CrbdError(f"{path}: non-finite numbers")
    return data


def read_ground_truth(path: Path) -> GroundTruth:
    """Parse a ``.crp`` file: N <= 240 lines ``c<TAB>d`` for the last N image rows."""
    data = _read_table(path, 2, "ground truth")
    if data.shape[0] > ROWS or (data[:, 1] <= 0).any():
        raise CrbdError(f"{path}: expected up to {ROWS} lines with a positive spacing")
    return GroundTruth(data[:, 0].copy(), data[:, 1].copy(), ROWS - data.shape[0])


def read_result(path: Path) -> F64:
    """Parse a result file: (240, 3) float64."""
    data = _read_table(path, 3, "result")
    if data.shape != (ROWS, 3):
        raise CrbdError(f"{path}: expected {ROWS} lines of 3 numbers, got {data.shape[0]}")
    return data


def write_result(path: Path, columns: F64) -> None:
    """Write a (240, 3) result as 240 lines of 3 space-separated x values."""
    lines = (" ".join(f"{x:.3f}" for x in row) for row in columns.tolist())
    path.write_text("\n".join(lines) + "\n", encoding="ascii")


def crda(result: F64, truth: GroundTruth) -> float:
    """The CRDA of one (240, 3) result against its ground truth, in [0, 1]."""
    import numpy as np  # noqa: PLC0415 (cheap module import for the CLI)

    u = np.nan_to_num(np.asarray(result, dtype=np.float64)[truth.first_row :], nan=-1e9)
    c = truth.centre[:, None]
    d = np.maximum(truth.spacing[:, None], 1e-9)
    best = 0.0
    for s in SHIFTS:
        target = c + (s + np.array([-1.0, 0.0, 1.0])) * d + WIDTH / 2.0
        score = np.clip(1.0 - ((target - u) / (SIGMA * d)) ** 2, 0.0, None)
        best = max(best, float(score.mean()))
    return best


def score_folder(results_dir: Path, gt_dir: Path) -> Summary:
    """CRDA of every ground-truth file's result (a missing result scores 0)."""
    if not gt_dir.is_dir():
        raise CrbdError(f"not a folder: {gt_dir}")
    truths = sorted(gt_dir.glob("*.crp"))
    if not truths:
        raise CrbdError(f"no .crp ground-truth files in {gt_dir}")
    scores: dict[str, float] = {}
    missing: list[str] = []
    for gt_path in truths:
        result_path = results_dir / f"{gt_path.stem}.txt"
        if not result_path.exists():
            missing.append(gt_path.stem)
            scores[gt_path.stem] = 0.0
            continue
        scores[gt_path.stem] = crda(read_result(result_path), read_ground_truth(gt_path))
    return Summary(scores, tuple(missing))


def detect_folder(images_dir: Path, out_dir: Path, method: str) -> list[Path]:
    """Detect rows in every CRBD image of ``images_dir``; write one result file each."""
    import cv2  # noqa: PLC0415

    from agents.vision import croprow  # noqa: PLC0415

    if method not in croprow.METHODS:
        raise CrbdError(f"unknown method {method!r}; choose from {', '.join(croprow.METHODS)}")
    paths = image_paths(images_dir)
    if not paths:
        raise CrbdError(f"no crop_row_NNN images in {images_dir}")
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for path in paths:
        frame = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if frame is None:
            raise CrbdError(f"cannot decode image {path}")
        if frame.shape[:2] != (ROWS, WIDTH):
            frame = cv2.resize(frame, (WIDTH, ROWS), interpolation=cv2.INTER_AREA)
        # The benchmark asks for a best guess on every image: no confidence cut-off.
        det = croprow.detect_rows(frame, method, min_confidence=0.0)  # type: ignore[arg-type]
        match = IMAGE_PATTERN.match(path.name)
        target = out_dir / f"{match.group(1) if match else path.stem}.txt"
        write_result(target, croprow.adjacent_rows(det))
        written.append(target)
        LOG.info("%s: %d rows", path.name, len(det.rows))
    return written


def _run_crbd(args: argparse.Namespace) -> int:
    try:
        written = detect_folder(Path(args.images), Path(args.out), args.method)
    except CrbdError as exc:
        print(f"uav: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {len(written)} result files to {args.out} (method {args.method})")
    return 0


def print_summary(results_dir: Path, gt_dir: Path, per_image: bool = False) -> int:
    """Print the CRDA of a results folder against the ground truth (``uav croprow score
    RESULTS_DIR GT_DIR``); 0, or raises ``CrbdError``."""
    summary = score_folder(results_dir, gt_dir)
    if per_image:
        for name, value in summary.scores.items():
            print(f"{name}\t{value:.4f}")
    print(f"images        {len(summary.scores)}")
    print(f"mean CRDA     {summary.mean:.4f}")
    print(f"median CRDA   {summary.median:.4f}")
    print(f"share >= 0.8  {summary.share_good:.4f}")
    if summary.missing:
        print(f"missing       {len(summary.missing)} (scored 0): {', '.join(summary.missing)}")
    return 0


def add_crbd_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``uav croprow crbd IMAGES_DIR --out DIR [--method M]``."""
    p = subparsers.add_parser("crbd", help="detect crop rows in CRBD images, write results")
    p.add_argument("images", metavar="IMAGES_DIR", help="folder of crop_row_NNN.jpg images")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for crop_row_NNN.txt")
    p.add_argument("--method", default="default", choices=("default", "thesis"))
    p.set_defaults(func=_run_crbd)
