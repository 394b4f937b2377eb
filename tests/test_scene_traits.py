"""Real-scan scene traits, gravity from the mesh, scene.rotation and the export back to the input frame."""

import functools
import hashlib

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from narutojax import config as C
from narutojax import scenes
from narutojax.config import SceneConfig
from narutojax.scenes import SceneError, orient
from narutojax.scenes import traits as tr
from narutojax.scenes.layout_space import layout_frame, layout_of, sample_free_points
from narutojax.scenes.procedural import openings, procedural_layout
from tests.test_procedural import moller_trumbore


@functools.lru_cache(maxsize=None)
def load(spec, up_axis="z", rotation=()):
    return scenes.load(spec, SceneConfig(spec=spec, up_axis=up_axis, rotation=rotation))


def digest(scene):
    h = hashlib.sha256()
    for arr in (scene.vertices, scene.faces, scene.vertex_colors, scene.bound, scene.to_world):
        h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()


def normals_and_centres(scene):
    tri = scene.triangles().astype(np.float64)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    return n / np.linalg.norm(n, axis=1, keepdims=True), tri.mean(axis=1)


def first_hit(scene, origins, dirs):
    """Two-sided Moller-Trumbore (``test_procedural.moller_trumbore``) per ray: distance of each ray's
    first hit, inf on a miss. origins, dirs: (N, 3)."""
    tri = scene.triangles().astype(np.float64)
    origins, dirs = np.asarray(origins, np.float64), np.asarray(dirs, np.float64)
    return np.array([moller_trumbore(o, d[None], tri)[0] for o, d in zip(origins, dirs)])


def angle_deg(a, b):
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1.0, 1.0))))


# --- specs, names, determinism ----------------------------------------------------------------


def test_spec_errors_name_the_trait_and_the_known_ones():
    assert tr.TRAITS == ("open_ceiling", "holes", "open_side", "noise", "tilt", "wall_heavy", "random_winding", "sealed_space", "yaw")
    with pytest.raises(SceneError, match=r"unknown procedural trait 'wet'; known traits: open_ceiling, holes, open_side, noise, tilt, wall_heavy"):
        scenes.load("procedural:room:0:holes,wet")
    with pytest.raises(SceneError, match=r"empty trait list"):
        scenes.load("procedural:room:0:")
    with pytest.raises(SceneError, match=r"expected procedural:<preset>\[:<seed>\[:<trait>"):
        scenes.load("procedural:room:0:holes:extra")
    with pytest.raises(SceneError, match=r"unknown procedural preset 'castle'"):
        scenes.load("procedural:castle:0:holes")


@pytest.mark.slow
def test_same_spec_same_bytes_and_the_name_keeps_the_traits():
    a = load("procedural:room:2:tilt,noise,holes")
    b = scenes.load("procedural:room:2:holes,noise,tilt")  # order in the spec does not matter
    assert a.name == b.name == "procedural:room:2:holes,noise,tilt"
    assert digest(a) == digest(b)
    assert a.vertices.dtype == np.float32 and a.faces.dtype == np.int32
    assert digest(scenes.load("procedural:room:2")) == digest(scenes.load("procedural:room:2"))
    assert digest(a) != digest(scenes.load("procedural:room:3:tilt,noise,holes"))
    np.testing.assert_array_equal(load("procedural:room:0").to_world, np.eye(4))


# --- openings ---------------------------------------------------------------------------------


def test_open_ceiling_removes_every_downward_face_at_the_top():
    closed, opened = load("procedural:room:0"), load("procedural:room:0:open_ceiling")
    height = procedural_layout("room", 0).interior[1, 2]
    for scene, expect_some in ((closed, True), (opened, False)):
        normal, centre = normals_and_centres(scene)
        top_down = (normal[:, 2] < -0.5) & (centre[:, 2] > height - 0.01)
        assert top_down.any() == expect_some
    assert opened.n_faces < closed.n_faces
    np.testing.assert_array_equal(opened.bound, closed.bound)  # the closed scene's bound
    centre = procedural_layout("room", 0).interior.mean(axis=0)
    rng = np.random.default_rng(0)
    up = rng.normal(size=(12, 3)) * [0.3, 0.3, 0.0] + [0.0, 0.0, 1.0]
    up /= np.linalg.norm(up, axis=1, keepdims=True)
    origins = np.repeat(centre[None], len(up), axis=0)
    assert np.all(np.isinf(first_hit(opened, origins, up)))  # rays upward escape
    assert np.all(np.isfinite(first_hit(closed, origins, up)))


