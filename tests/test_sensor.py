"""The MuJoCo RGB-D sensor against a plain numpy ray-triangle reference."""

import numpy as np
import pytest
import trimesh

from narutojax import geometry, scenes
from narutojax.config import CameraConfig
from narutojax.sim import Sensor
from tests.raytri import reference_depth


def room_with_table(path, colors="vertex"):
    """A closed 4 x 3 x 2.5 m room (inward faces) with a box table, written as a PLY file."""
    room = trimesh.creation.box((4.0, 3.0, 2.5)).subdivide().subdivide()
    room.invert()
    table = trimesh.creation.box((1.0, 0.6, 0.7))
    table.apply_translation((0.5, 0.2, -0.9))
    mesh = trimesh.util.concatenate([room, table])
    rng = np.random.default_rng(3)
    if colors == "vertex":
        mesh.visual.vertex_colors = (rng.random((len(mesh.vertices), 4)) * 255).astype(np.uint8)
    mesh.export(path)
    return path


def random_rays(rng, n, lo, hi):
    origins = rng.uniform(lo, hi, (n, 3))
    dirs = rng.normal(size=(n, 3))
    return origins, dirs / np.linalg.norm(dirs, axis=1, keepdims=True)


def test_depth_matches_reference_on_loaded_mesh(tmp_path):
    scene = scenes.load(str(room_with_table(tmp_path / "room.ply")))
    sensor = Sensor(scene, CameraConfig(downsample=8))
    rng = np.random.default_rng(0)
    origins, dirs = random_rays(rng, 1000, (-1.8, -1.3, -1.0), (-0.2, 1.3, 1.0))
    hits = sensor.cast(origins, dirs)
    t_ref, face_ref = reference_depth(origins, dirs, scene.triangles())
    assert np.all(t_ref > 0)  # closed room: every ray hits
    close = np.abs(hits.depth - t_ref) <= 1e-4
    assert close.mean() >= 0.999
    assert np.mean(hits.face_id == face_ref) >= 0.99  # faces may differ only on shared edges


