"""``uav bench vision``: frames per second of the vision algorithms, one thread, thesis sizes.

For each of the thesis' nine resolutions, and CRDLD's 512x512, it times, on one OpenCV thread
(``cv2.setNumThreads(1)``; numpy's own work here is element-wise or tiny matrix products):

- ``gndvi_mean``: ``agents.vision.ndvi.index_stats(frame, "gndvi")`` (exact per-frame mean);
- ``gndvi_float64_baseline``: a straightforward numpy float64 GNDVI mean, the baseline;
- ``croprow_thesis``: ``agents.vision.croprow.detect_rows(frame, "thesis")`` at full resolution;
- ``croprow_default``: ``agents.vision.croprow.detect_rows(frame)`` (it works at 320x240 inside):
  the rows, what the crop-row agent steers on;
- ``croprow_default_centre``: the same and its followed centre row (``RowModel.centre``,
  computed when asked for: the CRBD result format, ``adjacent_rows``).

Inputs are real images scaled to each size: CRBD crop-row images and CRDLD development
images (a forward camera's view) for the crop-row detectors, the NoIR samples for GNDVI
(from ``../shared/data`` beside the project, or ``--data``); without them, synthetic
fields, and the output says so. Each figure is the median over repetitions of the mean
time per frame over a batch that cycles through the images, by the wall clock (``fps``) and
by the thread's CPU time (``cpu_fps``: what one free core would give; on a loaded machine
the wall clock also counts the time other processes held the core). ``--quick`` runs a few
short repetitions over two images so CI finishes in seconds. The numbers are for reading,
not for asserting: tests check only that the output parses.

Importing this module is cheap: numpy, OpenCV and the algorithms load when it runs.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

RESOLUTIONS: tuple[tuple[int, int], ...] = (
    (1920, 1080),
    (1336, 768),
    (1280, 720),
    (1024, 768),
    (800, 600),
    (640, 480),
    (512, 512),
    (320, 240),
    (160, 120),
    (133, 100),
)
ALGORITHMS = (
    "gndvi_mean",
    "gndvi_float64_baseline",
    "croprow_thesis",
    "croprow_default",
    "croprow_default_centre",
)
# agents/bench/vision.py -> the folder beside the repository
DEFAULT_DATA = Path(__file__).resolve().parents[3] / "shared" / "data"
_CRBD_IMAGES = 6
_NIR_SAMPLES = ("astropi/photo_004.jpg", "infragram/blue-filtered-plant.jpeg")


@dataclass(frozen=True, slots=True)
class BenchRow:
    """One measurement: frames per second of ``algorithm`` on ``width`` x ``height`` frames,
    by the wall clock and by the thread's CPU time."""

    algorithm: str
    width: int
    height: int
    fps: float
    cpu_fps: float


@dataclass(frozen=True, slots=True)
class _Plan:
    seconds: float  # time spent per (algorithm, size)
    repeats: int
    frames: int | None = None  # the images a batch cycles through (None: all of them)


