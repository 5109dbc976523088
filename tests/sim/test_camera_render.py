"""The renderer: the line follower's camera model, determinism, and the truth of a frame."""

from __future__ import annotations

import math
from functools import cache

import msgspec
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.vision import follower, ndvi
from agents.vision.croprow import CropRow
from vehicles.sim.fieldmodel import FieldGeometry, FieldSpec, NdviSpec, Zone
from vehicles.sim.fieldtexture import CLASS_SKY, KIND_CROP
from vehicles.sim.render import Renderer, View, ground_homography

R = msgspec.structs.replace


@cache
def default_renderer() -> Renderer:
    return Renderer(FieldSpec())


@cache
def line_renderer() -> Renderer:
    """One straight, continuous row along north from (0, 0) on plain soil, even light."""
    base = FieldSpec()
    spec = R(
        base,
        rows=R(base.rows, count=1, length_m=12.0, bow_m=0.0, start_north_m=0.0),
        plants=R(
            base.plants,
            size_m=0.12,
            size_jitter=0.0,
            spacing_m=0.02,
            jitter_m=0.0,
            leaves=12,
            gap_probability=0.0,
            random_gaps=0,
            gaps=[],
        ),
        weeds=R(base.weeds, density_per_m2=0.0),
        soil=R(base.soil, texture=0.0, clods_per_m2=0.0),
        lighting=R(base.lighting, along=[], time_amplitude=0.0),
        camera=R(base.camera, noise=0.0),
        margin_m=2.0,
    )
    return Renderer(spec)


def over_row(s: float, row: int, right_m: float, yaw: float, alt: float = 2.0) -> View:
    geo = FieldGeometry(FieldSpec())
    north, east = geo.to_ned(s, float(geo.row_y(row, s)) - right_m)
    return View(float(north), float(east), -alt, yaw, 15.0)


@settings(max_examples=40, deadline=None)
@given(
    north=st.floats(-20, 20),
    east=st.floats(-20, 20),
    alt=st.floats(0.5, 30),
    yaw=st.floats(-180, 180),
    tilt=st.floats(0, 40),
    fov=st.floats(30, 90),
)
def test_ground_points_match_the_follower(
    north: float, east: float, alt: float, yaw: float, tilt: float, fov: float
) -> None:
    """Pixel -> ground is the follower's ``ground_points`` (body frame), turned by yaw."""
    spec = FieldSpec().camera
    cam = R(spec, fov_deg=fov)
    fcam = follower.Camera(spec.width_px, spec.height_px, fov, tilt, alt)
    px = np.array([[0.0, 239.0], [319.0, 239.0], [160.0, 120.0], [17.0, 201.0], [300.0, 150.0]])
    body, ok = follower.ground_points(fcam, px)
    h = ground_homography(cam, View(north, east, -alt, yaw, tilt))
    hom = np.c_[px, np.ones(len(px))] @ h.T
    ground = hom[:, :2] / hom[:, 2:]
    c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    expect_n = north + body[:, 0] * c - body[:, 1] * s
    expect_e = east + body[:, 0] * s + body[:, 1] * c
    assert ok[hom[:, 2] > 0].all()
    assert np.allclose(ground[ok, 0], expect_n[ok], atol=1e-6 * alt)
    assert np.allclose(ground[ok, 1], expect_e[ok], atol=1e-6 * alt)


def row_points(image: np.ndarray) -> np.ndarray:
    """(N, 2) x, y: the centre of the green pixels on every image row that has some."""
    img = image.astype(int)
    green = (img[:, :, 1] - img[:, :, 2]) > 40
    pts = [
        (float(np.flatnonzero(green[v]).mean()), float(v))
        for v in range(0, image.shape[0], 4)
        if green[v].sum() >= 3
    ]
    return np.array(pts)


