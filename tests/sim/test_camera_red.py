"""The red band: co-registered with the NoIR frame, its NDVI is the ground truth."""

from __future__ import annotations

from functools import cache

import msgspec
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.vision import ndvi
from vehicles.sim.fieldmodel import FieldSpec, NdviSpec, Zone
from vehicles.sim.render import Renderer, View

R = msgspec.structs.replace


@cache
def default_renderer() -> Renderer:
    return Renderer(FieldSpec())


@settings(max_examples=30, deadline=None)
@given(
    north=st.floats(-4.0, 29.0),
    east=st.floats(-4.0, 7.0),
    alt=st.floats(0.2, 20.0),
    yaw=st.floats(-180.0, 180.0),
    tilt=st.floats(0.0, 60.0),
)
def test_ndvi_of_nir_and_red_is_the_truth(
    north: float, east: float, alt: float, yaw: float, tilt: float
) -> None:
    r = default_renderer()
    view = View(north, east, -alt, yaw, tilt)
    frames = r.render(view, 2.0, 3)
    assert frames.red.shape == (240, 320)
    assert frames.red.dtype == np.uint8
    stats = ndvi.ndvi_stats(frames.nir[:, :, 2], frames.red)
    truth = r.truth(view)
    assert stats.valid_pixels == truth.pixels  # no zero denominator anywhere
    assert stats.mean == pytest.approx(truth.mean, abs=1e-9)
    # pixel for pixel, sky included, and as GNDVI of the same capture
    per_pixel = ndvi.normalized_difference(frames.nir[:, :, 2], frames.red)
    assert np.allclose(per_pixel, r.truth_map(view), atol=1e-6)
    assert stats.mean == pytest.approx(ndvi.index_stats(frames.nir, "gndvi").mean, abs=1e-12)


def test_red_band_follows_the_zones_not_the_light() -> None:
    base = FieldSpec()
    spec = R(base, ndvi=NdviSpec(crop=0.62, soil=0.083, weed=0.47,
                                 zones=[Zone(ndvi=0.337, rect=(1.0, -1.0, 3.0, 4.0))]))  # fmt: skip
    r = Renderer(spec)
    view = View(2.0, 1.0, -2.0, 0.0, 15.0)
    period = spec.lighting.time_period_s
    bright, dim = r.render(view, period / 4), r.render(view, 3 * period / 4)
    assert np.array_equal(bright.red, dim.red)  # like the NoIR frame: no RGB light gain
    got = ndvi.ndvi_stats(bright.nir[:, :, 2], bright.red).mean
    assert abs(got - r.truth(view).mean) <= r.texture.max_pair_error + 1e-12
