"""Fitting the support plane: the table under objects from any viewpoint, not an object's face, not a plane
tilted between two parallel surfaces, and none where there is no support."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tsgrasp.geometry import invert, look_at, transform_points
from tsgrasp.geometry.plane import (
    Probe,
    SupportFitConfig,
    below_fraction,
    fit_support_plane,
    heights,
    local_normals,
    plane_from_height,
    plane_through,
    plane_to_world,
)


def patch(rng, n, centre, half, z, noise=0.0005):
    """``n`` world points on the square patch ``centre ± half`` at height ``z`` (millimetre-ish depth noise)."""
    xy = rng.uniform(-half, half, (n, 2)) + centre
    return np.c_[xy, np.full(n, z) + rng.normal(0, noise, n)]


def seen_from(T_world_cam, world):
    return transform_points(invert(T_world_cam), world)


def angle_deg(a, b):
    return float(np.degrees(np.arccos(min(1.0, abs(a[:3] @ b[:3])))))


@settings(max_examples=25, deadline=None)
@given(azimuth=st.floats(0, 2 * np.pi), elevation=st.floats(0.35, 1.5), distance=st.floats(0.4, 2.5),
       seed=st.integers(0, 1000))
def test_the_table_under_objects_is_found_from_any_viewpoint(azimuth, elevation, distance, seed):
    rng = np.random.default_rng(seed)
    eye = distance * np.array([np.cos(azimuth) * np.cos(elevation), np.sin(azimuth) * np.cos(elevation),
                               np.sin(elevation)])
    T_world_cam = look_at(eye, np.zeros(3))
    objects = [patch(rng, 600, rng.uniform(-0.2, 0.2, 2), 0.04, rng.uniform(0.03, 0.15)) for _ in range(5)]
    world = np.concatenate([patch(rng, 6000, np.zeros(2), 0.4, 0.0), *objects])
    plane = fit_support_plane(seen_from(T_world_cam, world))
    true = plane_from_height(T_world_cam, 0.0)
    assert plane is not None
    assert angle_deg(plane, true) < 0.2
    assert plane @ true > 0  # oriented the same way: the camera is above it
    assert abs(plane[3] - true[3]) < 0.002


def test_an_objects_face_with_the_table_seen_beyond_it_is_not_the_support():
    """A large box top holds more points than the visible table, but the table lies beyond it."""
    rng = np.random.default_rng(1)
    T_world_cam = look_at(np.array([0.0, -0.3, 0.8]), np.zeros(3))
    world = np.concatenate([patch(rng, 5000, np.zeros(2), 0.15, 0.12), patch(rng, 3000, np.zeros(2), 0.4, 0.0)])
    plane = fit_support_plane(seen_from(T_world_cam, world))
    assert plane is not None
    np.testing.assert_allclose(plane, plane_from_height(T_world_cam, 0.0), atol=2e-3)
    strict = SupportFitConfig(min_inlier_fraction=0.5)  # the table alone is too small for this
    assert fit_support_plane(seen_from(T_world_cam, world), strict) is None


def test_the_table_is_found_with_its_side_faces_and_a_floor_below_in_view():
    """Seen from a low elevation, the table's vertical side faces can hold as many points as its top (45 % on
    the benchmark's demo frames), and a floor may show under it: neither is a surface beyond the top that
    something could stand on within reach, so neither counts against it."""
    rng = np.random.default_rng(6)
    T_world_cam = look_at(np.array([0.0, -1.2, 0.45]), np.zeros(3))
    top = patch(rng, 4000, np.zeros(2), 0.5, 0.0)
    x = rng.uniform(-0.5, 0.5, 3500)
    side = np.c_[x, rng.normal(-0.5, 0.0005, len(x)), rng.uniform(-0.6, 0.0, len(x))]  # the face towards us
    floor = patch(rng, 1500, np.array([0.0, -0.8]), 0.3, -0.6)
    objects = patch(rng, 800, np.zeros(2), 0.1, 0.08)
    points = seen_from(T_world_cam, np.concatenate([top, side, floor, objects]))
    for up in (None, T_world_cam[2, :3]):
        plane = fit_support_plane(points, up=up)
        assert plane is not None
        np.testing.assert_allclose(plane, plane_from_height(T_world_cam, 0.0), atol=2e-3)
    # with more of the side than of the top in view, only the up direction tells them apart
    points = seen_from(T_world_cam, np.concatenate([top[:2500], side, objects]))
    np.testing.assert_allclose(fit_support_plane(points, up=T_world_cam[2, :3]), plane_from_height(T_world_cam, 0.0),
                               atol=2e-3)
    assert angle_deg(fit_support_plane(points), plane_from_height(T_world_cam, 0.0)) > 45


@pytest.mark.parametrize("floor_points", [2500, 5000])
def test_a_bin_floor_on_the_table_gives_one_of_the_two_parallel_planes_not_a_tilted_one(floor_points):
    """Found on generated bin scenes: a plane fitted to every point within 5 mm tilted by 1-1.5 degrees across
    a bin's floor and the table around it."""
    rng = np.random.default_rng(2)
    T_world_cam = look_at(np.array([0.1, -0.2, 0.5]), np.zeros(3))
    floor = patch(rng, floor_points, np.array([0.0, 0.0]), 0.12, 0.008)  # inside the bin, 8 mm above the table
    table = patch(rng, 6000, np.array([0.0, 0.0]), 0.3, 0.0)
    table = table[np.abs(table[:, :2]).max(axis=1) > 0.14]  # around the bin (its walls left out)
    plane = fit_support_plane(seen_from(T_world_cam, np.concatenate([floor, table])))
    assert plane is not None and angle_deg(plane, plane_from_height(T_world_cam, 0.0)) < 0.2
    height = min(abs(plane[3] - plane_from_height(T_world_cam, z)[3]) for z in (0.0, 0.008))
    assert height < 0.001


