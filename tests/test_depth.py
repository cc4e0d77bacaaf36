"""Depth camera against analytic geometry: walls, floor, cylinders, yaw, scenes, real meshes."""

from __future__ import annotations

import math
import pickle
import re
import sys

import numpy as np
import pytest
import trimesh
from trimesh.transformations import rotation_matrix

from falcon.sim.camera.camera_rays import pixel_coefficients
from falcon.sim.camera.depth import DepthRenderer
from falcon.sim.camera.depth_gl import gl_available
from falcon.errors import FalconInputError

MAX_DEPTH = 10.0


def box(size, centre, yaw=0.0) -> trimesh.Trimesh:
    """An axis-aligned box (metres), rotated by ``yaw`` about its own vertical axis."""
    m = trimesh.creation.box(size)
    m.apply_transform(rotation_matrix(yaw, (0, 0, 1)))
    m.apply_translation(centre)
    return m


def wall_ahead(distance, x=0.0, y=0.0, yaw=0.0, thickness=0.2) -> trimesh.Trimesh:
    """A huge wall whose face is ``distance`` ahead of a camera at (x, y) looking along ``yaw``."""
    centre = np.array([x, y, 0.0]) + (distance + thickness / 2) * np.array([math.cos(yaw), math.sin(yaw), 0.0])
    return box((thickness, 200.0, 200.0), centre, yaw)


def render1(renderer, pose, scene=0, floor_z=0.0, humans=None):
    humans_arr = None if humans is None else np.asarray(humans, float)[None]
    return renderer.render(np.array([scene]), np.array([pose], float), np.array([floor_z]), humans_arr, None)[0]


@pytest.mark.parametrize("resolution", [8, 33, 64])
def test_wall_reads_distance_over_max_depth_everywhere(resolution):
    # z-depth (not ray length): a wall square to the optical axis is one value across the image.
    pose = (1.3, -2.2, 0.7)
    d = 3.7
    r = DepthRenderer([wall_ahead(d, *pose)], resolution=resolution, num_threads=1)
    img = render1(r, pose)
    assert img.shape == (resolution, resolution) and img.dtype == np.float32
    np.testing.assert_allclose(img, d / MAX_DEPTH, atol=2e-6)


