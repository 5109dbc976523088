"""``uav croprow score --dataset crbd|crdld DIR``: the crop-row detector on a labelled dataset.

Runs the detector (best guess, no confidence cut-off, as the benchmarks ask) on every image
of ``DIR`` (CRBD: ``images/`` and ``gt/``; CRDLD: ``image/`` and ``label/``) and prints the
dataset's own score (CRBD: CRDA, ``agents.bench.crbd``; CRDLD: its CRDA-like score,
``agents.bench.crdld``) as mean, median, the share of images under 0.5 and at least 0.8,
then the share of ground-truth rows found and the precision of the detected points (the
same matching for both: CRBD's ground truth is a comb, every row of it in view counts);
a table of precision and recall against the confidence threshold (an image is right when
it scores at least 0.5, accepted when its confidence reaches the threshold); and the
failures (images under 0.5) grouped by what the image shows (``agents.bench.overlay``).
``--overlays OUT`` writes PNGs of the detections over the worst frames, and
``typical-failures.png`` there: each failure group's median failure, tiled.

Importing this module is cheap: numpy, OpenCV and the detector load when it runs.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from agents.bench import crbd, crdld

if TYPE_CHECKING:
    from collections.abc import Sequence

DATASETS = ("crbd", "crdld")
THRESHOLDS = (0.0, 0.05, 0.1, 0.2, 0.3, 0.5)
RIGHT = 0.5  # an image scoring this or more is a right detection
WORST = 12
TYPICAL = "typical-failures.png"  # in the overlays' folder: each group's median failure


class ScoreError(Exception):
    """A dataset that cannot be scored; the CLI prints it as one line."""


@dataclass(frozen=True, slots=True)
class Result:
    """One image: its dataset score, the detector's confidence, rows and points matched."""

    name: str
    path: Path
    score: float
    confidence: float
    rows: int
    found: int
    matched: int
    considered: int
    seconds: float


@dataclass(frozen=True, slots=True)
class Sample:
    """What one image needs to be scored: its file and a scorer of a detection."""

    name: str
    path: Path
    truth: Any  # crdld.Truth (CRBD's comb expressed the same way) for drawing and matching
    crda: Any  # crbd.GroundTruth for CRBD, None for CRDLD


def samples(dataset: str, root: Path) -> list[Sample]:
    """The labelled images of a dataset folder."""
    if dataset == "crdld":
        try:
            names = crdld.image_ids(root)
            return [
                Sample(
                    n,
                    root / "image" / f"{n}.jpg",
                    crdld.read_label(root / "label" / f"{n}.jpg"),
                    None,
                )
                for n in names
            ]
        except crdld.CrdldError as exc:
            raise ScoreError(str(exc)) from exc
    try:
        paths = crbd.image_paths(root / "images")
        out = []
        for path in paths:
            match = crbd.IMAGE_PATTERN.match(path.name)
            name = match.group(1) if match else path.stem
            gt_path = root / "gt" / f"{name}.crp"
            if gt_path.exists():
                gt = crbd.read_ground_truth(gt_path)
                out.append(Sample(name, path, comb_truth(gt), gt))
    except crbd.CrbdError as exc:
        raise ScoreError(str(exc)) from exc
    if not out:
        raise ScoreError(f"{root}: no images/crop_row_NNN with a gt/crop_row_NNN.crp")
    return out


def comb_truth(gt: crbd.GroundTruth) -> crdld.Truth:
    """CRBD's comb as ground-truth rows: every row ``c + k d`` inside the 320-pixel image over
    at least a quarter of the labelled height (as the detector reports rows)."""
    import numpy as np  # noqa: PLC0415

    ys = np.arange(gt.first_row, crbd.ROWS, dtype=np.float64)
    ks = np.arange(-12, 13)
    x = gt.centre[None, :] + ks[:, None] * gt.spacing[None, :] + crbd.WIDTH / 2.0
    d = np.repeat(gt.spacing[None, :], len(ks), axis=0)
    inside = (x >= 0.0) & (x <= crbd.WIDTH - 1.0)
    x[~inside] = np.nan
    keep = inside.sum(axis=1) >= max(crdld.MIN_ROW_HEIGHT, len(ys) / 4.0)
    return crdld.Truth(ys, x[keep], d[keep])


def load(sample: Sample) -> Any:
    """The sample's frame (CRBD: at its 320x240 benchmark size)."""
    import cv2  # noqa: PLC0415

    frame = cv2.imread(str(sample.path), cv2.IMREAD_COLOR)
    if frame is None:
        raise ScoreError(f"cannot decode image {sample.path}")
    if sample.crda is not None and frame.shape[:2] != (crbd.ROWS, crbd.WIDTH):
        frame = cv2.resize(frame, (crbd.WIDTH, crbd.ROWS), interpolation=cv2.INTER_AREA)
    return frame


def detect(frame: Any, method: str) -> Any:
    from agents.vision import croprow  # noqa: PLC0415

    # The benchmarks ask for a best guess on every image: no confidence cut-off.
    return croprow.detect_rows(frame, method, min_confidence=0.0)  # type: ignore[arg-type]


def score_one(sample: Sample, method: str) -> Result:
    from agents.vision import croprow  # noqa: PLC0415

    frame = load(sample)
    start = time.perf_counter()
    det = detect(frame, method)
    seconds = time.perf_counter() - start
    matched = crdld.score(
        sample.truth, crdld.rows_at([r.points for r in det.rows], sample.truth.ys)
    )
    value = matched.score
    if sample.crda is not None:
        value = crbd.crda(croprow.adjacent_rows(det), sample.crda)
    return Result(
        sample.name, sample.path, value, float(det.confidence), matched.rows, matched.found,
        matched.matched, matched.considered, seconds,
    )  # fmt: skip