def test_side_by_side_a_bin_floor_and_the_table_give_a_plane_that_stays_between_them():
    """The known limit: with a bin's floor and the table seen side by side in like amounts, the fit may tilt
    across both (by about a degree here), but over the points seen it stays within a few millimetres of the
    8 mm between them."""
    rng = np.random.default_rng(5)
    T_world_cam = look_at(np.array([0.05, -0.25, 0.45]), np.zeros(3))
    floor = patch(rng, 3000, np.zeros(2), 0.12, 0.008, noise=0.001)
    table = patch(rng, 3000, np.array([0.23, 0.0]), 0.1, 0.0, noise=0.001)
    world = np.concatenate([floor, table])
    plane = fit_support_plane(seen_from(T_world_cam, world))
    assert plane is not None and angle_deg(plane, plane_from_height(T_world_cam, 0.0)) < 2.0
    # world height of the fitted plane under each seen point: the point's height minus its height above the plane
    under = world[:, 2] - heights(seen_from(T_world_cam, world), plane[None])[0] / (T_world_cam[2, :3] @ plane[:3])
    assert -0.004 < under.min() and under.max() < 0.012  # 8 mm apart, ±4 mm


def test_no_support_in_a_cloud_without_a_plane_and_clear_errors():
    rng = np.random.default_rng(3)
    ball = rng.normal(size=(5000, 3))
    ball = 0.1 * ball / np.linalg.norm(ball, axis=1, keepdims=True) + [0, 0, 0.6]  # a sphere's surface
    assert fit_support_plane(ball) is None
    assert fit_support_plane(np.zeros((2, 3))) is None
    with pytest.raises(ValueError, match=r"points must be \(N, 3\)"):
        fit_support_plane(np.zeros((10, 2)))
    with pytest.raises(ValueError, match=r"up must be a non-zero \(3,\) direction"):
        fit_support_plane(ball, up=np.zeros(3))
    with pytest.raises(ValueError, match="inlier_distance and score_distance must be > 0"):
        SupportFitConfig(inlier_distance=0.0)


def test_heights_of_the_plane_of_a_height_are_world_heights_and_the_plane_maps_to_the_world():
    rng = np.random.default_rng(4)
    T_world_cam = look_at(np.array([0.3, 0.2, 0.9]), np.zeros(3))
    world = rng.uniform(-0.5, 0.5, (50, 3))
    plane = plane_from_height(T_world_cam, 0.1)
    h = heights(seen_from(T_world_cam, world), plane[None])[0]
    np.testing.assert_allclose(h, world[:, 2] - 0.1, atol=1e-12)
    np.testing.assert_allclose(plane_to_world(plane, T_world_cam), [0, 0, 1, -0.1], atol=1e-12)
    tilted = np.array([0.6, 0.0, 0.8, 0.3])
    np.testing.assert_allclose(heights(world, plane_to_world(tilted, T_world_cam)[None]),
                               heights(seen_from(T_world_cam, world), tilted[None]), atol=1e-12)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_normals_estimated_on_demand_give_the_shares_beyond_of_all_normals_estimated_at_once(seed):
    """The probe estimates a point's normal only once some plane's band holds it; the share beyond each
    plane must be what the eager estimate of every normal gives (the fit's answer rests on it)."""
    rng = np.random.default_rng(seed)
    cloud = np.concatenate([patch(rng, 1500, np.zeros(2), 0.4, 0.0), patch(rng, 400, rng.uniform(-0.2, 0.2, 2),
                                                                            0.05, rng.uniform(0.02, 0.2))])
    cloud = seen_from(look_at(np.array([0.3, -0.2, 0.9]), np.zeros(3)), cloud)
    cfg = SupportFitConfig()
    planes, _ = plane_through(cloud[rng.integers(0, len(cloud), (64, 3))])
    probe = Probe(cloud[:300], cloud)
    lazy = np.concatenate([below_fraction(planes[i : i + 8], probe, cfg) for i in range(0, 64, 8)])
    hp = heights(cloud[:300], planes)
    band = (hp < -3 * cfg.inlier_distance) & (hp > -cfg.below_reach)
    parallel = np.abs(planes[:, :3] @ local_normals(cloud[:300], cloud).T) > np.cos(np.radians(30.0))
    np.testing.assert_array_equal(lazy, (band & parallel).mean(axis=1))
    assert probe.estimated == band.any(axis=0).sum()  # no normal outside every band was estimated