@pytest.mark.parametrize(
    ("right_m", "heading_deg", "alt_m"),
    [(0.0, 0.0, 2.0), (0.3, 0.0, 2.0), (-0.25, 6.0, 2.0), (0.15, -10.0, 3.0), (0.4, 4.0, 1.5)],
)
def test_follower_projects_a_rendered_row_back(
    right_m: float, heading_deg: float, alt_m: float
) -> None:
    """A row ``right_m`` right of the camera turning ``heading_deg`` to the right is found
    there by the follower's pinhole projection of the rendered frame."""
    r = line_renderer()
    # the vehicle faces north - heading: the row (north) then turns right by heading
    view = View(5.0, -right_m, -alt_m, -heading_deg, 15.0)
    frame = r.render(view).rgb
    cam = follower.Camera(320, 240, 64.0, 15.0, alt_m)
    g = follower.pinhole_guidance(cam, CropRow(row_points(frame), 1.0, 0))
    assert g is not None
    assert g.heading_error_deg == pytest.approx(heading_deg, abs=0.3)
    # the follower's offset is the perpendicular distance from the camera to the row
    assert g.lateral_offset_m == pytest.approx(
        right_m * math.cos(math.radians(heading_deg)), abs=0.01
    )


def test_rows_appear_where_the_pinhole_model_puts_them() -> None:
    """Over row 1 of the default field at 2 m, the rows cross the centre image row one
    projected spacing apart, row 1 at the column its ground point projects to."""
    r = default_renderer()
    view = over_row(6.0, 1, 0.0, 0.0)
    frame = r.render(view).rgb
    classes = r.classes(view)
    crop_cols = np.flatnonzero((r.texture.class_kind[classes[110:130]] == KIND_CROP).any(axis=0))
    cam = follower.Camera(altitude_m=2.0)
    # the ground under the centre row: forward t sin b, a row at right offset x maps to
    # u = c_u + f x / t (pinhole); spacing 0.75 m
    f = cam.focal_px
    t = 2.0 / math.cos(math.radians(15.0))
    for k in (-1, 0, 1):
        u = cam.centre_px[0] + f * (k * 0.75) / t
        assert np.abs(crop_cols - u).min() < 4, (k, u)
    assert frame.shape == (240, 320, 3)
    assert frame.dtype == np.uint8


def test_render_is_deterministic() -> None:
    a = default_renderer()
    b = Renderer(FieldSpec())
    view = over_row(12.0, 2, 0.1, 3.0)
    fa, fb = a.render(view, 3.0, 7), b.render(view, 3.0, 7)
    assert np.array_equal(fa.rgb, fb.rgb)
    assert np.array_equal(fa.nir, fb.nir)
    other = Renderer(R(FieldSpec(), seed=2)).render(view, 3.0, 7)
    assert not np.array_equal(fa.rgb, other.rgb)


def test_time_gain_changes_rgb_only() -> None:
    r = default_renderer()
    view = over_row(3.0, 0, 0.0, 0.0)
    period = r.spec.lighting.time_period_s
    bright, dim = r.render(view, period / 4), r.render(view, 3 * period / 4)
    assert bright.rgb.mean() > dim.rgb.mean() * 1.1
    assert np.array_equal(bright.nir, dim.nir)


@pytest.mark.parametrize(
    "view",
    [
        over_row(2.0, 0, 0.0, 0.0),
        over_row(10.5, 2, 0.2, 10.0),  # the stressed band
        over_row(22.0, 1, -0.1, -5.0),  # the moderate patch
        over_row(24.0, 4, 0.0, 180.0, 4.0),  # the field's end, flying back
        View(0.0, 0.0, -0.1, 0.0, 15.0),  # at home, just off the ground
        View(-5.0, 12.0, -15.0, 45.0, 15.0),  # high, mostly off the texture
    ],
)
@pytest.mark.parametrize("index", ["gndvi", "infragram"])
def test_truth_is_what_ndvi_computes(view: View, index: ndvi.Index) -> None:
    r = default_renderer()
    nir = r.render(view).nir
    truth = r.truth(view)
    stats = ndvi.index_stats(nir, index)
    assert stats.valid_pixels == truth.pixels == 320 * 240
    assert stats.mean == pytest.approx(truth.mean, abs=1e-3)
    assert abs(stats.mean - truth.mean) <= truth.pair_error_bound + 1e-9
    # on the crop pixels the index is the zone's value
    per_pixel = ndvi.index_map(nir, index)
    crop = r.texture.class_kind[r.classes(view)] == KIND_CROP
    if crop.any():
        assert float(per_pixel[crop].mean()) == pytest.approx(truth.crop_mean, abs=1e-6)
    assert np.allclose(r.truth_map(view), per_pixel, atol=1e-6)


