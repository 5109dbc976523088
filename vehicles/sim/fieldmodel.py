"""The procedural field: its JSON schema, and the ground truth of its geometry.

Coordinates
-----------
*Field coordinates* ``(s, y)`` in metres: ``s`` along the rows from the first row's start,
``y`` across them, to the right of the row heading, from the first row's straight centre
line. Row ``k`` (0 = the first, the leftmost looking along the heading) has its centre at
``y = k * spacing_m + bow(s)``, ``bow(s) = bow_m * 4 (s / L) (1 - s / L)`` (a parabola: 0
at both ends, ``bow_m`` at mid-length, > 0 bows to the right), for ``0 <= s <= L``.
*Local NED* is the vehicle's frame (origin at its home, the EKF origin of the simulator):
the first row starts at ``(start_north_m, start_east_m)`` and runs along ``heading_deg``
(clockwise from north), so ``north = n0 + s cos h - y sin h``, ``east = e0 + s sin h +
y cos h``. The ground is the plane ``down = 0``.

Schema (every key optional; ``FieldSpec`` holds the defaults, which are the default field):

========== ==================================================================================
section    keys
========== ==================================================================================
(top)      ``name``, ``description``, ``seed`` (int), ``texture_m_per_px`` (0.01),
           ``margin_m`` (soil drawn around the rows)
rows       ``count``, ``spacing_m``, ``length_m``, ``heading_deg``, ``bow_m``,
           ``start_north_m``, ``start_east_m``
plants     ``size_m`` (canopy diameter), ``size_jitter`` (relative), ``spacing_m`` (along the
           row), ``jitter_m``, ``leaves``, ``gap_probability`` (a plant missing),
           ``random_gaps`` (count of missing stretches), ``gap_length_m`` [min, max],
           ``gaps`` [[row, start_m, length_m], ...], ``colour_bgr``, ``stressed_bgr``, ``nir``
weeds      ``density_per_m2``, ``size_m``, ``size_jitter``, ``colour_bgr``, ``nir``
soil       ``colour_bgr``, ``texture`` (relative brightness variation), ``grain_m``,
           ``clods_per_m2``, ``nir``
lighting   ``along`` [[s_m, gain], ...] (piecewise linear along the rows; both cameras),
           ``time_amplitude``, ``time_period_s`` (a sinusoidal gain in time; RGB only)
ndvi       the ground-truth index map: ``crop`` (outside every zone), ``soil``, ``weed``,
           ``zones`` [{``name``, ``ndvi``, ``rect`` [s0, y0, s1, y1] | ``polygon``
           [[s, y], ...]}] (later zones win; they set the crop plants' value)
camera     ``width_px``, ``height_px``, ``fov_deg`` (along the image height, as
           ``agents.vision.follower.Camera``), ``tilt_deg`` (forward from nadir), ``stabilised``
           (a gimbal cancels roll and pitch), ``follow_gimbal`` (tilt = 90 + gimbal pitch),
           ``noise`` (RGB sensor noise, std dev in grey levels)
========== ==================================================================================

``nir`` values are the near-infrared brightness (0..255) a NoIR camera records of that
surface in full light; colours are BGR 0..255. Index values whose ``(1 - v) / (1 + v)`` is
a fraction with a small denominator (0.1, 0.3, 0.45, 0.5, 0.6: the defaults) are drawn
exactly; others within ``FieldTexture.max_pair_error`` (< 1e-3, see
``vehicles.sim.fieldtexture``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import msgspec
import numpy as np
import numpy.typing as npt
from msgspec import Meta, Struct

from vehicles.sim.errors import SimError
from vehicles.sim.field import load_field

F64 = npt.NDArray[np.float64]
Bgr = tuple[
    Annotated[float, Meta(ge=0, le=255)],
    Annotated[float, Meta(ge=0, le=255)],
    Annotated[float, Meta(ge=0, le=255)],
]
Index = Annotated[float, Meta(ge=-1.0, le=1.0)]
Level = Annotated[float, Meta(ge=1, le=255)]
Positive = Annotated[float, Meta(gt=0)]
NonNeg = Annotated[float, Meta(ge=0)]
Fraction = Annotated[float, Meta(ge=0, le=1)]


class RowsSpec(Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    count: Annotated[int, Meta(ge=1, le=200)] = 5
    spacing_m: Annotated[float, Meta(gt=0.05, le=10)] = 0.75
    length_m: Annotated[float, Meta(gt=0.5, le=1000)] = 25.0
    heading_deg: float = 0.0
    bow_m: Annotated[float, Meta(ge=-20, le=20)] = 0.15
    start_north_m: float = 4.0
    start_east_m: float = 0.0


class PlantsSpec(Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    size_m: Annotated[float, Meta(gt=0.01, le=3)] = 0.26
    size_jitter: Fraction = 0.2
    spacing_m: Annotated[float, Meta(gt=0.02, le=10)] = 0.2
    jitter_m: NonNeg = 0.02
    leaves: Annotated[int, Meta(ge=1, le=16)] = 6
    gap_probability: Fraction = 0.03
    random_gaps: Annotated[int, Meta(ge=0, le=1000)] = 4
    gap_length_m: tuple[NonNeg, NonNeg] = (0.5, 1.4)
    gaps: list[tuple[Annotated[int, Meta(ge=0)], float, NonNeg]] = msgspec.field(
        default_factory=lambda: [(2, 15.0, 1.0)]
    )
    colour_bgr: Bgr = (40.0, 150.0, 65.0)
    stressed_bgr: Bgr = (40.0, 145.0, 120.0)
    nir: Level = 205.0


class WeedsSpec(Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    density_per_m2: Annotated[float, Meta(ge=0, le=500)] = 0.8
    size_m: Annotated[float, Meta(gt=0.005, le=1)] = 0.08
    size_jitter: Fraction = 0.4
    colour_bgr: Bgr = (55.0, 135.0, 85.0)
    nir: Level = 180.0


class SoilSpec(Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    colour_bgr: Bgr = (70.0, 100.0, 135.0)
    texture: Fraction = 0.16
    grain_m: Annotated[float, Meta(gt=0.005, le=5)] = 0.05
    clods_per_m2: Annotated[float, Meta(ge=0, le=2000)] = 25.0
    nir: Level = 120.0


class LightingSpec(Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    along: list[tuple[float, Annotated[float, Meta(gt=0, le=4)]]] = msgspec.field(
        default_factory=lambda: [(0.0, 1.0), (10.0, 0.8), (16.0, 1.05), (25.0, 0.95)]
    )
    time_amplitude: Annotated[float, Meta(ge=0, lt=1)] = 0.08
    time_period_s: Positive = 30.0


class Zone(Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    ndvi: Index
    name: str = ""
    rect: tuple[float, float, float, float] | None = None
    polygon: list[tuple[float, float]] | None = None

    def __post_init__(self) -> None:
        if (self.rect is None) == (self.polygon is None):
            raise ValueError(f"zone {self.name!r} needs exactly one of rect, polygon")
        if self.polygon is not None and len(self.polygon) < 3:
            raise ValueError(f"zone {self.name!r}: a polygon needs 3 or more points")

    def vertices(self) -> F64:
        """(N, 2) float64 (s, y) corners in field metres."""
        if self.rect is not None:
            s0, y0, s1, y1 = self.rect
            return np.array([[s0, y0], [s1, y0], [s1, y1], [s0, y1]], dtype=np.float64)
        return np.asarray(self.polygon, dtype=np.float64)


class NdviSpec(Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    crop: Index = 0.6
    soil: Index = 0.1
    weed: Index = 0.5
    zones: list[Zone] = msgspec.field(
        default_factory=lambda: [
            Zone(name="stressed", ndvi=0.3, rect=(8.0, -0.5, 13.0, 3.5)),
            Zone(
                name="moderate",
                ndvi=0.45,
                polygon=[(18.0, -0.5), (25.5, -0.5), (25.5, 1.9), (20.0, 1.9)],
            ),
        ]
    )


class CameraSpec(Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    width_px: Annotated[int, Meta(ge=8, le=4096)] = 320
    height_px: Annotated[int, Meta(ge=8, le=4096)] = 240
    fov_deg: Annotated[float, Meta(gt=1, lt=150)] = 64.0
    tilt_deg: Annotated[float, Meta(ge=0, lt=80)] = 15.0
    stabilised: bool = True
    follow_gimbal: bool = False
    noise: Annotated[float, Meta(ge=0, le=50)] = 2.0


class FieldSpec(Struct, forbid_unknown_fields=True, frozen=True, kw_only=True):
    """A whole field description; see the module docstring."""

    name: str = "default"
    description: str = ""
    seed: int = 1
    texture_m_per_px: Annotated[float, Meta(ge=0.002, le=0.2)] = 0.01
    margin_m: Annotated[float, Meta(ge=0, le=100)] = 3.0
    rows: RowsSpec = RowsSpec()
    plants: PlantsSpec = PlantsSpec()
    weeds: WeedsSpec = WeedsSpec()
    soil: SoilSpec = SoilSpec()
    lighting: LightingSpec = LightingSpec()
    ndvi: NdviSpec = NdviSpec()
    camera: CameraSpec = CameraSpec()


def parse_field(spec: Any, source: str = "field") -> FieldSpec:
    """A field description (a JSON object) as a ``FieldSpec``; SimError naming the key."""
    try:
        return msgspec.convert(spec, FieldSpec)
    except msgspec.ValidationError as exc:
        raise SimError(f"{source}: {exc}") from None


def default_field() -> FieldSpec:
    """The default field: ``FieldSpec()``, written out in ``vehicles/sim/fields/default.json``
    (a test keeps the two equal)."""
    return FieldSpec()


def load_field_spec(path: str | Path) -> FieldSpec:
    """Read, check and parse a field file; SimError with one sentence otherwise."""
    return parse_field(load_field(path), f"field {path}")


@dataclass(frozen=True, slots=True)
class CrossTrack:
    """Where a point is relative to the nearest row: ``row`` index, ``offset_m`` (> 0: the
    point is right of the row's centre line, looking along the heading), ``along_m`` (s)."""

    row: int
    offset_m: float
    along_m: float


class FieldGeometry:
    """Ground-truth geometry of a field: rows, ends, zones, lighting, NED <-> field."""

    def __init__(self, spec: FieldSpec) -> None:
        self.spec = spec
        r = spec.rows
        h = math.radians(r.heading_deg)
        self._cos, self._sin = math.cos(h), math.sin(h)
        self.origin_ne = (r.start_north_m, r.start_east_m)
        self.length_m = r.length_m
        self.row_count = r.count

    # ---- frames --------------------------------------------------------------------

    def to_ned(self, s: F64 | float, y: F64 | float) -> tuple[F64, F64]:
        """North, east metres of field points (arrays broadcast)."""
        s, y = np.asarray(s, np.float64), np.asarray(y, np.float64)
        n0, e0 = self.origin_ne
        return n0 + s * self._cos - y * self._sin, e0 + s * self._sin + y * self._cos

    def to_field(self, north: F64 | float, east: F64 | float) -> tuple[F64, F64]:
        """Field (s, y) metres of NED points (arrays broadcast)."""
        dn = np.asarray(north, np.float64) - self.origin_ne[0]
        de = np.asarray(east, np.float64) - self.origin_ne[1]
        return dn * self._cos + de * self._sin, -dn * self._sin + de * self._cos

    def field_to_ned_matrix(self) -> F64:
        """(3, 3) float64 affine map of homogeneous (s, y, 1) to (north, east, 1)."""
        n0, e0 = self.origin_ne
        c, s = self._cos, self._sin
        return np.array([[c, -s, n0], [s, c, e0], [0.0, 0.0, 1.0]])

    # ---- rows ----------------------------------------------------------------------

    def bow(self, s: F64 | float) -> F64:
        """Lateral offset (m) of every row's centre line from straight at ``s``."""
        u = np.asarray(s, np.float64) / self.length_m
        return self.spec.rows.bow_m * 4.0 * u * (1.0 - u)

    def bow_slope(self, s: F64 | float) -> F64:
        """d bow / d s at ``s``."""
        u = np.asarray(s, np.float64) / self.length_m
        return self.spec.rows.bow_m * 4.0 * (1.0 - 2.0 * u) / self.length_m

    def row_y(self, row: int, s: F64 | float) -> F64:
        """Field y (m) of row ``row``'s centre line at ``s``."""
        return row * self.spec.rows.spacing_m + self.bow(s)

    def centreline(self, row: int, step_m: float = 0.1) -> F64:
        """(N, 2) float64 (north_m, east_m) along row ``row`` from its start to its end."""
        self._check_row(row)
        n = max(2, math.ceil(self.length_m / step_m) + 1)
        s = np.linspace(0.0, self.length_m, n)
        north, east = self.to_ned(s, self.row_y(row, s))
        return np.stack([north, east], axis=1)

    def centrelines(self, step_m: float = 0.1) -> list[F64]:
        """Every row's centre line, first to last (see ``centreline``)."""
        return [self.centreline(k, step_m) for k in range(self.row_count)]

    def row_ends(self, row: int) -> tuple[tuple[float, float], tuple[float, float]]:
        """(north_m, east_m) of row ``row``'s start (s = 0) and end (s = length)."""
        self._check_row(row)
        line = self.centreline(row, self.length_m)
        return (float(line[0, 0]), float(line[0, 1])), (float(line[-1, 0]), float(line[-1, 1]))

    def cross_track(self, north: float, east: float) -> CrossTrack:
        """The nearest row to a NED point and the signed distance to its centre line (exact
        to second order in the bow's slope, ~1e-5 m for the default field)."""
        s, y = (float(v) for v in self.to_field(north, east))
        sc = min(max(s, 0.0), self.length_m)
        lateral = y - float(self.bow(sc))
        row = min(max(round(lateral / self.spec.rows.spacing_m), 0), self.row_count - 1)
        off = (lateral - row * self.spec.rows.spacing_m) * math.cos(
            math.atan(float(self.bow_slope(sc)))
        )
        return CrossTrack(row=row, offset_m=off, along_m=s)

    def _check_row(self, row: int) -> None:
        if not 0 <= row < self.row_count:
            raise IndexError(f"row {row} is not in 0..{self.row_count - 1}")

    # ---- truth and light -----------------------------------------------------------

    def crop_index(self, s: F64 | float, y: F64 | float) -> F64:
        """The crop plants' true index at field points: the last zone holding the point,
        else ``ndvi.crop`` (arrays broadcast)."""
        s, y = np.broadcast_arrays(np.asarray(s, np.float64), np.asarray(y, np.float64))
        out = np.full(s.shape, self.spec.ndvi.crop, dtype=np.float64)
        for zone in self.spec.ndvi.zones:
            out[inside_polygon(zone.vertices(), s, y)] = zone.ndvi
        return out

    def light_gain(self, s: F64 | float) -> F64:
        """The along-field illumination gain at ``s`` (1 without ``lighting.along``)."""
        pts = self.spec.lighting.along
        if not pts:
            return np.ones_like(np.asarray(s, np.float64))
        xs = np.array([p[0] for p in pts])
        order = np.argsort(xs, kind="stable")
        gs = np.array([p[1] for p in pts])[order]
        return np.asarray(np.interp(np.asarray(s, np.float64), xs[order], gs), np.float64)

    def time_gain(self, time_s: float) -> float:
        """The RGB camera's illumination gain at simulated time ``time_s``."""
        light = self.spec.lighting
        return 1.0 + light.time_amplitude * math.sin(2.0 * math.pi * time_s / light.time_period_s)

    def extent(self) -> tuple[float, float, float, float]:
        """(s_min, y_min, s_max, y_max) metres of the drawn texture: rows plus margin."""
        r, m = self.spec.rows, self.spec.margin_m
        bow_lo, bow_hi = min(0.0, r.bow_m), max(0.0, r.bow_m)
        width = (r.count - 1) * r.spacing_m
        return (
            -m,
            bow_lo - m - r.spacing_m / 2,
            r.length_m + m,
            width + bow_hi + m + r.spacing_m / 2,
        )


def inside_polygon(poly: F64, s: F64, y: F64) -> npt.NDArray[np.bool_]:
    """Boolean mask of the points (s, y) inside the polygon ``poly`` (N, 2) (even-odd)."""
    inside = np.zeros(np.shape(s), dtype=bool)
    n = len(poly)
    for i in range(n):
        (s1, y1), (s2, y2) = poly[i], poly[(i + 1) % n]
        if y1 == y2:
            continue
        crosses = (y1 > y) != (y2 > y)
        s_at = s1 + (y - y1) * (s2 - s1) / (y2 - y1)
        inside ^= crosses & (s < s_at)
    return inside
