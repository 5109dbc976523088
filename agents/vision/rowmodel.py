"""The default crop-row detector: straight rows through a vanishing point, each fitted to its
plants, and the centre row followed where it bends.

Theory of operation
-------------------
Seen by a camera with no roll, parallel crop rows on flat ground are straight lines through
one vanishing point (at infinity for a nadir camera, near the top of the frame for a
field robot's forward camera) and cut every image row at equal steps ``d(v)`` that shrink
linearly towards the horizon. The detector works on the 320x240 work image (bigger frames
are area-averaged down first; the geometry scales back):

1. Vegetation (``vegetation``): 30 bands of 8 image rows, each 8x1 cell's chromatic excess
   green ``(2G - R - B) / (R + G + B)`` clipped at 0: soil, stones, straw and shadow count
   0, a plant counts by the share of the cell it covers, whatever its brightness.
2. The comb (``agents.vision.vanishing``): the straight rows through one vanishing point,
   equally spaced, whose pattern best explains the bands (a coherent matched filter over
   the convergence, the spacing and the slope). The convergence comes from the camera's
   tilt and field of view when they are known (``q_range``), else from the image.
3. Each row's own line (``agents.vision.rowlines``): the comb refitted to the plants'
   centroids, then every row alone, and each row's support: how much more vegetation its
   window holds than the gaps beside it, band by band.
4. The centre row followed band by band (``agents.vision.centreline``): it and the
   spacing may bend (a curving field, a slope), which a straight line cannot follow; this
   is the ``centre_x`` and ``spacing`` of the model (the CRBD result format).

Confidence is how much of the image the rows really show in: the mean share of the image
height over which the three best-shown rows have their own support (``SUPPORTED``),
mapped so that 0.3 of the height is 0 and 0.7 is 1, times how well a comb explains the
vegetation at all (``_confidence``). Rows lie on the ground: bands that show the sky
(``sky_bands``) hold none. Frames without rows (black, bare soil, tarmac, sky, a wall, a
lawn, noise, a tree line against the sky, NoIR photos, defocused fields) fall below 0.1.

Measured on the development data (``uav croprow score``): CRDLD's 100 development images
0.684 mean score (the periodic model before this one: 0.536); CRBD's 56 training images
0.843 mean CRDA.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache, cached_property

import cv2
import numpy as np
import numpy.typing as npt

from agents.vision import centreline, rowlines, vanishing
from agents.vision import spacing as spacing_model

WORK_WIDTH = 320
WORK_HEIGHT = 240
BAND_ROWS = 8
N_BANDS = WORK_HEIGHT // BAND_ROWS
KEEP = 0.75  # share of the work resolution the integer area-averaging may leave
MIN_SPACING_PX, MAX_SPACING_PX = 12.0, 240.0  # the centre row's spacing search, at the bottom
F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]
INTP = npt.NDArray[np.intp]
U8 = npt.NDArray[np.uint8]
U16 = npt.NDArray[np.uint16]
BAND_CENTRES: F64 = centreline.BAND_CENTRES
_DARK = 3 * BAND_ROWS * 4  # a black cell's index is 0, not noise / noise
# (excess green, brightness + _DARK, blue - red) from a cell's (B, G, R) sums
_CELL_MIX = np.array([[-1, 2, -1, 0], [1, 1, 1, _DARK], [1, 0, -1, 0]], dtype=np.float32)
MAX_ROWS = rowlines.MAX_ROWS  # rows reported on each side of the centre row
SUPPORTED = 0.4  # support at which a row really shows
CONFIDENCE_ROWS = 3  # the best-shown rows the confidence looks at
CONFIDENCE_FLOOR = 0.3  # share of the height that counts as nothing (0.7 counts as all)
CONTRAST_FULL = 0.3  # a row's contrast over its gaps at which its support is 1
VEG_FLOOR = 0.02  # window vegetation that counts as noise in the contrast's denominator
CONTRAST_BANDS = 5  # the contrast is averaged along the row over this many bands (40 px)
COMB_FLOOR, COMB_FULL = 0.08, 0.2  # the comb's coherent score that counts as none, as all
SKY_BRIGHT, SKY_BLUE = 140, 12  # a sky cell: mean channel above this, blue above red by this
SKY_SHARE = 0.2  # share of a band's cells that are sky at which the band is above the horizon


@dataclass(frozen=True)
class RowModel:
    """The rows found in one frame, in 320x240 work coordinates.

    ``confidence`` in [0, 1] (see the module's notes); ``comb``: the vanishing-point
    search's straight comb. ``row_offsets`` (K,) intp: the rows reported, 0 the one nearest
    the image centre, left negative; ``row_x`` (K, 30) float64: each one's own line at the
    band centres (``BAND_CENTRES``); ``row_support`` (K, 30) float64 in [0, 1]: per band, how
    much more vegetation the row's window holds than the gaps beside it (a row the comb
    draws over bare soil, or beside the last real one, has little).

    The followed centre row (the CRBD result format) is computed when first asked for:
    ``centre_x`` (240,) float64, x of the centre row per image row; ``spacing`` (240,)
    float64 >= 1, the spacing there; ``band_coherence`` (30,) float64 in [0, 1], how cleanly
    each 8-row band shows the comb around it. Steering needs only the rows, and the centre
    row costs as much again (``uav bench vision`` times both).
    """

    confidence: float
    comb: vanishing.Comb
    row_offsets: INTP
    row_x: F64
    row_support: F64
    profile: F32  # (30, 320) the mean-removed vegetation bands the centre row is followed in

    @cached_property
    def centre(self) -> centreline.Centreline:
        coarse = self.profile.reshape(N_BANDS // 2, 2, WORK_WIDTH).sum(axis=1)
        spacing = spacing_model.search(coarse, BAND_CENTRES, MIN_SPACING_PX, MAX_SPACING_PX)
        return centreline.follow(self.profile, spacing)

    @property
    def centre_x(self) -> F64:
        out: F64 = centreline.to_rows(self.centre.centre) + WORK_WIDTH / 2.0
        return out

    @property
    def spacing(self) -> F64:
        return np.maximum(centreline.to_rows(self.centre.spacing), 1.0)

    @property
    def band_coherence(self) -> F64:
        return self.centre.coherence


def _work_image(img: U8) -> U8:
    """The frame at 320x240: area-averaged down by the largest integer factor common to
    both axes (OpenCV's area resize is fast only for equal integer factors: 512x512 by
    (1, 2) takes 1.3 ms, by (2, 2) 0.09 ms), then bilinearly the rest (a factor under 2
    either way; the 4-row bands average what it leaves), or bilinearly up."""
    h, w = img.shape[:2]
    if (h, w) == (WORK_HEIGHT, WORK_WIDTH):
        return img
    f = _common_divisor(w, h)
    if f > 1:
        img = np.asarray(cv2.resize(img, (w // f, h // f), interpolation=cv2.INTER_AREA), np.uint8)
    if img.shape[:2] == (WORK_HEIGHT, WORK_WIDTH):
        return img
    return np.asarray(
        cv2.resize(img, (WORK_WIDTH, WORK_HEIGHT), interpolation=cv2.INTER_LINEAR), np.uint8
    )


@cache
def _common_divisor(w: int, h: int) -> int:
    """The largest integer f dividing both w and h that keeps at least ``KEEP`` of the work
    resolution on each axis (1 if none)."""
    fits = [
        f
        for f in range(2, min(w, h) + 1)
        if w % f == 0 and h % f == 0 and w / f >= KEEP * WORK_WIDTH and h / f >= KEEP * WORK_HEIGHT
    ]
    return max(fits, default=1)


def vegetation(frame: U8) -> F32:
    """(30, 320) float32 in [0, 2]: the vegetation index of each 8x1 cell (8 image rows, one
    column) of the 320x240 view of a (H, W, 3|4) uint8 frame.

    The index is chromatic excess green ``(2G - R - B) / (R + G + B)`` clipped at 0: soil,
    stones, straw and shadow all count 0, and a plant counts by the share of the cell it
    covers whatever its brightness (sun, shade, flare, a darker camera). Plain excess green
    weighs a sunlit leaf several times a shaded one and lets bright soil pull a row's centre
    (CRDLD development images: mean 0.494 -> 0.505 with the detector before this one)."""
    return _index(_cells(frame))


Cells = tuple[U16, U16, U16]


def _cells(frame: U8) -> Cells:
    """Per 8x1 cell of the 320x240 view, from its sums of B, G, R over its 8 rows, three
    (30, 320) uint16 planes: the excess green ``2G - R - B`` (0 where negative), the
    brightness ``B + G + R`` plus ``_DARK`` and ``B - R`` (0 where negative)."""
    img = np.ascontiguousarray(_work_image(frame[:, :, :3]))
    sums = np.add.reduce(img.reshape(N_BANDS, BAND_ROWS, WORK_WIDTH * 3), axis=1, dtype=np.uint16)
    # one pass of OpenCV's channel mix gives all three (the outer channels weigh alike in
    # the first two, so RGB frames index as BGR ones); integers, exact
    mixed = cv2.transform(sums.reshape(N_BANDS, WORK_WIDTH, 3), _CELL_MIX)
    exg, lit, blue = (np.asarray(c, np.uint16) for c in cv2.split(mixed))
    return exg, lit, blue


def _index(cells: Cells) -> F32:
    out: F32 = np.asarray(cv2.divide(cells[0], cells[1], dtype=cv2.CV_32F), np.float32)
    return out


def sky_bands(cells: Cells) -> npt.NDArray[np.bool_]:
    """(30,) the bands that show the sky: at least ``SKY_SHARE`` of their cells bright and
    bluer than red by ``SKY_BLUE`` (``_cells`` of a BGR frame). Crop rows lie on the ground,
    below the horizon: a row of trees against the sky at a field's edge has its gaps there,
    and a field seen towards the horizon has its sky above the rows, where none are."""
    _, lit, blue = cells
    bright = 3 * BAND_ROWS * SKY_BRIGHT + _DARK
    if not cv2.minMaxLoc(lit)[1] > bright:
        return np.zeros(N_BANDS, np.bool_)
    sky = (lit > bright) & (blue > BAND_ROWS * SKY_BLUE)
    out: npt.NDArray[np.bool_] = np.add.reduce(sky, axis=1) >= SKY_SHARE * WORK_WIDTH
    return out


def band_profiles(frame: U8) -> F32:
    """(30, 320) float32: ``vegetation`` with each band's mean removed."""
    return _mean_removed(vegetation(frame))