def _load_images(data_dir: Path) -> tuple[list[Any], list[Any], str]:
    import cv2  # noqa: PLC0415

    crbd_dir = data_dir / "crbd-train" / "images"
    crbd = sorted(crbd_dir.glob("crop_row_*")) if crbd_dir.is_dir() else []
    picked = crbd[:: max(1, len(crbd) // _CRBD_IMAGES)][:_CRBD_IMAGES]
    crdld_dir = data_dir / "crdld-dev" / "image"
    crdld = sorted(crdld_dir.glob("*.jpg")) if crdld_dir.is_dir() else []
    picked += crdld[:: max(1, len(crdld) // _CRBD_IMAGES)][:_CRBD_IMAGES]
    read = [cv2.imread(str(p), cv2.IMREAD_COLOR) for p in picked]
    rows = [im for im in read if im is not None]
    read = [cv2.imread(str(data_dir / "nir" / s), cv2.IMREAD_COLOR) for s in _NIR_SAMPLES]
    nir = [im for im in read if im is not None]
    if rows and nir:
        return rows, nir, "real (CRBD and CRDLD, NoIR samples)"
    return [_synthetic_field(i) for i in range(3)], [_synthetic_field(7)], "synthetic"


def _synthetic_field(seed: int) -> Any:
    """A 640x480 BGR field: green rows converging to a vanishing point on brown soil."""
    import numpy as np  # noqa: PLC0415

    rng = np.random.default_rng(seed)
    h, w = 480, 640
    v = np.arange(h, dtype=np.float64)[:, None]
    x = np.arange(w, dtype=np.float64)[None, :]
    spacing = 20.0 + 180.0 * v / h
    phase = (x - w / 2 + 30 * seed) / spacing
    plant = np.exp(-0.5 * ((phase - np.round(phase)) * spacing / (0.12 * spacing)) ** 2)
    soil = np.stack([60 + 0 * x + 0 * v, 90 + 0 * x + 0 * v, 120 + 0 * x + 0 * v], axis=2)
    green = np.array([40.0, 150.0, 60.0])
    img = soil * (1 - plant[..., None]) + green * plant[..., None] + rng.normal(0, 8, (h, w, 3))
    return np.clip(img, 0, 255).astype(np.uint8)


def _scaled(images: Sequence[Any], size: tuple[int, int]) -> list[Any]:
    import cv2  # noqa: PLC0415

    out = []
    for im in images:
        shrink = size[0] * size[1] < im.shape[0] * im.shape[1]
        interp = cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
        out.append(cv2.resize(im, size, interpolation=interp))
    return out


def _fps(fn: Callable[[Any], object], frames: Sequence[Any], plan: _Plan) -> tuple[float, float]:
    """(wall-clock FPS, CPU-time FPS): medians over the plan's repetitions."""
    fn(frames[0])  # warm-up: caches, lazy tables
    wall: list[float] = []
    cpu: list[float] = []
    budget = plan.seconds / plan.repeats
    for _ in range(plan.repeats):
        n = 0
        start, start_cpu = time.perf_counter(), time.thread_time()
        elapsed = 0.0
        while n < len(frames) or elapsed < budget:
            fn(frames[n % len(frames)])
            n += 1
            elapsed = time.perf_counter() - start
        wall.append(elapsed / n)
        cpu.append((time.thread_time() - start_cpu) / n)
    return 1.0 / statistics.median(wall), 1.0 / max(statistics.median(cpu), 1e-9)


def _algorithms() -> dict[str, Callable[[Any], object]]:
    from agents.vision import croprow, ndvi  # noqa: PLC0415

    return {
        "gndvi_mean": lambda f: ndvi.index_stats(f, "gndvi"),
        "gndvi_float64_baseline": ndvi.baseline_gndvi_mean,
        "croprow_thesis": lambda f: croprow.detect_rows(f, "thesis"),
        "croprow_default": croprow.detect_rows,
        "croprow_default_centre": _with_centre,
    }


def _with_centre(frame: Any) -> object:
    from agents.vision import croprow  # noqa: PLC0415

    det = croprow.detect_rows(frame)
    return det.model.centre if det.model is not None else None


def run_benchmark(
    quick: bool = False,
    data_dir: Path | None = None,
    resolutions: Sequence[tuple[int, int]] = RESOLUTIONS,
    algorithms: Sequence[str] = ALGORITHMS,
) -> tuple[list[BenchRow], str]:
    """Measure every algorithm at every resolution on one thread; (rows, input kind)."""
    import cv2  # noqa: PLC0415

    # --quick: two images a batch (a batch covers its images at least once: the thesis method
    # at 1080p takes ~40 ms a frame)
    plan = _Plan(seconds=0.06, repeats=3, frames=2) if quick else _Plan(seconds=1.5, repeats=7)
    rows_images, nir_images, kind = _load_images(data_dir or DEFAULT_DATA)
    funcs = _algorithms()
    unknown = [a for a in algorithms if a not in funcs]
    if unknown:
        raise ValueError(f"unknown algorithm(s) {unknown}; choose from {', '.join(ALGORITHMS)}")
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        out: list[BenchRow] = []
        for size in resolutions:
            crop_frames = _scaled(rows_images, size)
            nir_frames = _scaled(nir_images, size)
            for name in algorithms:
                frames = (nir_frames if name.startswith("gndvi") else crop_frames)[: plan.frames]
                wall, cpu = _fps(funcs[name], frames, plan)
                out.append(BenchRow(name, size[0], size[1], wall, cpu))
        return out, kind
    finally:
        cv2.setNumThreads(threads)


def json_rows(quick: bool = False, data_dir: Path | None = None) -> list[dict[str, Any]]:
    """The benchmark as JSON-ready rows ``{"algorithm", "width", "height", "fps"}`` (for a
    combined ``uav bench``)."""
    rows, _ = run_benchmark(quick=quick, data_dir=data_dir)
    return [asdict(r) for r in rows]


def format_table(rows: Sequence[BenchRow], cpu: bool = False) -> str:
    """A text table: one line per resolution, FPS per algorithm (wall clock, or the thread's
    CPU time with ``cpu``), GNDVI / baseline ratio."""
    sizes = list(dict.fromkeys((r.width, r.height) for r in rows))
    algos = list(dict.fromkeys(r.algorithm for r in rows))
    fps = {(r.algorithm, r.width, r.height): r.cpu_fps if cpu else r.fps for r in rows}
    head = f"{'resolution':>11} " + " ".join(f"{a:>22}" for a in algos)
    ratio = "gndvi_mean" in algos and "gndvi_float64_baseline" in algos
    lines = [head + (f" {'gndvi/base':>10}" if ratio else "")]
    for w, h in sizes:
        cells = " ".join(f"{fps.get((a, w, h), float('nan')):>22.1f}" for a in algos)
        line = f"{f'{w}x{h}':>11} {cells}"
        if ratio:
            line += f" {fps[('gndvi_mean', w, h)] / fps[('gndvi_float64_baseline', w, h)]:>9.1f}x"
        lines.append(line)
    return "\n".join(lines)


def _run(args: argparse.Namespace) -> int:
    data = Path(args.data) if args.data else None
    try:
        rows, kind = run_benchmark(quick=args.quick, data_dir=data)
    except ValueError as exc:
        print(f"uav: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({"rows": [asdict(r) for r in rows], "inputs": kind, "threads": 1}))
    else:
        print(f"frames per second, one thread, inputs: {kind}; wall clock:")
        print(format_table(rows))
        print("the thread's CPU time (what one free core gives):")
        print(format_table(rows, cpu=True))
    return 0


def add_parser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``uav bench vision [--json] [--quick] [--data DIR]``."""
    p = subparsers.add_parser("vision", help="FPS of GNDVI and crop-row detection, one thread")
    p.add_argument("--json", action="store_true", help='print {"rows": [...]} as JSON')
    p.add_argument("--quick", action="store_true", help="few short repetitions (for CI)")
    p.add_argument("--data", metavar="DIR", help=f"shared data folder (default {DEFAULT_DATA})")
    p.set_defaults(func=_run)