def test_open_side_removes_one_whole_outer_wall():
    layout = procedural_layout("room", 0)
    closed, opened = load("procedural:room:0"), load("procedural:room:0:open_side")
    axis, at_lo = openings("room", 0)["open_side"]
    plane = layout.interior[0 if at_lo else 1, axis]
    normal, centre = normals_and_centres(opened)
    inward = 1.0 if at_lo else -1.0
    assert not np.any((np.abs(centre[:, axis] - plane) < 1e-5) & (normal[:, axis] * inward > 0.99))
    np.testing.assert_array_equal(opened.bound, closed.bound)
    # rays from the room centre to the open wall above the furniture (z in [2.6, H - 0.1]) return nothing
    lo, hi = layout.interior
    origin = (lo + hi) / 2
    other = 1 - axis
    u = np.linspace(lo[other] + 0.5, hi[other] - 0.5, 5)
    z = np.linspace(2.6, hi[2] - 0.1, 3)
    targets = np.zeros((len(u) * len(z), 3))
    targets[:, axis] = plane
    targets[:, other] = np.repeat(u, len(z))
    targets[:, 2] = np.tile(z, len(u))
    dirs = targets - origin
    dist = np.linalg.norm(dirs, axis=1)
    dirs /= dist[:, None]
    origins = np.repeat(origin[None], len(dirs), axis=0)
    assert np.all(np.isinf(first_hit(opened, origins, dirs)))
    np.testing.assert_allclose(first_hit(closed, origins, dirs), dist, atol=1e-4)  # the wall was there


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.slow
def test_holes_let_outward_rays_escape_and_keep_free_points(seed):
    layout = procedural_layout("room", seed)
    closed, holed = load(f"procedural:room:{seed}"), load(f"procedural:room:{seed}:holes")
    boxes = openings("room", seed)["holes"]
    walls, floor = boxes[:-1], boxes[-1]
    assert 2 <= len(walls) <= 4
    size = np.sort(boxes[:, 1] - boxes[:, 0], axis=1)[:, 1:]  # the two in-plane sides
    assert np.all(size >= 0.3 - 1e-9) and np.all(size <= 0.8 + 1e-9)
    assert abs(floor[0, 2] + floor[1, 2]) < 1e-6  # the floor hole lies in the floor plane z = 0
    np.testing.assert_array_equal(holed.bound, closed.bound)
    origins, dirs = [], []
    for lo, hi in boxes:  # 5 mm in front of each hole's centre, looking out through it
        axis = int(np.argmin(hi - lo))
        centre = (lo + hi) / 2
        inward = np.zeros(3)
        inward[axis] = 1.0 if abs(centre[axis] - layout.interior[0, axis]) < 1e-6 else -1.0
        origins.append(centre + 0.005 * inward)
        dirs.append(-inward)
    assert np.all(np.isinf(first_hit(holed, origins, dirs)))
    np.testing.assert_allclose(first_hit(closed, origins, dirs), 0.005, atol=1e-4)
    assert holed.n_faces < closed.n_faces
    points = sample_free_points(holed, 20, seed=1)  # the layout still describes a holed scene
    np.testing.assert_array_equal(points, sample_free_points(layout, 20, seed=1))


