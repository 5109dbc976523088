"""Frames with no crop rows, for the crop-row detector's confidence: made here, and cut
from the shared data when it is there.

- made (``synthetic``): black, white and grey frames, bare soil with stones, tarmac, sky,
  a brick wall, colour noise, a lawn (green everywhere, no rows), a tree line against the
  sky (green stripes with sky between them: rows but for the sky);
- from ``../shared/data`` (``from_data``): the NoIR photos (the ISS's view of the Earth, an
  almost black frame, two plants under a blue filter), the field edges above the crop
  rows (CRDLD: above the labelled rows' vanishing point; CRBD's rows reach its images'
  top), and field frames thrown out of focus (Gaussian blur of an eighth of the
  frame's width: no row survives it, ``exp(-2 pi^2 sigma^2 / d^2) < 0.03`` at the widest
  spacing).

Importing this module is cheap (numpy and OpenCV load inside the functions).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np
    import numpy.typing as npt

    U8 = npt.NDArray[np.uint8]

NIR_PHOTOS = (
    "nir/astropi/photo_004.jpg",
    "nir/astropi/cslab3ogel_Files_RawData_raw_image_200.jpeg",
    "nir/infragram/blue-filtered-plant.jpeg",
    "nir/planthealth/infrablue.png",
)
EDGE_MIN_ROWS = 32  # a field edge thinner than this (source pixels) is not cut
THRESHOLD = 127  # a label pixel above this is a row
DEFOCUSED = 6  # field frames of each dataset thrown out of focus


def synthetic(seed: int = 0, width: int = 320, height: int = 240) -> dict[str, U8]:
    """(H, W, 3) uint8 BGR frames without crop rows, by name; deterministic per seed."""
    import cv2  # noqa: PLC0415
    import numpy as np  # noqa: PLC0415

    rng = np.random.default_rng(seed)
    shape = (height, width)

    def smooth(scale: int) -> npt.NDArray[np.float64]:
        small = rng.normal(0.0, 1.0, (max(height // scale, 2), max(width // scale, 2)))
        return np.asarray(cv2.resize(small, (width, height), interpolation=cv2.INTER_CUBIC))

    def frame(bgr: npt.NDArray[np.float64]) -> U8:
        return np.clip(np.rint(bgr), 0, 255).astype(np.uint8)

    v = np.linspace(0.0, 1.0, height)[:, None, None]
    soil = (
        np.array([60.0, 90.0, 130.0])
        * (1.0 + 0.25 * smooth(4) + 0.1 * rng.normal(0, 1, shape))[..., None]
    )
    stones = cv2.dilate((rng.random(shape) > 0.995).astype(np.uint8), np.ones((3, 3), np.uint8))
    soil[stones > 0] = 200.0
    tarmac = 90.0 + 12.0 * rng.normal(0, 1, shape) + 6.0 * smooth(8)
    sky = np.array([230.0, 180.0, 120.0]) - np.array([40.0, 20.0, 10.0]) * v
    wall = np.full((height, width, 3), (60.0, 80.0, 150.0))
    for y in range(0, height, 20):
        wall[y : y + 3] = 200.0
        for x in range(0 if (y // 20) % 2 else 20, width, 40):
            wall[y : y + 20, x : x + 3] = 200.0
    blades = cv2.GaussianBlur(rng.normal(0, 1, shape), (0, 0), 2.0)
    lawn = np.stack([50.0 + 10.0 * blades, 120.0 + 40.0 * blades, 60.0 + 15.0 * blades], axis=2)
    return {
        "black": np.zeros((height, width, 3), np.uint8),
        "white": np.full((height, width, 3), 255, np.uint8),
        "grey": np.full((height, width, 3), 128, np.uint8),
        "bare soil": frame(soil),
        "tarmac": frame(np.repeat(tarmac[..., None], 3, axis=2)),
        "sky": frame(sky + rng.normal(0, 2, (height, width, 3))),
        "brick wall": frame(wall + rng.normal(0, 6, wall.shape)),
        "colour noise": rng.integers(0, 256, (height, width, 3)).astype(np.uint8),
        "lawn": frame(lawn),
        "tree line": frame(_tree_line(rng, sky, rng.normal(0.0, 1.0, shape))),
    }


def _tree_line(
    rng: np.random.Generator, sky: npt.NDArray[np.float64], noise: npt.NDArray[np.float64]
) -> npt.NDArray[np.float64]:
    """A field's edge: three tree crowns a frame, dark green, against the sky (their gaps
    are sky down to the frame's bottom edge, as in CRDLD's edges above the rows)."""
    import cv2  # noqa: PLC0415
    import numpy as np  # noqa: PLC0415

    height, width = noise.shape
    img = np.broadcast_to(sky, (height, width, 3)).copy()
    x, y = np.arange(width)[None, :], np.arange(height)[:, None]
    period = width / 3.0
    crown = np.zeros((height, width), np.bool_)
    for c in (np.arange(-1, 5) * period + rng.uniform(0.0, period)).tolist():
        top, r = height * rng.uniform(0.1, 0.35), 0.38 * period
        crown |= (x - c) ** 2 / r**2 + (y - top - r) ** 2 / (1.6 * r) ** 2 < 1.0
        crown |= (np.abs(x - c) < r) & (y > top + r)
    leaves = cv2.GaussianBlur(noise, (0, 0), 1.5)
    green = np.stack([40.0 + 12.0 * leaves, 85.0 + 30.0 * leaves, 45.0 + 14.0 * leaves], axis=2)
    img[crown] = green[crown]
    out: npt.NDArray[np.float64] = img + rng.normal(0.0, 2.0, img.shape)
    return out


def from_data(data_dir: Path) -> dict[str, U8]:
    """The negatives cut from the shared data folder (whatever of it exists), by name."""
    out = _nir(data_dir)
    out.update(_crdld_edges(data_dir / "crdld-dev"))
    out.update(_defocused(data_dir))
    return out


def _nir(data_dir: Path) -> dict[str, U8]:
    import cv2  # noqa: PLC0415
    import numpy as np  # noqa: PLC0415

    out: dict[str, U8] = {}
    for rel in NIR_PHOTOS:
        img = cv2.imread(str(data_dir / rel), cv2.IMREAD_COLOR)
        if img is not None:
            small = cv2.resize(img, (640, 480), interpolation=cv2.INTER_AREA)
            out[f"NoIR {Path(rel).name}"] = np.asarray(small, np.uint8)
    return out


def _crdld_edges(root: Path) -> dict[str, U8]:
    """Above the vanishing point of the labelled rows (sky, trees, the far headland): 4:3
    windows of that strip at its left, middle and right, as a camera would frame them."""
    import cv2  # noqa: PLC0415
    import numpy as np  # noqa: PLC0415

    out: dict[str, U8] = {}
    for label_path in sorted((root / "label").glob("*.jpg")) if root.is_dir() else []:
        label = cv2.imread(str(label_path), cv2.IMREAD_GRAYSCALE)
        img = cv2.imread(str(root / "image" / label_path.name), cv2.IMREAD_COLOR)
        if label is None or img is None:
            continue
        rows = np.flatnonzero((label > THRESHOLD).any(axis=1))
        top = int(rows[0]) - 4 if rows.size else 0
        if top < EDGE_MIN_ROWS:
            continue
        width = top * 4 // 3
        starts = {"left": 0, "middle": (img.shape[1] - width) // 2, "right": img.shape[1] - width}
        for where, x0 in starts.items():
            window = img[:top, x0 : x0 + width]
            frame = cv2.resize(window, (320, 240))
            out[f"CRDLD {label_path.stem} edge {where}"] = np.asarray(frame, np.uint8)
    return out


def _defocused(data_dir: Path) -> dict[str, U8]:
    import cv2  # noqa: PLC0415
    import numpy as np  # noqa: PLC0415

    paths = sorted((data_dir / "crdld-dev" / "image").glob("*.jpg"))[:DEFOCUSED]
    paths += sorted((data_dir / "crbd-train" / "images").glob("crop_row_*"))[:DEFOCUSED]
    out: dict[str, U8] = {}
    for path in paths:
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is not None:
            sigma = img.shape[1] / 8.0
            blurred = cv2.GaussianBlur(img, (0, 0), sigma)
            out[f"defocused {path.stem}"] = np.asarray(blurred, np.uint8)
    return out