def summary_lines(dataset: str, results: Sequence[Result]) -> list[str]:
    """The score, rows found, precision and speed, one per line."""
    scores = [r.score for r in results]
    rows = sum(r.rows for r in results)
    considered = sum(r.considered for r in results)
    what = "CRDA" if dataset == "crbd" else "score"
    return [
        f"images          {len(results)}",
        f"mean {what:<10} {statistics.fmean(scores):.4f}",
        f"median {what:<8} {statistics.median(scores):.4f}",
        f"share < 0.5     {sum(s < RIGHT for s in scores) / len(scores):.4f}",
        f"share >= 0.8    {sum(s >= 0.8 for s in scores) / len(scores):.4f}",
        f"rows found      {sum(r.found for r in results) / max(rows, 1):.4f} of {rows}",
        f"precision       {sum(r.matched for r in results) / max(considered, 1):.4f}",
        f"ms per image    {1000.0 * statistics.median(r.seconds for r in results):.2f} (median)",
    ]


def threshold_table(results: Sequence[Result]) -> list[str]:
    """Precision and recall of 'right' (score >= 0.5) against the confidence threshold."""
    right = [r.score >= RIGHT for r in results]
    lines = [f"{'confidence >=':>13} {'accepted':>9} {'precision':>9} {'recall':>7}"]
    for t in THRESHOLDS:
        accepted = [r.confidence >= t for r in results]
        hits = sum(a and g for a, g in zip(accepted, right, strict=True))
        n = sum(accepted)
        precision = hits / n if n else float("nan")
        recall = hits / sum(right) if any(right) else float("nan")
        lines.append(f"{t:>13.2f} {n / len(results):>9.3f} {precision:>9.3f} {recall:>7.3f}")
    return lines


def run(
    dataset: str, root: Path, method: str, overlays: Path | None, worst: int,
    per_image: bool = False,
) -> list[str]:  # fmt: skip
    """Score a dataset; the report's lines (and the overlay PNGs when asked)."""
    from agents.bench import overlay  # noqa: PLC0415

    items = samples(dataset, root)
    results = []
    for i, s in enumerate(items):
        results.append(score_one(s, method))
        if (i + 1) % 25 == 0:
            print(f"... {i + 1}/{len(items)} images", file=sys.stderr)
    lines = [f"{r.name}\t{r.score:.4f}\tconfidence {r.confidence:.2f}" for r in results]
    lines = lines if per_image else []
    lines += [f"{dataset} {root} (method {method})", *summary_lines(dataset, results), ""]
    lines += ["precision and recall of images scoring >= 0.5:", *threshold_table(results), ""]
    lines += overlay.failure_lines(results, RIGHT)
    if overlays is not None:
        by_name = {s.name: s for s in items}

        def see(r: overlay.Scored) -> tuple[Any, Any, Any]:
            s = by_name[r.name]
            frame = load(s)
            return frame, s.truth, detect(frame, method)

        chosen = sorted(results, key=lambda r: r.score)[:worst]
        written = overlay.write(chosen, overlays, see)
        lines += ["", f"wrote {len(written)} overlays of the worst frames to {overlays}"]
        lines += _write_typical(overlay.typical(results, RIGHT, see), overlays / TYPICAL)
    return lines


def _write_typical(picture: Any, path: Path) -> list[str]:
    import cv2  # noqa: PLC0415

    if picture is None:
        return []
    # 5 bits a channel and the strongest compression: small enough for the docs (~0.2 MB)
    cv2.imwrite(str(path), picture & 0xF8, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    return [f"wrote each failure group's median failure to {path}"]


def _check_paths(args: argparse.Namespace) -> None:
    wanted = 2 if args.dataset is None else 1
    if len(args.paths) != wanted:
        form = "RESULTS_DIR GT_DIR" if args.dataset is None else "one folder with --dataset"
        raise ScoreError(f"expected {form}, got {len(args.paths)} paths")


def _run(args: argparse.Namespace) -> int:
    try:
        _check_paths(args)
        if args.dataset is None:
            results, gt = Path(args.paths[0]), Path(args.paths[1])
            return crbd.print_summary(results, gt, args.verbose_scores)
        overlays = Path(args.overlays) if args.overlays else None
        lines = run(
            args.dataset, Path(args.paths[0]), args.method, overlays, args.worst,
            args.verbose_scores,
        )  # fmt: skip
    except (ScoreError, crbd.CrbdError, crdld.CrdldError) as exc:
        print(f"uav: error: {exc}", file=sys.stderr)
        return 2
    print("\n".join(lines))
    return 0


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``uav croprow score --dataset crbd|crdld DIR [--overlays OUT]`` (or the CRBD results
    form ``uav croprow score RESULTS_DIR GT_DIR``)."""
    p = subparsers.add_parser("score", help="score the crop-row detector on CRBD or CRDLD")
    p.add_argument(
        "paths", nargs="+", metavar="DIR", help="--dataset: its folder; else RESULTS_DIR GT_DIR"
    )
    p.add_argument("--dataset", choices=DATASETS, help="detect and score a labelled dataset folder")
    p.add_argument("--method", default="default", choices=("default", "thesis"))
    p.add_argument("--overlays", metavar="OUT", help="write PNGs of the worst frames' detections")
    p.add_argument("--worst", type=int, default=WORST, help=f"overlays written (default {WORST})")
    p.add_argument("--per-image", dest="verbose_scores", action="store_true", help="list each")
    p.set_defaults(func=_run)