@pytest.mark.parametrize("preset", ["room", pytest.param("office", marks=pytest.mark.slow), pytest.param("apartment", marks=pytest.mark.integration)])  # the largest mesh: integration
def test_depth_matches_reference_on_procedural_presets(preset):
    from narutojax.scenes.layout_space import sample_free_points
    from narutojax.scenes.procedural import make_procedural_with_layout

    scene, layout = make_procedural_with_layout(preset, 0)
    sensor = Sensor(scene, CameraConfig(downsample=8))
    rng = np.random.default_rng(1)
    starts = sample_free_points(layout, 20, seed=2)
    origins = starts[rng.integers(0, 20, 1000)]
    dirs = rng.normal(size=(1000, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    hits = sensor.cast(origins, dirs)
    assert np.all(hits.depth > 0)  # closed scene
    t_ref, _ = reference_depth(origins, dirs, scene.triangles())
    assert np.mean(np.abs(hits.depth - t_ref) <= 1e-4) >= 0.999


def test_colour_is_barycentric_vertex_colour(tmp_path):
    scene = scenes.load(str(room_with_table(tmp_path / "room.ply")))
    assert scene.color_source == "vertex"
    sensor = Sensor(scene, CameraConfig(downsample=8))
    rng = np.random.default_rng(5)
    origins, dirs = random_rays(rng, 400, (-1.5, -1.0, -0.5), (-0.5, 1.0, 0.8))
    hits = sensor.cast(origins, dirs)
    t_ref, face_ref = reference_depth(origins, dirs, scene.triangles())
    point = origins + dirs * t_ref[:, None]
    tri = scene.triangles()[face_ref].astype(np.float64)
    # barycentric weights of the reference hit by solving the 2x2 normal equations by hand
    e1, e2, rel = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0], point - tri[:, 0]
    g = np.stack([np.stack([(e1 * e1).sum(1), (e1 * e2).sum(1)], 1), np.stack([(e1 * e2).sum(1), (e2 * e2).sum(1)], 1)], 1)
    uv = np.linalg.solve(g, np.stack([(rel * e1).sum(1), (rel * e2).sum(1)], 1)[..., None])[..., 0]
    bary = np.stack([1 - uv[:, 0] - uv[:, 1], uv[:, 0], uv[:, 1]], 1)
    expected = np.einsum("nk,nkc->nc", bary, scene.vertex_colors[scene.faces[face_ref]])
    assert np.max(np.abs(hits.rgb - expected)) <= 1.0 / 255.0


def test_render_gives_z_depth_and_image_shapes(tmp_path):
    scene = scenes.load(str(room_with_table(tmp_path / "room.ply")))
    camera = CameraConfig(downsample=10)
    sensor = Sensor(scene, camera)
    # camera at x = -1 looking along -x at the wall x = -2: z-depth is 1 m for every pixel on it
    c2w = np.asarray(geometry.look_at([-1.0, 0.0, 0.0], [-2.0, 0.0, 0.0]))
    rgb, depth = sensor.render(c2w)
    assert rgb.shape == (68, 120, 3) and depth.shape == (68, 120)
    assert rgb.min() >= 0.0 and rgb.max() <= 1.0
    centre = depth[20:48, 40:80]
    np.testing.assert_allclose(centre, 1.0, atol=1e-5)
    sub_rgb, sub_depth = sensor.render_pixels(c2w, np.array([0, 121, 68 * 120 - 1]))
    np.testing.assert_allclose(sub_depth, depth.ravel()[[0, 121, 68 * 120 - 1]])


def test_depth_noise_is_seeded_and_range_limited(tmp_path):
    scene = scenes.load(str(room_with_table(tmp_path / "room.ply")))
    noisy = Sensor(scene, CameraConfig(downsample=10, depth_noise_std=0.01))
    c2w = np.asarray(geometry.look_at([-1.0, 0.0, 0.0], [-2.0, 0.0, 0.0]))
    _, d1 = noisy.render(c2w, noise_seed=4)
    _, d2 = noisy.render(c2w, noise_seed=4)
    np.testing.assert_array_equal(d1, d2)
    assert 0.005 < np.std(d1[20:48, 40:80] - 1.0) < 0.02
    short = Sensor(scene, CameraConfig(downsample=10, max_depth=1.5))
    _, d = short.render(np.asarray(geometry.look_at([-1.0, 0.0, 0.0], [2.0, 0.0, 0.0])))
    assert np.all(d[30:38, 55:65] == 0.0)  # the far wall (3 m) is out of range


def test_segment_free_against_walls_and_table(tmp_path):
    scene = scenes.load(str(room_with_table(tmp_path / "room.ply")))
    sensor = Sensor(scene, CameraConfig(downsample=10))
    assert sensor.segment_free([-1.0, 0.0, 0.0], [-1.9, 0.0, 0.0], 0.05)  # stops 10 cm before the wall
    assert not sensor.segment_free([-1.0, 0.0, 0.0], [-1.97, 0.0, 0.0], 0.05)  # sphere would enter it
    # over the table top (z = -0.55) at 10 cm clearance and then through it
    assert sensor.segment_free([0.2, 0.2, -0.45], [0.8, 0.2, -0.45], 0.05)
    assert not sensor.segment_free([-0.5, 0.2, -0.9], [1.5, 0.2, -0.9], 0.05)


def test_equirect_depth_closed_and_open(tmp_path):
    room = trimesh.creation.box((4.0, 3.0, 2.5))
    room.invert()
    closed = scenes.make_scene(room.vertices, room.faces, "closed")
    pano = Sensor(closed, CameraConfig(downsample=10)).equirect_depth([0.0, 0.0, 0.0], 64, 32)
    assert pano.shape == (32, 64) and np.all(pano > 0)
    up = room.triangles_center[:, 2] > 1.2  # the ceiling quad
    opened = scenes.make_scene(room.vertices, room.faces[~up], "open")
    pano = Sensor(opened, CameraConfig(downsample=10)).equirect_depth([0.0, 0.0, 0.0], 64, 32)
    assert np.all(pano[0] == 0) and np.all(pano[-1] > 0)


def test_misses_and_invalid_returns_are_told_apart(tmp_path):
    """A room without its +x wall: rays out of the opening are misses, returns closer than min_depth invalid."""
    from narutojax.mapping.frame import MISS_DEPTH

    room = trimesh.creation.box((4.0, 3.0, 2.5)).subdivide().subdivide()
    room.invert()
    keep = ~(room.triangles_center[:, 0] > 1.99)  # drop the +x wall
    room.update_faces(keep)
    room.export(tmp_path / "open.ply")
    scene = scenes.load(str(tmp_path / "open.ply"))
    camera = CameraConfig(width=40, height=30, fx=20.0, fy=20.0, cx=19.5, cy=14.5, min_depth=0.6)
    sensor = Sensor(scene, camera)
    pixels = np.arange(40 * 30)
    toward_opening = np.asarray(geometry.look_at([0.0, 0.0, 0.0], [1.0, 0.0, 0.0]))
    _, depth = sensor.render_pixels(toward_opening, pixels, miss_depth=MISS_DEPTH)
    _, habitat = sensor.render_pixels(toward_opening, pixels)
    centre = 15 * 40 + 20
    assert depth[centre] == MISS_DEPTH and habitat[centre] == 0.0  # out of the opening: no return
    np.testing.assert_array_equal(habitat, np.where(depth == MISS_DEPTH, 0.0, depth))
    near_wall = np.asarray(geometry.look_at([-1.6, 0.0, 0.0], [-3.0, 0.0, 0.0]))  # the -x wall 0.4 m ahead
    _, depth = sensor.render_pixels(near_wall, pixels, miss_depth=MISS_DEPTH)
    assert depth[centre] == 0.0  # a return at 0.4 m < min_depth: invalid, not a miss
    far_corner = np.asarray(geometry.look_at([-1.6, 0.0, 0.0], [-2.0, 1.5, -1.25]))
    _, depth = sensor.render_pixels(far_corner, pixels, miss_depth=MISS_DEPTH)
    assert np.any(depth >= 0.6) and not np.any((depth > 0) & (depth < 0.6))


def test_egress_guard_on_an_open_side(tmp_path):
    from narutojax.sim.free_space import egress_ok, escape_share
    from narutojax.sim.simulator import HostSimulator

    room = trimesh.creation.box((4.0, 3.0, 2.5)).subdivide().subdivide()
    room.invert()
    room.update_faces(~(room.triangles_center[:, 0] > 1.99))  # the +x side open
    room.update_faces(~(room.triangles_center[:, 2] > 1.24))  # and no ceiling
    room.export(tmp_path / "open.ply")
    sensor = Sensor(scenes.load(str(tmp_path / "open.ply")), CameraConfig(downsample=8))
    centre, beyond = np.array([-0.5, 0.0, 0.0]), np.array([2.05, 0.0, 0.0])
    assert escape_share(sensor, centre) < 0.3  # the open ceiling alone does not count in the horizontal band
    assert escape_share(sensor, centre, band_deg=90.0) > escape_share(sensor, centre)
    assert escape_share(sensor, beyond) > 0.5
    assert egress_ok(sensor, centre, 0.5) and not egress_ok(sensor, beyond, 0.5)
    assert not egress_ok(sensor, np.array([3.0, 0.0, 0.0]), 1.0)  # outside the bound, whatever the threshold
    sim = HostSimulator(sensor, 0.05, max_escape=0.5)
    assert bool(sim.move_free(centre, centre + [0.1, 0.0, 0.0]))
    assert not bool(sim.move_free(beyond - [0.1, 0.0, 0.0], beyond))
    assert bool(sim.move_free(beyond, beyond))  # turning in place is never an egress