@pytest.mark.slow
def test_holes_keep_the_generic_free_point_sampler_working():
    from narutojax.config import CameraConfig
    from narutojax.sim import Sensor
    from narutojax.sim.free_space import is_enclosed
    from narutojax.sim.free_space import sample_free_points as sample_from_mesh

    sensor = Sensor(load("procedural:room:0:holes"), CameraConfig(downsample=8), threads=1)
    points = sample_from_mesh(sensor, 3, seed=0)
    assert points.shape == (3, 3)
    assert all(is_enclosed(sensor, p) for p in points)


# --- noise and tilt ----------------------------------------------------------------------------


def test_noise_moves_vertices_by_a_few_millimetres_and_keeps_shared_corners_together():
    closed, noisy = load("procedural:room:0"), load("procedural:room:0:noise")
    assert noisy.n_faces == closed.n_faces
    moved = (noisy.vertices - closed.vertices).astype(np.float64)
    std = moved.std(axis=0)
    assert np.all((std > 0.002) & (std < 0.005)), std
    assert np.abs(moved).max() < 0.02 and np.abs(moved.mean(axis=0)).max() < 3e-4
    key = np.round(closed.vertices.astype(np.float64) * 1e4).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    assert len(first) < len(key)  # corners are shared by neighbouring quads ...
    np.testing.assert_array_equal(noisy.vertices, noisy.vertices[first][inverse])  # ... and move together


@pytest.mark.parametrize("preset,seed", [("room", 0), ("room", 1), ("office", 0)])
@pytest.mark.slow
def test_tilt_rotates_the_mesh_10_to_25_degrees_and_hides_the_layout(preset, seed):
    base, tilted = load(f"procedural:{preset}:{seed}"), load(f"procedural:{preset}:{seed}:tilt")
    frame = layout_frame(tilted)
    np.testing.assert_allclose(frame[:3, :3] @ frame[:3, :3].T, np.eye(3), atol=1e-12)
    assert 10.0 - 1e-9 <= angle_deg(frame[:3, :3] @ [0, 0, 1], [0, 0, 1]) <= 25.0 + 1e-9
    np.testing.assert_allclose(tilted.vertices, orient.apply_transform(base.vertices, frame), atol=1e-5)
    lo, hi = tilted.vertices.min(axis=0), tilted.vertices.max(axis=0)
    np.testing.assert_allclose(tilted.bound, np.stack([lo - 0.1, hi + 0.1], axis=1), atol=1e-6)
    np.testing.assert_array_equal(tilted.to_world, np.eye(4))  # the tilted mesh is the input, as a scan would be
    assert layout_of(tilted) is None and layout_of(tilted.name) is None and layout_of(base) is not None
    with pytest.raises(SceneError, match=r"layout does not describe this mesh.*narutojax.sim.free_space.sample_free_points"):
        sample_free_points(tilted, 5, seed=0)


# --- gravity from the mesh -----------------------------------------------------------------------

GRAVITY_CASES = [("room", 0, "tilt"), ("room", 1, "tilt"), ("room", 2, "tilt,noise"), ("office", 0, "tilt"), ("office", 1, "tilt,noise")]
GRAVITY_CASES += [("apartment", 0, "tilt"), ("room", 3, "open_ceiling,holes,tilt"), ("office", 2, "open_side,tilt")]


@pytest.mark.parametrize("preset,seed,traits", GRAVITY_CASES)
@pytest.mark.slow
def test_up_axis_auto_recovers_gravity_of_a_tilted_scene(preset, seed, traits):
    spec = f"procedural:{preset}:{seed}:{traits}"
    tilted, upright = load(spec), load(spec, up_axis="auto")
    true_up = layout_frame(tilted)[:3, :3] @ [0.0, 0.0, 1.0]  # the layout's +z in the tilted mesh's frame
    error = angle_deg(upright.to_world[:3, :3] @ true_up, [0.0, 0.0, 1.0])
    assert error < 2.0, f"{spec}: gravity off by {error:.3f} deg"
    np.testing.assert_allclose(orient.up_in_input(upright.to_world), true_up, atol=np.radians(2.0))
    # the floor is at the bottom: upward faces at the lowest height cover the floor area
    normal, centre = normals_and_centres(upright)
    floor = (normal[:, 2] > 0.99) & (centre[:, 2] < upright.vertices[:, 2].min() + 0.03)
    area = 0.5 * np.linalg.norm(np.cross(*(upright.triangles()[:, 1:] - upright.triangles()[:, :1]).transpose(1, 0, 2)), axis=1)
    rooms = procedural_layout(preset, seed).rooms
    assert area[floor].sum() > 0.5 * np.prod(rooms[:, 1, :2] - rooms[:, 0, :2], axis=1).sum()
    assert upright.name == tilted.name and layout_of(upright) is None