def test_floor_rows_match_camera_height_formula():
    n, h, floor_z = 64, 1.25, 0.4
    floor = box((400.0, 400.0, 0.2), (0.0, 0.0, floor_z - 0.1))  # top face at floor_z
    r = DepthRenderer([floor], resolution=n, camera_height=h, num_threads=1)
    img = render1(r, (0.5, 0.5, 2.0), floor_z=floor_z)
    focal = (n / 2) / math.tan(math.radians(45))
    for row in range(n):
        tan_below = (row + 0.5 - n / 2) / focal  # tangent of the angle below the optical axis
        expected = min(h / tan_below, MAX_DEPTH) / MAX_DEPTH if tan_below > 0 else 1.0
        np.testing.assert_allclose(img[row], expected, atol=2e-6, err_msg=f"row {row}")
    assert (img[: n // 2] == 1.0).all()  # at and above the horizon: no floor, misses
    assert img[-1, 0] < img[n // 2 + 5, 0] < 1.0  # nearer towards the bottom


def test_misses_and_far_geometry_read_one():
    far_wall = wall_ahead(12.0)  # beyond max_depth
    small = box((0.5, 0.5, 0.5), (-3.0, 0.0, 1.25))  # behind the camera
    r = DepthRenderer([trimesh.util.concatenate([far_wall, small])], resolution=16, num_threads=1)
    img = render1(r, (0.0, 0.0, 0.0))
    assert (img == 1.0).all()
    # Turning around sees the small box at 3 - 0.25 m.
    img = render1(r, (0.0, 0.0, math.pi))
    assert img[8, 8] == pytest.approx(2.75 / MAX_DEPTH, abs=1e-6)


def _ray_circle_depth(lateral, centre, radius):
    """First t >= 0 where the robot-frame ray (t, t * lateral) meets the circle, else nan (oracle)."""
    a = 1.0 + lateral**2
    b = -2.0 * (centre[0] + lateral * centre[1])
    c = centre[0] ** 2 + centre[1] ** 2 - radius**2
    disc = b * b - 4 * a * c
    with np.errstate(invalid="ignore"):
        t = (-b - np.sqrt(disc)) / (2 * a)
    return np.where(disc >= 0, t, np.nan)


def test_human_cylinder_covers_predicted_columns_and_depths():
    n, radius, height, cam_h = 128, 0.3, 1.7, 1.25
    pose = np.array([2.0, 1.0, 0.4])
    rel = np.array([2.5, 0.63])  # human in the robot frame: 2.5 m ahead, 0.63 m to the left
    c, s = math.cos(pose[2]), math.sin(pose[2])
    human_world = pose[:2] + np.array([c * rel[0] - s * rel[1], s * rel[0] + c * rel[1]])
    r = DepthRenderer([wall_ahead(9.0, *pose)], resolution=n, num_threads=1)
    img = render1(r, pose, humans=[human_world])

    lateral, up = pixel_coefficients(n, 90.0)
    t = _ray_circle_depth(lateral, rel, radius)
    # Perpendicular distance of the centre from each column's ray, to skip knife-edge columns.
    miss = np.abs(rel[0] * lateral - rel[1]) / np.sqrt(1 + lateral**2) - radius
    clear = np.abs(miss) > 1e-4
    covered = ~np.isnan(t)
    assert covered.sum() > 5 and (np.flatnonzero(covered) < n // 2).all()  # a left-of-centre band
    horizon = n // 2  # the row just below the axis lies inside the cylinder's height
    seen = img[horizon] < 0.9 - 1e-6
    np.testing.assert_array_equal(seen[clear], covered[clear])
    np.testing.assert_allclose(img[horizon][covered], t[covered] / MAX_DEPTH, atol=2e-6)
    assert (img[horizon][~covered] == pytest.approx(0.9, abs=1e-6))
    # The silhouette's rows: in the middle column the ray's height at the hit is within [0, height].
    col = int(np.nanargmin(t))
    z_at_hit = cam_h + up * t[col]
    rows_inside = (z_at_hit >= 0.0) & (z_at_hit <= height)
    rows_clear = (np.abs(z_at_hit) > 1e-4) & (np.abs(z_at_hit - height) > 1e-4)
    np.testing.assert_array_equal((img[:, col] < 0.9 - 1e-6)[rows_clear], rows_inside[rows_clear])


def test_human_top_cap_seen_from_above():
    # A camera higher than the human sees the top disc: z-depth (cam - top) / tan(angle below).
    n, cam_h, height = 64, 2.5, 1.7
    r = DepthRenderer([wall_ahead(9.5)], resolution=n, camera_height=cam_h, human_height=height, num_threads=1)
    img = render1(r, (0.0, 0.0, 0.0), humans=[(1.6, 0.0)])
    lateral, up = pixel_coefficients(n, 90.0)
    hits = 0
    for row in range(n // 2, n):
        t = (cam_h - height) / -up[row]
        for col in range(n):
            dist = math.hypot(t - 1.6, t * lateral[col])  # cap point's distance from the axis
            if dist < 0.3 - 1e-3:
                assert img[row, col] == pytest.approx(t / MAX_DEPTH, abs=2e-6)
                hits += 1
    assert hits > 10


def test_camera_inside_a_cylinder_sees_its_inner_wall():
    # Like embree on a closed mesh (no back-face culling): the first surface at t > 0.
    r = DepthRenderer([wall_ahead(9.0)], resolution=16, num_threads=1)
    img = render1(r, (0.0, 0.0, 0.0), humans=[(0.05, 0.0)])
    assert img[8, 7] == pytest.approx(_ray_circle_exit(0.05, 0.3, pixel_coefficients(16, 90.0)[0][7]) / MAX_DEPTH, abs=2e-6)


def _ray_circle_exit(cx, radius, lateral):
    a, b, c = 1 + lateral**2, -2 * cx, cx**2 - radius**2
    return (-b + math.sqrt(b * b - 4 * a * c)) / (2 * a)


def test_humans_move_and_mask_hides_them():
    r = DepthRenderer([wall_ahead(8.0)], resolution=32, num_threads=1)
    empty = render1(r, (0.0, 0.0, 0.0))
    a = render1(r, (0.0, 0.0, 0.0), humans=[(3.0, 0.5)])
    b = render1(r, (0.0, 0.0, 0.0), humans=[(3.0, -0.5)])
    assert (a < empty).any() and (b < empty).any() and not np.array_equal(a, b)
    humans = np.array([[[3.0, 0.5], [np.nan, np.nan]]])
    masked = r.render(np.array([0]), np.zeros((1, 3)), np.zeros(1), humans, np.array([[False, True]]))
    np.testing.assert_array_equal(masked[0], empty)


def test_yaw_wall_on_the_left_comes_ahead_after_turning_left():
    n = 32
    wall = box((40.0, 0.2, 40.0), (0.0, 2.1, 0.0))  # face at y = 2, along x
    r = DepthRenderer([wall], resolution=n, num_threads=1)
    img = render1(r, (0.0, 0.0, 0.0))
    lateral = pixel_coefficients(n, 90.0)[0]  # > 0 on the left half
    expected = np.where(lateral > 0, np.minimum(2.0 / np.abs(lateral), MAX_DEPTH) / MAX_DEPTH, 1.0)
    np.testing.assert_allclose(img[n // 2], expected, atol=2e-6)  # left half only, nearer to the left
    assert (img[n // 2, :4] < 0.3).all()
    turned = render1(r, (0.0, 0.0, math.pi / 2))  # CCW = left
    np.testing.assert_allclose(turned, 0.2, atol=2e-6)
    right = render1(r, (0.0, 0.0, -math.pi / 2))
    assert (right == 1.0).all()


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_batch_mixes_scenes_and_threads_agree(threads):
    near, far = wall_ahead(2.0), wall_ahead(5.0)
    r = DepthRenderer([near, far], resolution=16, num_threads=threads)
    index = np.array([0, 1, 1, 0, 1])
    poses = np.zeros((5, 3))
    humans = np.array([[[1.0, 0.0]], [[1.0, 0.5]], [[9.0, 9.0]], [[1.5, -0.3]], [[3.0, 0.0]]])
    imgs = r.render(index, poses, np.zeros(5), humans, np.ones((5, 1), bool))
    plain = r.render(index, poses, np.zeros(5), None, None)
    for i, k in enumerate(index):
        np.testing.assert_allclose(plain[i], (2.0, 5.0)[k] / MAX_DEPTH, atol=2e-6)
    single = DepthRenderer([near, far], resolution=16, num_threads=1)
    np.testing.assert_array_equal(imgs, single.render(index, poses, np.zeros(5), humans, np.ones((5, 1), bool)))
    r.close()


def test_out_argument_and_pickle_roundtrip():
    r = DepthRenderer([wall_ahead(4.0)], resolution=16, num_threads=2)
    out = np.zeros((2, 16, 16), np.float32)
    res = r.render(np.array([0, 0]), np.zeros((2, 3)), np.zeros(2), None, None, out=out)
    assert res is out and np.allclose(out, 0.4, atol=2e-6)
    clone = pickle.loads(pickle.dumps(r))
    np.testing.assert_array_equal(clone.render(np.array([0, 0]), np.zeros((2, 3)), np.zeros(2), None, None), out)
    with pytest.raises(FalconInputError, match="out"):
        r.render(np.array([0]), np.zeros((1, 3)), np.zeros(1), None, None, out=np.zeros((1, 8, 8), np.float32))


def test_simple_room_matches_an_independent_ray_caster(shared_scenes):
    mesh = trimesh.load(shared_scenes / "simple_room.glb", force="mesh")
    n = 24
    r = DepthRenderer([mesh], resolution=n, num_threads=2)
    poses = np.array([[0.0, 0.0, 0.0], [1.5, -1.0, 2.0], [-2.0, 2.0, -1.0], [2.5, 2.5, 3.5]])
    floor_z = np.full(4, float(mesh.bounds[0, 2]))
    imgs = r.render(np.zeros(4, int), poses, floor_z, None, None)
    assert np.isfinite(imgs).all() and imgs.min() >= 0.0 and imgs.max() <= 1.0
    assert imgs.std() > 0.05 and (imgs < 1.0).mean() > 0.5
    # Oracle: brute-force Moller-Trumbore over every (ray, triangle) pair in numpy.
    lateral, up = pixel_coefficients(n, 90.0)
    for k, (x, y, yaw) in enumerate(poses):
        fwd = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        left = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
        dirs = fwd + lateral[None, :, None] * left + up[:, None, None] * np.array([0.0, 0.0, 1.0])
        t = _first_hit(np.array([x, y, floor_z[k] + 1.25]), dirs.reshape(-1, 3), mesh.triangles)
        expected = np.minimum(t, MAX_DEPTH).reshape(n, n) / MAX_DEPTH  # forward component 1: t is z-depth
        agree = np.abs(imgs[k] - expected) < 1e-4
        assert agree.mean() > 0.995, f"pose {k}: {np.count_nonzero(~agree)} pixels differ"


def _first_hit(origin, dirs, triangles):
    """Smallest t > 0 with origin + t * dir on a triangle (inf where none), all pairs at once."""
    v0, e1, e2 = triangles[:, 0], triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0]
    p = np.cross(dirs[:, None, :], e2[None])
    det = np.einsum("tk,rtk->rt", e1, p)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        s = origin - v0
        u = np.einsum("tk,rtk->rt", s, p) * inv
        q = np.cross(s, e1)
        v = np.einsum("rk,tk->rt", dirs, q) * inv
        t = np.einsum("tk,tk->t", e2, q)[None] * inv
    ok = (np.abs(det) > 1e-12) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    return np.where(ok, t, np.inf).min(axis=1)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"resolution": 4}, "resolution"),
        ({"resolution": 64.0}, "resolution"),
        ({"hfov_deg": 0.0}, "hfov_deg"),
        ({"hfov_deg": 180.0}, "hfov_deg"),
        ({"max_depth": -1.0}, "max_depth"),
        ({"camera_height": float("nan")}, "camera_height"),
        ({"human_radius": 0.0}, "human_radius"),
        ({"num_threads": 0}, "num_threads"),
        ({"meshes": []}, "meshes"),
        ({"meshes": ["room.glb"]}, "meshes[0]"),
        ({"meshes": [trimesh.Trimesh()]}, "meshes[0]"),
    ],
)
def test_bad_config_raises_at_construction(kwargs, field):
    kwargs = {"meshes": [wall_ahead(3.0)], **kwargs}
    with pytest.raises(FalconInputError, match=re.escape(f"field '{field}'")):
        DepthRenderer(**kwargs)


def test_bad_render_input_names_the_argument():
    r = DepthRenderer([wall_ahead(3.0)], resolution=8, num_threads=1)
    with pytest.raises(FalconInputError, match="scene_index"):
        r.render(np.array([1]), np.zeros((1, 3)), np.zeros(1), None, None)
    with pytest.raises(FalconInputError, match="poses"):
        r.render(np.array([0]), np.zeros((1, 2)), np.zeros(1), None, None)
    with pytest.raises(FalconInputError, match="humans"):
        r.render(np.array([0]), np.zeros((1, 3)), np.zeros(1), np.zeros((1, 2)), None)


# --- the GL rasterisation backend (skipped where moderngl / EGL are missing) -----------------

needs_gl = pytest.mark.skipif(not gl_available(), reason="moderngl with an EGL driver is not available")


@needs_gl
def test_gl_backend_wall_reads_distance_everywhere():
    pose = (1.3, -2.2, 0.7)
    r = DepthRenderer([wall_ahead(3.7, *pose)], resolution=33, backend="gl")
    np.testing.assert_allclose(render1(r, pose), 0.37, atol=1e-5)
    r.close()


@needs_gl
def test_gl_backend_agrees_with_embree(shared_scenes):
    room = trimesh.util.concatenate(
        [box((12.0, 10.0, 0.1), (0.0, 0.0, -0.05))]
        + [box((0.5 + 0.1 * k, 0.7, 0.4 + 0.15 * k), (-4.0 + 1.1 * k, (-1) ** k * 2.0, 0.2 + 0.075 * k)) for k in range(8)]
    )
    meshes = [room, trimesh.load(shared_scenes / "simple_room.glb", force="mesh")]
    rng = np.random.default_rng(3)
    n_env = 6
    index = np.arange(n_env) % 2
    poses = np.column_stack([rng.uniform(-3, 3, (n_env, 2)), rng.uniform(-math.pi, math.pi, n_env)])
    humans = rng.uniform(-3, 3, (n_env, 4, 2))
    floor_z = np.array([0.0, meshes[1].bounds[0, 2]])[index]
    embree = DepthRenderer(meshes, resolution=48, num_threads=1).render(index, poses, floor_z, humans, None)
    gl_renderer = DepthRenderer(meshes, resolution=48, backend="gl")
    gl = gl_renderer.render(index, poses, floor_z, humans, None)
    gl_renderer.close()
    diff = np.abs(gl - embree)
    assert (diff < 1e-4).mean() > 0.999  # only pixels on triangle edges may differ
    assert (embree < 1.0).mean() > 0.3 and gl.min() >= 0.0 and gl.max() <= 1.0


def test_gl_backend_missing_moderngl_is_one_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "moderngl", None)  # import fails as if not installed
    with pytest.raises(FalconInputError, match="field 'backend'.*moderngl.*embree"):
        DepthRenderer([wall_ahead(3.0)], resolution=8, backend="gl")


def test_unknown_backend_rejected():
    with pytest.raises(FalconInputError, match="field 'backend'"):
        DepthRenderer([wall_ahead(3.0)], resolution=8, backend="vulkan")
