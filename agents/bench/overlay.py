"""Crop-row failures: grouped by what their images show, and drawn over the frames.

CRDLD's images carry no per-image condition label, so a failure (an image scoring under
0.5) is put in the first group its image fits, measured on the lower two thirds (the
scored part): ``bare soil`` (under 3 % of the pixels green: chromatic excess green
``(2G - R - B) / (R + G + B)`` above 0.1), ``dense canopy`` (30 % or more green), ``hard
shadow`` (15 % or more of the pixels dark: no channel above 70), ``sparse seedlings``
(under 10 % green), ``bright light`` (3.5 % or more of the pixels white: every channel
above 200: sun flare, bright stones), else ``clear rows``.

An overlay is the frame with the ground truth in red and the detected rows in cyan (the
tracked centre row yellow), its name, score and confidence written on it; PNG, at most
320 pixels wide. ``typical`` tiles one failure per group (the group's median failure) into
one small picture, three tiles a row.

Importing this module is cheap (numpy and OpenCV load inside the functions).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Protocol


class Scored(Protocol):
    """What a failure table and an overlay need of a scored image."""

    @property
    def name(self) -> str: ...
    @property
    def path(self) -> Path: ...
    @property
    def score(self) -> float: ...
    @property
    def confidence(self) -> float: ...


GROUPS = ("bare soil", "dense canopy", "hard shadow", "sparse seedlings", "bright light",
          "clear rows")  # fmt: skip
GREEN = 0.1
DARK = 70
WHITE = 200
MAX_WIDTH = 320
TILE = 160  # px, the side of a tile of ``typical``
COLUMNS = 3


def group(frame: Any) -> str:
    """The failure group of a (H, W, 3) uint8 BGR frame, by what it shows (see above)."""
    import numpy as np  # noqa: PLC0415

    low = frame[frame.shape[0] // 3 :, :, :3].astype(np.float32)
    b, g, r = low[..., 0], low[..., 1], low[..., 2]
    green = float(((2.0 * g - r - b) / (r + g + b + 3.0) > GREEN).mean())
    dark = float((low.max(axis=2) <= DARK).mean())
    white = float((low.min(axis=2) > WHITE).mean())
    if green < 0.03:
        return "bare soil"
    if green >= 0.30:
        return "dense canopy"
    if dark >= 0.15:
        return "hard shadow"
    if green < 0.10:
        return "sparse seedlings"
    if white >= 0.035:
        return "bright light"
    return "clear rows"


def failure_lines(results: Sequence[Scored], right: float) -> list[str]:
    """Per group: images, how many fail (score < ``right``), their share, the mean score."""
    import cv2  # noqa: PLC0415

    counts: dict[str, list[float]] = {g: [] for g in GROUPS}
    for r in results:
        frame = cv2.imread(str(r.path), cv2.IMREAD_COLOR)
        if frame is not None:
            counts[group(frame)].append(r.score)
    failed = sum(sum(s < right for s in v) for v in counts.values())
    lines = [f"failures (score < {right:g}) by what the image shows: {failed} of {len(results)}"]
    lines.append(f"{'group':<17} {'images':>6} {'failed':>6} {'of failures':>11} {'mean':>6}")
    for name, scores in counts.items():
        if not scores:
            continue
        bad = sum(s < right for s in scores)
        share = bad / failed if failed else 0.0
        mean = sum(scores) / len(scores)
        lines.append(f"{name:<17} {len(scores):>6} {bad:>6} {share:>11.2f} {mean:>6.3f}")
    return lines


def draw(frame: Any, truth: Any, det: Any, text: str) -> Any:
    """The frame with the ground truth (red), the detected rows (cyan, centre yellow) and a
    caption, at most ``MAX_WIDTH`` wide: (h, w, 3) uint8."""
    import cv2  # noqa: PLC0415
    import numpy as np  # noqa: PLC0415

    out = frame[:, :, :3].copy()
    thick = max(1, out.shape[1] // 200)
    for row in truth.x:
        ok = np.isfinite(row)
        pts = np.stack([row[ok], truth.ys[ok]], axis=1).astype(np.int32)
        cv2.polylines(out, [np.ascontiguousarray(pts[::2])], False, (0, 0, 255), thick)
    for i, row in enumerate(det.rows):
        colour = (0, 255, 255) if i == det.centre else (255, 255, 0)
        cv2.polylines(out, [np.rint(row.points).astype(np.int32)], False, colour, thick)
    scale = min(1.0, MAX_WIDTH / out.shape[1])
    if scale < 1.0:
        size = (MAX_WIDTH, round(out.shape[0] * scale))
        out = cv2.resize(out, size, interpolation=cv2.INTER_AREA)
    cv2.rectangle(out, (0, 0), (out.shape[1], 16), (0, 0, 0), -1)
    cv2.putText(out, text, (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1)
    return out


def write(
    chosen: Sequence[Scored], out_dir: Path, see: Callable[[Scored], tuple[Any, Any, Any]]
) -> list[Path]:
    """One PNG per chosen result, ``NN_<name>.png`` worst first; ``see`` gives a result's
    frame, ground truth and detection. The paths written."""
    import cv2  # noqa: PLC0415

    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for rank, r in enumerate(chosen):
        frame, truth, det = see(r)
        caption = f"{r.name} {group(frame)}: score {r.score:.2f} conf {r.confidence:.2f}"
        path = out_dir / f"{rank:02d}_{r.name}.png"
        cv2.imwrite(str(path), draw(frame, truth, det, caption))
        written.append(path)
    return written


def typical(
    results: Sequence[Scored], right: float, see: Callable[[Scored], tuple[Any, Any, Any]]
) -> Any | None:
    """One tile per group with failures (score < ``right``): the group's median failure,
    drawn (``draw``, captioned with its name, group and score) and scaled to ``TILE`` px
    square, ``COLUMNS`` tiles a row in ``GROUPS`` order: (h, w, 3) uint8, or None without
    failures. ``see`` gives a result's frame, ground truth and detection."""
    import cv2  # noqa: PLC0415
    import numpy as np  # noqa: PLC0415

    failed: dict[str, list[Scored]] = {g: [] for g in GROUPS}
    for r in results:
        frame = cv2.imread(str(r.path), cv2.IMREAD_COLOR) if r.score < right else None
        if frame is not None:
            failed[group(frame)].append(r)
    tiles = []
    for name, members in failed.items():
        if not members:
            continue
        r = sorted(members, key=lambda m: m.score)[(len(members) - 1) // 2]
        frame, truth, det = see(r)
        img = draw(frame, truth, det, f"{r.name} {name}: {r.score:.2f}")
        tiles.append(cv2.resize(img, (TILE, TILE), interpolation=cv2.INTER_AREA))
    if not tiles:
        return None
    tiles += [np.zeros_like(tiles[0])] * (-len(tiles) % COLUMNS)
    rows = [np.hstack(tiles[i : i + COLUMNS]) for i in range(0, len(tiles), COLUMNS)]
    return np.vstack(rows)