@pytest.mark.slow
def test_up_axis_auto_keeps_an_upright_scene_and_finds_y_up():
    upright = load("procedural:office:0", up_axis="auto")
    np.testing.assert_allclose(upright.to_world, np.eye(4), atol=1e-6)
    est = orient.estimate_up(load("procedural:office:0").vertices[:, [0, 2, 1]] * [1, 1, -1], load("procedural:office:0").faces)
    assert angle_deg(est.up, [0.0, 1.0, 0.0]) < 0.01  # (x, y, z) -> (x, z, -y): the floor normal follows to +y
    assert est.score > 1.1 * est.runner_up and est.tilt_deg == pytest.approx(90.0, abs=0.01)


def test_up_axis_auto_on_a_mesh_file(tmp_path):
    tilted = load("procedural:room:1:tilt")
    trimesh.Trimesh(tilted.vertices, tilted.faces, process=False).export(tmp_path / "scan.ply")
    scene = scenes.load(str(tmp_path / "scan.ply"), SceneConfig(up_axis="auto"))
    true_up = layout_frame(tilted)[:3, :3] @ [0.0, 0.0, 1.0]
    assert angle_deg(scene.to_world[:3, :3] @ true_up, [0, 0, 1]) < 2.0
    np.testing.assert_allclose(orient.to_input_frame(scene.vertices, scene.to_world), tilted.vertices, atol=1e-5)
    assert "deg from input +z" in orient.describe(scene.to_world, "auto")


# --- scene.rotation and the export back to the input frame ----------------------------------------


def box_file(tmp_path):
    mesh = trimesh.creation.box((2.0, 1.0, 0.5))
    mesh.apply_translation([0.3, -0.2, 0.1])
    mesh.invert()
    path = tmp_path / "box.ply"
    mesh.export(path)
    return path, np.asarray(mesh.vertices, np.float64)


def test_euler_rotation_equals_the_same_rotation_as_a_matrix(tmp_path):
    path, raw = box_file(tmp_path)
    euler = (10.0, -20.0, 35.0)
    matrix = Rotation.from_euler("xyz", euler, degrees=True).as_matrix()  # scipy lower case: extrinsic x-y-z
    np.testing.assert_allclose(orient.rotation_matrix(euler), matrix, atol=1e-12)
    a = scenes.load(str(path), SceneConfig(rotation=euler))
    b = scenes.load(str(path), SceneConfig(rotation=tuple(map(tuple, np.round(matrix, 6)))))
    np.testing.assert_allclose(a.vertices, raw @ matrix.T, atol=1e-6)
    np.testing.assert_allclose(a.vertices, b.vertices, atol=1e-5)
    np.testing.assert_allclose(a.to_world, b.to_world, atol=1e-5)
    # through --set, and applied after up_axis on a procedural scene too
    cfg = C.override(C.PRESETS["demo"](), ["scene.rotation=[10, -20, 35]", "scene.up_axis=y"])
    assert cfg.scene.rotation == euler
    room = scenes.load("procedural:room:0", cfg.scene)
    np.testing.assert_allclose(room.to_world[:3, :3], matrix @ orient.UP_ROTATIONS["y"], atol=1e-12)
    np.testing.assert_allclose(room.vertices, orient.apply_transform(load("procedural:room:0").vertices, room.to_world), atol=1e-5)
    lo, hi = room.vertices.min(axis=0), room.vertices.max(axis=0)
    np.testing.assert_allclose(room.bound, np.stack([lo - 0.1, hi + 0.1], axis=1), atol=1e-5)


