"""The spray-rate prescription: from a vegetation index to a sprayer rate, and when to
tell the vehicle (a pure decision, no IO).

The curve is piecewise linear through ``points`` (index, rate), flat outside them; the
default gives stressed crop (low index) the most product, as variable-rate nitrogen
does. Readings are smoothed by a running median of ``window`` frames so that one noisy
frame does not toggle the pump, and a new ``spray`` command is due only when the smoothed
rate moved by ``min_change`` (the vehicle crossed into another zone) or the sprayer has to
go on or off.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

DEFAULT_CURVE = ((0.2, 1.0), (0.4, 0.6), (0.6, 0.2), (0.7, 0.0))


@dataclass(frozen=True)
class Curve:
    points: tuple[tuple[float, float], ...] = DEFAULT_CURVE

    def __post_init__(self) -> None:
        xs = [p[0] for p in self.points]
        if len(xs) < 1 or sorted(xs) != xs:
            raise ValueError("prescription points must be (index, rate) in increasing index")
        if any(not 0.0 <= p[1] <= 1.0 for p in self.points):
            raise ValueError("prescription rates must be in [0, 1]")

    def rate(self, index: float) -> float:
        xs = [p[0] for p in self.points]
        ys = [p[1] for p in self.points]
        return float(np.interp(index, xs, ys))

    @classmethod
    def parse(cls, text: str) -> Curve:
        """``"0.2:1,0.5:0.5,0.8:0"`` -> a curve."""
        try:
            pts = tuple((float(a), float(b)) for a, b in (p.split(":") for p in text.split(",")))
        except ValueError:
            raise ValueError(f"bad prescription {text!r}: expected INDEX:RATE,...") from None
        return cls(pts)


@dataclass
class Prescription:
    curve: Curve = field(default_factory=Curve)
    window: int = 5
    min_change: float = 0.1
    on_threshold: float = 0.05  # below this rate the sprayer is off
    _recent: deque[float] = field(default_factory=deque)
    commanded: float | None = None  # the rate last sent (None: nothing sent yet)

    def update(self, index_mean: float | None) -> float | None:
        """Feed one reading; the rate to command now, or None when nothing is due."""
        if index_mean is None:
            return None
        self._recent.append(index_mean)
        while len(self._recent) > self.window:
            self._recent.popleft()
        rate = self.curve.rate(float(np.median(list(self._recent))))
        rate = 0.0 if rate < self.on_threshold else round(rate, 3)
        last = self.commanded
        if last is None or abs(rate - last) >= self.min_change or (rate == 0.0) != (last == 0.0):
            self.commanded = rate
            return rate
        return None