def _mean_removed(veg: F32) -> F32:
    out: F32 = veg - np.asarray(cv2.reduce(veg, 1, cv2.REDUCE_AVG), np.float32)
    return out


def fit_rows(frame: U8, q_range: tuple[float, float] | None = None) -> RowModel:
    """Fit the rows to a (H, W, 3|4) uint8 colour frame of any size. ``q_range``: the
    vanishing point's convergence to search (``agents.vision.vanishing``), from the camera
    when its tilt and field of view are known; None: any a ground camera can see."""
    cells = _cells(frame)
    veg = _index(cells)
    prof = _mean_removed(veg)
    comb = vanishing.search(prof, q_range)
    lines = rowlines.fit(veg, comb)
    support, along = _support(veg, lines)
    sky = sky_bands(cells)
    if sky.any():  # no row shows above the horizon
        support[:, sky] = 0.0
        along[:, sky] = 0.0
    return RowModel(
        confidence=_confidence(along, lines.x, comb.score),
        comb=comb,
        row_offsets=lines.ks,
        row_x=lines.x,
        row_support=support,
        profile=prof,
    )


def _support(veg: F32, lines: rowlines.Lines) -> tuple[F64, F64]:
    """(K, 30) each in [0, 1]: each row's window vegetation over the gaps' beside it (half a
    spacing away), ``(row - gaps) / (row + gaps + VEG_FLOOR)`` scaled by ``CONTRAST_FULL``,
    band by band, and averaged along the row over ``CONTRAST_BANDS`` bands (noise in a
    window is not a row; the confidence reads this one)."""
    if not len(lines.ks):
        return np.zeros((0, N_BANDS)), np.zeros((0, N_BANDS))
    half = 0.5 * lines.spacing[None, :]
    edges = np.concatenate([lines.x[:1] - half, 0.5 * (lines.x[1:] + lines.x[:-1]),
                            lines.x[-1:] + half])  # fmt: skip
    gaps = rowlines.masses(veg, edges, lines.spacing)
    beside = 0.5 * (gaps[:-1] + gaps[1:])
    contrast = (lines.mass - beside) / (lines.mass + beside + VEG_FLOOR)
    along = np.asarray(cv2.blur(contrast, (CONTRAST_BANDS, 1)), np.float64)
    scale = 1.0 / CONTRAST_FULL
    # np.minimum / np.maximum: np.clip's wrapper costs more than the work on (K, 30)
    return (np.minimum(np.maximum(contrast * scale, 0.0), 1.0),
            np.minimum(np.maximum(along * scale, 0.0), 1.0))  # fmt: skip


def _confidence(support: F64, x: F64, comb_score: float) -> float:
    """From the rows' support (K, 30) and x (K, 30) at the band centres: the mean share of
    the height where the three best-shown rows show inside the image (0.3 -> 0, 0.7 -> 1),
    times how well a comb of straight rows explains the vegetation at all (the search's
    coherent score: 0.08 -> 0, 0.2 -> 1; noise, a lawn, a NoIR photo stay below 0.13)."""
    if not len(x):
        return 0.0
    shown = (support >= SUPPORTED) & (x >= 0.0) & (x <= WORK_WIDTH - 1.0)
    top: list[int] = sorted(shown.sum(axis=1).tolist())[-CONFIDENCE_ROWS:]
    best = sum(top) / (len(top) * N_BANDS)
    rows = min(1.0, max(0.0, (best - CONFIDENCE_FLOOR) / (1.0 - 2.0 * CONFIDENCE_FLOOR)))
    comb = min(1.0, max(0.0, (comb_score - COMB_FLOOR) / (COMB_FULL - COMB_FLOOR)))
    return rows * comb
