"""Seafloor plane fit and burial measures against known geometry."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from poseidon.aggregate.burial import (
    burial_measures,
    fit_plane,
    floor_frame,
    object_in_floor,
    orient_towards,
)
from poseidon.aggregate.measures import axis_tilt, buried_volume_fraction
from poseidon.geometry.transforms import make_T


def test_plane_fit_recovers_a_known_tilt():
    rng = np.random.default_rng(0)
    tilt = np.radians(12.0)
    n_true = np.array([np.sin(tilt), 0, np.cos(tilt)])
    xy = rng.uniform(-2, 2, (3000, 2))
    u = np.cross(n_true, [0, 1, 0])
    pts = xy[:, :1] * u + xy[:, 1:] * np.array([0, 1, 0]) + 0.5 * n_true
    pts += rng.normal(scale=0.01, size=(len(pts), 1)) * n_true
    junk = rng.uniform(-2, 2, (600, 3)) + [0, 0, 1.0]  # an object standing on the floor
    plane = fit_plane(np.vstack([pts, junk]), threshold=0.05)
    plane = orient_towards(plane, np.array([[0, 0, 5.0]]))
    angle = np.degrees(np.arccos(np.clip(plane.normal @ n_true, -1, 1)))
    assert angle < 0.5
    assert plane.distance(np.array([0.5 * n_true]))[0] == pytest.approx(0.0, abs=0.005)
    assert plane.inliers[:3000].mean() > 0.98


def test_normal_turned_towards_the_cameras():
    pts = np.column_stack([np.random.default_rng(1).uniform(-1, 1, (200, 2)), np.zeros(200)])
    plane = fit_plane(pts)
    assert orient_towards(plane, np.array([[0, 0, -3.0]])).normal[2] == pytest.approx(-1.0)
    assert orient_towards(plane, np.array([[0, 0, 3.0]])).normal[2] == pytest.approx(1.0)


def test_burial_depth_of_a_known_pose_is_exact():
    box = trimesh.creation.box(extents=(0.4, 0.6, 1.0))
    # tilted 30 degrees about x, centre 0.1 m above a floor that is itself tilted in the world
    R = Rotation.from_euler("x", 30, degrees=True).as_matrix()
    T_obj2floor = make_T(R, [0, 0, 0.1])
    T_floor2world = make_T(Rotation.from_euler("y", 20, degrees=True).as_matrix(), [1, 2, 3])
    T_obj2world = T_floor2world @ T_obj2floor
    m = burial_measures(box, object_in_floor(T_obj2world, T_floor2world))
    # lowest corner: -(0.3 sin30 + 0.5 cos30) + 0.1
    expected = 0.3 * np.sin(np.radians(30)) + 0.5 * np.cos(np.radians(30)) - 0.1
    assert m["burial_depth_m"] == pytest.approx(expected, abs=1e-12)
    assert m["oriented_height_m"] == pytest.approx(2 * (expected + 0.1), abs=1e-12)
    assert m["burial_ratio"] == pytest.approx(expected / (2 * (expected + 0.1)))
    assert m["tilt_deg"] == pytest.approx(30.0)


def test_object_above_the_floor_is_not_buried():
    box = trimesh.creation.box(extents=(0.4, 0.4, 0.4))
    m = burial_measures(box, make_T(np.eye(3), [0, 0, 0.25]))
    assert m["burial_depth_m"] == 0.0 and m["buried_volume_fraction"] == 0.0


def test_buried_volume_fraction_of_a_half_buried_cylinder():
    cyl = trimesh.creation.cylinder(radius=0.3, height=1.0, sections=128)
    assert buried_volume_fraction(cyl, make_T(np.eye(3), [0, 0, 0.0])) == pytest.approx(0.5)
    assert buried_volume_fraction(cyl, make_T(np.eye(3), [0, 0, 0.25])) == pytest.approx(0.25)
    lying = make_T(Rotation.from_euler("x", 90, degrees=True).as_matrix(), [0, 0, 0.0])
    assert buried_volume_fraction(cyl, lying) == pytest.approx(0.5, abs=1e-3)
    assert axis_tilt(lying) == pytest.approx(np.pi / 2)


def test_floor_frame_puts_the_anchor_on_the_plane():
    pts = np.column_stack([np.random.default_rng(2).uniform(-1, 1, (300, 2)), np.full(300, 0.2)])
    plane = orient_towards(fit_plane(pts), np.array([[0, 0, 4.0]]))
    T = floor_frame(plane, np.array([0.3, -0.1, 0.9]))
    np.testing.assert_allclose(T[:3, 3], [0.3, -0.1, 0.2], atol=1e-9)
    np.testing.assert_allclose(T[:3, 2], [0, 0, 1], atol=1e-9)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