@settings(max_examples=30, deadline=None)
@given(
    s=st.floats(-4.0, 29.0),
    y=st.floats(-4.0, 7.0),
    alt=st.floats(0.2, 20.0),
    yaw=st.floats(-180.0, 180.0),
    roll=st.floats(-20.0, 20.0),
    pitch=st.floats(-20.0, 20.0),
)
def test_truth_matches_gndvi_anywhere(
    s: float, y: float, alt: float, yaw: float, roll: float, pitch: float
) -> None:
    base = default_renderer()
    r = unstabilised_renderer()
    north, east = base.geometry.to_ned(s, y)
    view = View(float(north), float(east), -alt, yaw, 15.0, roll, pitch)
    for renderer in (base, r):
        got = ndvi.index_stats(renderer.render(view).nir).mean
        assert got == pytest.approx(renderer.truth(view).mean, abs=1e-9)


@cache
def unstabilised_renderer() -> Renderer:
    base = default_renderer()
    spec = R(base.spec, camera=R(base.spec.camera, stabilised=False))
    return Renderer(spec, base.texture)


def test_nir_zones() -> None:
    r = default_renderer()
    for s, row, value in ((4.0, 1, 0.6), (10.5, 2, 0.3), (22.5, 0, 0.45)):
        view = over_row(s, row, 0.0, 0.0)
        truth = r.truth(view)
        assert truth.crop_mean == pytest.approx(value, abs=1e-9)
        per_pixel = ndvi.index_map(r.render(view).nir)
        crop = r.texture.class_kind[r.classes(view)] == KIND_CROP
        assert float(np.median(per_pixel[crop])) == pytest.approx(value, abs=1e-6)
        mean, share = truth.mean_above(0.2)
        assert mean == pytest.approx(truth.vegetation_mean)
        assert share == pytest.approx(truth.vegetation_fraction)
    assert r.truth(over_row(10.5, 1, 0.0, 0.0)).share("crop:stressed") > 0.05


def test_awkward_zone_values_stay_within_the_bound() -> None:
    base = FieldSpec()
    spec = R(
        base,
        rows=R(base.rows, length_m=6.0),
        ndvi=NdviSpec(crop=0.62, soil=0.083, weed=0.47,
                      zones=[Zone(ndvi=0.337, rect=(1.0, -1.0, 3.0, 4.0))]),
    )  # fmt: skip
    r = Renderer(spec)
    assert 0.0 < r.texture.max_pair_error < 1e-3
    for s in (0.5, 2.0, 4.5):
        view = over_row(s, 2, 0.0, 0.0)
        got = ndvi.index_stats(r.render(view).nir).mean
        assert abs(got - r.truth(view).mean) <= r.texture.max_pair_error


def test_horizon_shows_sky() -> None:
    base = FieldSpec()
    r = Renderer(R(base, camera=R(base.camera, stabilised=False)))
    view = View(5.0, 0.0, -2.0, 0.0, 15.0, pitch_deg=60.0)  # nose up 60 deg
    frames, classes = r.render(view), r.classes(view)
    sky = classes == CLASS_SKY
    assert 0.05 < sky.mean() < 0.95
    assert sky[0].all()
    assert not sky[-1].any()
    assert np.array_equal(frames.nir[sky][0], frames.nir[0, 0])
    assert r.truth(view).share("sky") == pytest.approx(float(sky.mean()))


def test_view_of_a_message_pose() -> None:
    from fabric.messages import Pose

    pose = Pose(north_m=1.0, east_m=2.0, down_m=-3.0, yaw_deg=10.0, gimbal_yaw_deg=5.0,
                tilt_deg=20.0, roll_deg=1.0, pitch_deg=2.0)  # fmt: skip
    assert View.of(pose) == View(1.0, 2.0, -3.0, 15.0, 20.0, 1.0, 2.0)
