"""The observed space of a run's frames and the mesh of only that (mapping.mesh_observed_only), against
hand-made cases: a camera in a box room with a sealed box that no ray enters."""

import numpy as np
import pytest
import trimesh

from narutojax import geometry
from narutojax.config import CameraConfig
from narutojax.eval import observed as obs
from narutojax.ground_truth.distance import MeshDistance
from narutojax.mapping.frame import MISS_DEPTH
from narutojax.passive import SensorFrames
from narutojax.planning.box_scenes import box, box_room, merge
from narutojax.scenes.base import make_scene
from narutojax.sim import Sensor

CAMERA = CameraConfig(downsample=10)


@pytest.fixture(scope="module")
def room():
    """A 4 x 3 x 2.5 m room with a closed 1 m box on the floor; the camera at (1, 1.5, 1.2) looks +x."""
    vertices, faces, bound = box_room(size=(4.0, 3.0, 2.5), furniture=[((2.5, 1.0, 0.0), (3.5, 2.0, 1.0))])
    scene = make_scene(vertices, faces, "room", bound=bound)
    sensor = Sensor(scene, CAMERA)
    poses = np.stack([geometry.look_at([1.0, 1.5, 1.2], [3.0, 1.5, 1.0]), geometry.look_at([1.0, 1.5, 1.2], [3.0, 0.5, 1.0])]).astype(np.float64)
    space = obs.observed_space(SensorFrames(sensor), CAMERA, poses, bound, band=0.1, miss_depth=MISS_DEPTH)
    yield scene, sensor, poses, bound, space
    sensor.close()


def test_the_surface_the_rays_returned_from_is_observed(room):
    _, _, _, _, space = room
    assert space.contains(np.array([[2.5, 1.5, 0.5], [2.5, 1.2, 0.8], [4.0, 1.5, 1.5]])).all()  # box front, the wall above it
    assert space.voxel == obs.VOXEL and 0.0 < space.share < 0.2


def test_free_space_the_rays_crossed_holds_no_observed_surface(room):
    _, _, _, _, space = room
    assert not space.contains(np.array([[1.0, 1.5, 1.2], [1.8, 1.5, 1.1], [2.0, 1.2, 1.5]])).any()  # the camera, the air before the box


def test_space_no_ray_reaches_is_unobserved(room):
    _, _, _, _, space = room
    # inside the closed box, behind it, and behind the camera (it looks +x)
    assert not space.contains(np.array([[3.0, 1.5, 0.5], [3.8, 1.5, 0.4], [0.2, 1.5, 1.2]])).any()
    assert not space.contains(np.array([[-5.0, 0.0, 0.0]])).any()  # outside the grid


def test_the_mesh_keeps_observed_faces_and_reports_the_share_it_left_out(room):
    _, _, _, _, space = room
    seen = box(np.array([2.49, 1.1, 0.3]), np.array([2.51, 1.9, 1.0]))  # a thin slab on the box front, where the camera looks: seen
    hidden = box(np.array([2.9, 1.3, 0.3]), np.array([3.1, 1.7, 0.7]))  # a phantom inside the sealed box
    vertices, faces = merge([seen, hidden])
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    mesh.visual.vertex_colors = np.tile([10, 20, 30, 255], (len(vertices), 1)).astype(np.uint8)
    kept, share = obs.observed_only(mesh, space)
    areas = mesh.area_faces
    inside_box = np.all((mesh.triangles_center > [2.6, 1.05, 0.05]) & (mesh.triangles_center < [3.45, 1.95, 0.95]), axis=1)
    assert share == pytest.approx(areas[inside_box].sum() / areas.sum(), rel=1e-9)
    assert len(kept.faces) == int((~inside_box).sum()) and np.all(kept.visual.vertex_colors[:, :3] == [10, 20, 30])
    empty, none = obs.observed_only(trimesh.Trimesh(), space)
    assert len(empty.faces) == 0 and none == 0.0


def test_phantom_share_counts_area_farther_than_30_cm_from_the_gt(room):
    scene = room[0]
    near = box(np.array([1.0, 1.0, 0.05]), np.array([2.0, 2.0, 0.15]))  # 5-15 cm above the floor: not phantom
    floating = box(np.array([0.6, 1.0, 1.0]), np.array([1.6, 2.0, 1.1]))  # 1 m up, 0.6 m from every GT face: phantom
    vertices, faces = merge([near, floating])
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    share = obs.phantom_area_share(mesh, MeshDistance(scene.vertices, scene.faces).distance)
    assert share == pytest.approx(0.5, abs=1e-6)  # two boxes of equal area
    assert obs.phantom_area_share(trimesh.Trimesh(), lambda p: p) == 0.0


def test_frames_are_rendered_at_the_true_pose_and_laid_out_from_the_map_pose(room):
    _, sensor, poses, bound, space = room
    shifted = poses.copy()
    shifted[:, 0, 3] += 0.3  # the map's poses 30 cm ahead of where the camera was
    moved = obs.observed_space(SensorFrames(sensor), CAMERA, shifted, bound, band=0.1, miss_depth=MISS_DEPTH, sensor_poses=poses)
    assert moved.contains(np.array([[2.8, 1.5, 0.5]])).all() and not moved.contains(np.array([[2.5, 1.5, 0.5]])).any()
    assert space.contains(np.array([[2.5, 1.5, 0.5]])).all()


def test_marks_made_frame_by_frame_equal_the_marks_made_at_once(room):
    _, sensor, poses, bound, space = room
    marks = obs.SurfaceMarks(bound, band=0.1)
    for t, pose in enumerate(poses):
        marks.mark(SensorFrames(sensor), CAMERA, pose[None], first_frame=t, miss_depth=MISS_DEPTH)
    assert np.array_equal(marks.space().mask, space.mask)
    assert marks.count == obs.SurfaceMarks(bound, 0.1).mark(SensorFrames(sensor), CAMERA, poses, miss_depth=MISS_DEPTH).count > 0


def test_the_count_is_of_20_cm_cells_holding_a_mark():
    marks = obs.SurfaceMarks(np.array([[0.0, 1.0], [0.0, 1.0], [0.0, 0.5]]), band=0.1)
    for voxel in [(0, 0, 0), (1, 2, 3), (3, 3, 3), (4, 0, 0), (19, 19, 9)]:  # the first three in one cell
        marks.mask[voxel] = True
    assert marks.mask.shape == (20, 20, 10) and marks.count == 3


def test_a_nearer_view_of_the_same_surface_adds_little_and_a_new_wall_much(room):
    _, sensor, _, bound, _ = room
    source = SensorFrames(sensor)
    first = obs.SurfaceMarks(bound, 0.1).mark(source, CAMERA, geometry.look_at([1.0, 1.5, 1.2], [3.0, 1.5, 0.8])[None], miss_depth=MISS_DEPTH)
    before = first.count
    first.mark(source, CAMERA, geometry.look_at([1.4, 1.4, 1.1], [3.0, 1.5, 0.8])[None], first_frame=1, miss_depth=MISS_DEPTH)
    again = first.count - before
    turned = obs.SurfaceMarks(bound, 0.1).mark(source, CAMERA, geometry.look_at([1.0, 1.5, 1.2], [1.0, -1.0, 0.8])[None], miss_depth=MISS_DEPTH)
    assert again < 0.15 * before and turned.count > 0.3 * before  # a new wall adds as much as it shows
