"""Latency summaries: p50, mean and p99 of a sample, in milliseconds; a latency table's row."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import msgspec


class Summary(msgspec.Struct, frozen=True):
    """``n`` values summarised; every figure is NaN when ``n`` is 0."""

    n: int
    p50: float
    mean: float
    p99: float


def percentile(ordered: list[float], q: float) -> float:
    """The ``q`` quantile (0..1) of ``ordered`` (sorted), linearly interpolated."""
    if not ordered:
        return math.nan
    pos = q * (len(ordered) - 1)
    lo = math.floor(pos)
    hi = min(lo + 1, len(ordered) - 1)
    return ordered[lo] + (ordered[hi] - ordered[lo]) * (pos - lo)


def summarize(values: Iterable[float]) -> Summary:
    ordered = sorted(values)
    if not ordered:
        return Summary(0, math.nan, math.nan, math.nan)
    mean = sum(ordered) / len(ordered)
    return Summary(len(ordered), percentile(ordered, 0.5), mean, percentile(ordered, 0.99))


def as_dict(summary: Summary) -> dict[str, float | None]:
    """``{"p50", "mean", "p99"}`` rounded to microseconds (None for NaN: valid JSON)."""
    out: dict[str, float | None] = {}
    for name in ("p50", "mean", "p99"):
        value = getattr(summary, name)
        out[name] = None if math.isnan(value) else round(value, 3)
    return out


@dataclass
class Row:
    agents: int
    messages: int
    floor: Summary
    executed: Summary
    acked: Summary
    delivered: Summary
    lost: int = 0  # commands without an executed record or a done ack
    floor_lost: int = 0
    thesis: dict[str, Summary] = field(default_factory=dict)  # executed, acked
    signed: Summary | None = None  # executed, for signed commands
    signed_delivered: Summary | None = None
    unsigned_mixed: Summary | None = None  # executed, the unsigned ones beside the signed
    unsigned_mixed_delivered: Summary | None = None
    signing_paired_us: float = float("nan")  # median of signed - the unsigned just before

    @property
    def signing_added_us(self) -> float:
        """What signing adds to executed at p50 (same run), in microseconds."""
        if self.signed is None:
            return float("nan")
        unsigned = self.unsigned_mixed or self.executed
        return (self.signed.p50 - unsigned.p50) * 1000.0

    @property
    def ratio(self) -> float:
        return self.executed.p50 / self.floor.p50 if self.floor.p50 > 0 else float("nan")

    def as_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "agents": self.agents, "messages": self.messages,
            "executed_ms": as_dict(self.executed), "acked_ms": as_dict(self.acked),
            "floor_ms": as_dict(self.floor), "ratio_p50": round(self.ratio, 3),
            "delivered_ms": as_dict(self.delivered),
            "lost": self.lost, "floor_lost": self.floor_lost,
        }  # fmt: skip
        for name, summary in self.thesis.items():
            out[f"thesis_{name}_ms"] = as_dict(summary)
        if self.signed is not None:
            out["signed_executed_ms"] = as_dict(self.signed)
            out["signing_added_us_p50"] = round(self.signing_added_us, 1)
            paired = self.signing_paired_us
            out["signing_paired_us_median"] = None if math.isnan(paired) else round(paired, 1)
            if self.unsigned_mixed is not None:
                out["unsigned_mixed_executed_ms"] = as_dict(self.unsigned_mixed)
        return out