@pytest.mark.parametrize(
    "rotation,message",
    [
        ((1.0, 2.0), r"scene.rotation: expected 3 Euler angles .* got shape \(2,\)"),
        (((1.0, 0.0), (0.0, 1.0)), r"scene.rotation: expected .* got shape \(2, 2\)"),
        (((1.0, 0.0, 0.0), (0.0, 2.0, 0.0), (0.0, 0.0, 1.0)), r"scene.rotation: the 3x3 matrix is not orthonormal"),
        (((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, -1.0)), r"scene.rotation: the 3x3 matrix is a reflection"),
        ((float("nan"), 0.0, 0.0), r"scene.rotation: non-finite"),
        (("a", "b", "c"), r"scene.rotation: expected 3 Euler angles"),
    ],
)
def test_bad_rotation_is_a_clear_error(tmp_path, rotation, message):
    path, _ = box_file(tmp_path)
    with pytest.raises(SceneError, match=message):
        scenes.load(str(path), SceneConfig(rotation=rotation))
    with pytest.raises(SceneError, match=message):
        scenes.load("procedural:room:0", SceneConfig(rotation=rotation))


def test_bad_up_axis_is_a_clear_error(tmp_path):
    path, _ = box_file(tmp_path)
    with pytest.raises(ValueError, match=r"config field scene.up_axis must be one of 'x', 'y', 'z', 'auto', got 'w'"):
        SceneConfig(up_axis="w")
    with pytest.raises(SceneError, match=r"scene.up_axis must be one of x, y, z, auto, got 'w'"):
        scenes.load_mesh_file(str(path), up_axis="w")


def test_export_in_the_input_frame_round_trips(tmp_path):
    path, raw = box_file(tmp_path)
    scene = scenes.load(str(path), SceneConfig(unit_scale=0.5, up_axis="y", rotation=(5.0, -10.0, 40.0)))
    world = orient.apply_transform(raw, scene.to_world)
    np.testing.assert_allclose(scene.vertices, world, atol=1e-6)
    np.testing.assert_allclose(orient.to_input_frame(scene.vertices, scene.to_world), raw, atol=1e-5)
    np.testing.assert_allclose(np.linalg.det(scene.to_world[:3, :3]), 0.5**3, rtol=1e-12)
    # poses: a rigid camera in the input frame, carried to the world and back
    rng = np.random.default_rng(0)
    c2w_in = np.tile(np.eye(4), (5, 1, 1))
    c2w_in[:, :3, :3] = Rotation.from_rotvec(rng.normal(size=(5, 3))).as_matrix()
    c2w_in[:, :3, 3] = rng.normal(size=(5, 3))
    rot = scene.to_world[:3, :3] / 0.5
    c2w_world = np.array(c2w_in)
    c2w_world[:, :3, :3] = rot @ c2w_in[:, :3, :3]
    c2w_world[:, :3, 3] = orient.apply_transform(c2w_in[:, :3, 3], scene.to_world)
    back = orient.poses_to_input_frame(c2w_world, scene.to_world)
    np.testing.assert_allclose(back, c2w_in, atol=1e-9)
    np.testing.assert_allclose(orient.poses_to_input_frame(c2w_world[0], scene.to_world), c2w_in[0], atol=1e-9)
    # a Replica preset bound belongs to the release frame: a rotated mesh uses its own box
    (tmp_path / "office0_mesh.ply").write_bytes(path.read_bytes())
    rotated = scenes.load("replica:office0", SceneConfig(data_root=str(tmp_path), rotation=(0.0, 0.0, 90.0)))
    lo, hi = rotated.vertices.min(axis=0), rotated.vertices.max(axis=0)
    np.testing.assert_allclose(rotated.bound, np.stack([lo - 0.1, hi + 0.1], axis=1), atol=1e-6)
