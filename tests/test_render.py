"""The offscreen renderer: OpenCV projection to the pixel, metric depth, occlusion-aware masks,
vertex colours and textures, inverse-square lighting, camera-frame normals."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from PIL import Image

from poseidon.geometry.render import Light, Renderer
from poseidon.geometry.transforms import make_T

W, H = 320, 240
# Non-integer principal point and fx != fy, so that any half-pixel or axis slip shows.
K = np.array([[300.0, 0.0, 157.3], [0.0, 310.0, 123.6], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def renderer():
    with Renderer(W, H) as r:
        yield r


def _project(p: np.ndarray) -> np.ndarray:
    return np.array([K[0, 0] * p[0] / p[2] + K[0, 2], K[1, 1] * p[1] / p[2] + K[1, 2]])


def _coloured(mesh: trimesh.Trimesh, rgb) -> trimesh.Trimesh:
    mesh.visual.vertex_colors = [*rgb, 255]
    return mesh


@pytest.mark.parametrize("centre", [(0.0, 0.0, 2.0), (0.35, -0.25, 2.5), (-0.6, 0.45, 3.0)])
def test_sphere_centroid_lands_on_projected_centre(renderer, centre):
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    out = renderer.render([sphere], [make_T(np.eye(3), centre)], K, flat=True)
    v, u = np.nonzero(out.masks[0])
    assert len(u) > 60
    error = np.hypot(u.mean() - _project(np.array(centre))[0], v.mean() - _project(centre)[1])
    # Half a pixel is the size of the classic OpenGL/OpenCV pixel-centre slip.
    assert error < 0.2


def test_box_corner_lands_on_its_pixel(renderer):
    # Place the fronto-parallel face (z = 1.9) so that its top-left corner projects to
    # (133.25, 97.25): pixels are covered where their centre is inside, so the first covered
    # column and row are 134 and 98; a half-pixel slip would make them 133 and 97.
    front = 1.9
    x0 = (133.25 - K[0, 2]) * front / K[0, 0] + 0.2
    y0 = (97.25 - K[1, 2]) * front / K[1, 1] + 0.15
    box = trimesh.creation.box(extents=[0.4, 0.3, 0.2])
    out = renderer.render([box], [make_T(np.eye(3), [x0, y0, front + 0.1])], K, flat=True)
    v, u = np.nonzero(out.masks[0])
    assert (u.min(), v.min()) == (134, 98)


def test_depth_is_true_z_of_fronto_parallel_plane(renderer):
    plane = trimesh.creation.box(extents=[2.5, 2.0, 0.01])
    z = 3.0
    out = renderer.render([plane], [make_T(np.eye(3), [0.1, 0.0, z + 0.005])], K, flat=True)
    covered = out.depth > 0
    assert covered.sum() > 0.3 * W * H and not covered.all()
    assert np.abs(out.depth[covered] - z).max() < 2e-3
    assert np.array_equal(covered, out.masks[0])
    assert out.depth.dtype == np.float32 and out.depth.shape == (H, W)


def test_depth_only_pass_puts_the_corner_and_the_depth_where_the_full_pass_does(renderer):
    # The pass the contour refiner takes (no colour, no masks): the same coverage rule as
    # test_box_corner_lands_on_its_pixel, and metric z.
    front = 1.9
    x0 = (133.25 - K[0, 2]) * front / K[0, 0] + 0.2
    y0 = (97.25 - K[1, 2]) * front / K[1, 1] + 0.15
    box = trimesh.creation.box(extents=[0.4, 0.3, 0.2])
    T = make_T(np.eye(3), [x0, y0, front + 0.1])
    depth = renderer.render([box], [T], K, color=False, masks=False).depth
    v, u = np.nonzero(depth > 0)
    assert (u.min(), v.min()) == (134, 98)
    assert np.abs(depth[v, u] - front).max() < 2e-3


def test_camera_and_lights_follow_every_call(renderer):
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.2)
    T = make_T(np.eye(3), [0.0, 0.0, 2.0])
    shifted = K.copy()
    shifted[0, 2] += 10.0

    def centre_u(K_):
        v, u = np.nonzero(renderer.render([sphere], [T], K_, color=False, masks=False).depth)
        return u.mean()

    first, moved, back = centre_u(K), centre_u(shifted), centre_u(K)
    assert abs(moved - first - 10.0) < 0.05 and back == first
    dim, bright = (
        renderer.render([sphere], [T], K, lights=[Light("directional", intensity=i)]).color
        for i in (1.0, 4.0)
    )
    lit = renderer.render([sphere], [T], K, flat=True).masks[0]
    assert bright[lit].mean() > 1.5 * dim[lit].mean()


def test_masks_are_visible_pixels_with_occlusion(renderer):
    front = trimesh.creation.icosphere(subdivisions=3, radius=0.15)
    back = trimesh.creation.box(extents=[0.8, 0.6, 0.05])
    poses = [make_T(np.eye(3), [0.0, 0.0, 2.0]), make_T(np.eye(3), [0.1, 0.0, 3.0])]
    out = renderer.render([front, back], poses, K, flat=True)
    m_front, m_back = out.masks
    alone = renderer.render([back], [poses[1]], K, flat=True).masks[0]
    assert not (m_front & m_back).any()
    assert np.array_equal(m_front | m_back, out.depth > 0)
    hidden = alone & ~m_back
    assert hidden.sum() > 0.9 * m_front.sum()  # the sphere lies wholly in front of the box
    assert np.array_equal(hidden, m_front & alone)
    assert np.all(out.depth[m_front] < 2.0) and np.all(out.depth[m_back] > 2.9)


def test_vertex_colours_and_texture_are_honoured(renderer):
    red = _coloured(trimesh.creation.box(extents=[0.3, 0.3, 0.01]), (200, 40, 30))
    out = renderer.render([red], [make_T(np.eye(3), [0.0, 0.0, 2.0])], K, flat=True)
    assert np.array_equal(np.median(out.color[out.masks[0]], axis=0), [200, 40, 30])

    texture = np.zeros((8, 8, 3), np.uint8)
    texture[:, :4] = (250, 0, 0)
    texture[:, 4:] = (0, 0, 250)
    quad = trimesh.Trimesh(
        vertices=[[-0.3, -0.3, 0], [0.3, -0.3, 0], [0.3, 0.3, 0], [-0.3, 0.3, 0]],
        faces=[[0, 2, 1], [0, 3, 2]],
        process=False,
    )
    quad.visual = trimesh.visual.TextureVisuals(
        uv=[[0, 0], [1, 0], [1, 1], [0, 1]], image=Image.fromarray(texture)
    )
    out = renderer.render([quad], [make_T(np.eye(3), [0.0, 0.0, 2.0])], K, flat=True)
    row = int(round(K[1, 2]))
    left = out.color[row, int(K[0, 2] - 40)]
    right = out.color[row, int(K[0, 2] + 40)]
    assert left[0] > 200 and left[2] < 30
    assert right[2] > 200 and right[0] < 30


def test_point_light_falls_off_with_inverse_square(renderer):
    plane = _coloured(trimesh.creation.box(extents=[4.0, 4.0, 0.01]), (128, 128, 128))
    lamp = [Light(kind="point", position=(0.0, 0.0, 0.0), intensity=4.0)]
    centre = (int(round(K[1, 2])), int(round(K[0, 2])))
    linear = []
    for z in (2.0, 4.0):
        out = renderer.render([plane], [make_T(np.eye(3), [0, 0, z + 0.005])], K, lights=lamp)
        linear.append((out.color[centre].astype(float).mean() / 255.0) ** 2.2)
    assert linear[0] / linear[1] == pytest.approx(4.0, rel=0.12)


def test_normals_in_camera_frame(renderer):
    tilt = np.deg2rad(30.0)
    R = np.array([[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]])
    quad = trimesh.Trimesh(
        vertices=[[-0.5, -0.5, 0], [0.5, -0.5, 0], [0.5, 0.5, 0], [-0.5, 0.5, 0]],
        faces=[[0, 2, 1], [0, 3, 2]],
        process=False,
    )
    out = renderer.render([quad], [make_T(R, [0, 0, 3.0])], K, flat=True, normals=True)
    n = out.normals[out.masks[0]]
    # The quad faces -z, towards the camera; its normal in the camera frame is rotated by R.
    expected = R @ np.array([0.0, 0.0, -1.0])
    assert np.abs(n.mean(axis=0) - expected).max() < 0.02
    assert np.all(out.normals[~out.masks[0]] == 0)


def test_reuses_meshes_across_calls_without_mixing_them(renderer):
    a = _coloured(trimesh.creation.icosphere(radius=0.2), (255, 0, 0))
    b = _coloured(trimesh.creation.box(extents=[0.3, 0.3, 0.3]), (0, 255, 0))
    T = make_T(np.eye(3), [0, 0, 2.0])
    first = renderer.render([a], [T], K, flat=True).color
    renderer.render([b], [T], K, flat=True)
    again = renderer.render([a], [T], K, flat=True).color
    assert np.array_equal(first, again)
    both = renderer.render([a, b], [T, make_T(np.eye(3), [0.5, 0, 2.5])], K, flat=True)
    assert all(m.any() for m in both.masks)
