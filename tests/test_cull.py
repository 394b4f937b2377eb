"""Mesh culling: frustum + occlusion by MuJoCo ray casting, against a brute-force numpy reference."""

import numpy as np
import pytest
import trimesh

from narutojax import geometry
from narutojax.config import CameraConfig
from narutojax.eval.cull import cull_face_mask, cull_mesh, fibonacci_directions, observe_vertices, project, virtual_cameras
from narutojax.scenes.base import make_scene

CAMERA = CameraConfig(downsample=10)  # 120 x 68 pixels, 90 deg horizontal field of view


def grid_box(lo, hi, cell):
    """An axis-aligned box surface whose 6 sides are grids of about ``cell`` squares (2 triangles each)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    vertices, faces = [], []
    for axis in range(3):
        a, b = [k for k in range(3) if k != axis]
        na, nb = (max(1, int(round((hi[k] - lo[k]) / cell))) for k in (a, b))
        ua, ub = np.linspace(lo[a], hi[a], na + 1), np.linspace(lo[b], hi[b], nb + 1)
        for side in (lo[axis], hi[axis]):
            base = sum(len(v) for v in vertices)
            ga, gb = np.meshgrid(ua, ub, indexing="ij")
            pts = np.zeros((ga.size, 3))
            pts[:, axis], pts[:, a], pts[:, b] = side, ga.ravel(), gb.ravel()
            vertices.append(pts)
            for i in range(na):
                for j in range(nb):
                    p, q, r, s = i * (nb + 1) + j, (i + 1) * (nb + 1) + j, (i + 1) * (nb + 1) + j + 1, i * (nb + 1) + j + 1
                    faces += [[base + p, base + q, base + r], [base + p, base + r, base + s]]
    return np.concatenate(vertices), np.asarray(faces)


def join(*parts):
    vertices, faces, offset = [], [], 0
    for v, f in parts:
        vertices.append(v)
        faces.append(f + offset)
        offset += len(v)
    return np.concatenate(vertices), np.concatenate(faces)


ROOM = ((0.0, 0.0, 0.0), (4.0, 3.0, 2.5))
PANEL = ((2.5, 1.0, 0.5), (2.6, 2.0, 2.0))  # a free-standing wall between the camera and the far wall


def room_with_panel():
    return join(grid_box(*ROOM, 0.25), grid_box(*PANEL, 0.1))


def camera_looking_at_far_wall():
    # slightly off-axis so that no vertex lies exactly on a frustum border
    return np.asarray(geometry.look_at(np.array([1.03, 1.47, 1.21]), np.array([4.0, 1.52, 1.18])), np.float64)


def numpy_caster(vertices, faces):
    """Two-sided Moller-Trumbore against every triangle: the slow obvious ray caster."""
    tri = vertices[faces]

    def cast(origin, directions):
        e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
        out = np.zeros(len(directions))
        for start in range(0, len(directions), 256):
            d = directions[start : start + 256]
            p = np.cross(d[:, None, :], e2[None])
            det = np.einsum("rfk,fk->rf", p, e1)
            ok = np.abs(det) > 1e-12
            inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
            s = origin[None, :] - tri[:, 0]
            u = np.einsum("rfk,fk->rf", p, s) * inv
            q = np.cross(s, e1)
            v = np.einsum("rk,fk->rf", d, q) * inv
            t = np.einsum("fk,fk->f", e2, q)[None, :] * inv
            hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9)
            t = np.where(hit, t, np.inf).min(axis=1)
            out[start : start + 256] = np.where(np.isfinite(t), t, 0.0)
        return out

    return cast


def reference_keep(vertices, faces, poses, camera, eps=0.03, near=0.01):
    """Per vertex and camera, with loops: in frustum? any triangle hit closer than z - eps?"""
    fx, fy, cx, cy = camera.intrinsics
    w, h = camera.image_width, camera.image_height
    cast = numpy_caster(vertices, faces)
    frustum = np.zeros(len(vertices), bool)
    seen = np.zeros(len(vertices), bool)
    for c2w in poses:
        for i, x in enumerate(vertices):
            cam = c2w[:3, :3].T @ (x - c2w[:3, 3])
            if cam[2] <= near or cam[2] > camera.max_depth:
                continue
            u, v = fx * cam[0] / cam[2] + cx, fy * cam[1] / cam[2] + cy
            if not (0 <= u <= w - 1 and 0 <= v <= h - 1):
                continue
            frustum[i] = True
            depth = cast(c2w[:3, 3], (c2w[:3, :3] @ (cam / cam[2]))[None])[0]
            if depth == 0 or cam[2] <= depth + eps:
                seen[i] = True
    return np.array([frustum[f].any() and seen[f].any() for f in faces])


def test_project_matches_pinhole_formula():
    c2w = camera_looking_at_far_wall()
    points = np.array([[4.0, 1.5, 1.2], [3.0, 0.5, 2.0]])
    cam, u, v = project(points, c2w, CAMERA)
    fx, fy, cx, cy = CAMERA.intrinsics
    for k, p in enumerate(points):
        expect = np.linalg.inv(c2w) @ np.append(p, 1.0)
        np.testing.assert_allclose(cam[k], expect[:3], atol=1e-6)
        assert u[k] == pytest.approx(fx * expect[0] / expect[2] + cx)
        assert v[k] == pytest.approx(fy * expect[1] / expect[2] + cy)


def test_numpy_caster_hits_the_nearest_surface():
    vertices, faces = room_with_panel()
    cast = numpy_caster(vertices, faces)
    origin = np.array([1.0, 1.5, 1.25])
    depth = cast(origin, np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -2.0], [-1.0, 0.2, 0.0]]))
    np.testing.assert_allclose(depth, [1.5, 0.625, 1.0], atol=1e-9)


def test_culling_matches_brute_force_reference():
    vertices, faces = room_with_panel()
    poses = camera_looking_at_far_wall()[None]
    expect = reference_keep(vertices, faces, poses, CAMERA)
    keep_numpy = cull_face_mask(vertices, faces, poses, CAMERA, numpy_caster(vertices, faces))
    np.testing.assert_array_equal(keep_numpy, expect)
    keep_mujoco = cull_mesh(trimesh.Trimesh(vertices, faces, process=False), poses, CAMERA, every=1)
    mujoco_mask = cull_face_mask(vertices, faces, poses, CAMERA, _sensor_cast(vertices, faces))
    np.testing.assert_array_equal(mujoco_mask, expect)
    assert len(keep_mujoco.faces) == int(expect.sum())


def _sensor_cast(vertices, faces):
    from narutojax.sim import Sensor

    sensor = Sensor(make_scene(vertices, faces, name="room"), CAMERA, threads=1)
    return lambda origin, directions: sensor.cast(origin, directions, with_color=False).depth


def test_unseen_and_hidden_faces_are_removed_and_visible_faces_kept():
    vertices, faces = room_with_panel()
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    keep = cull_face_mask(vertices, faces, camera_looking_at_far_wall()[None], CAMERA, _sensor_cast(vertices, faces))
    centre = vertices[faces].mean(axis=1)
    n_room = len(grid_box(*ROOM, 0.25)[1])
    room, panel = np.arange(len(faces)) < n_room, np.arange(len(faces)) >= n_room
    behind_camera = room & (centre[:, 0] < 0.01)  # the wall behind the camera
    far_wall = room & (centre[:, 0] > 3.99)
    shadow = far_wall & (centre[:, 1] > 0.8) & (centre[:, 1] < 2.2)  # the panel's shadow on the far wall
    lit = far_wall & ((centre[:, 1] < 0.4) | (centre[:, 1] > 2.6))
    panel_front = panel & (centre[:, 0] < 2.501)
    panel_back = panel & (centre[:, 0] > 2.599)
    assert not keep[behind_camera].any()
    assert not keep[shadow].any() and shadow.sum() >= 20
    assert not keep[panel_back].any()
    assert keep[lit].all() and lit.sum() >= 20
    assert keep[panel_front].all()
    culled = cull_mesh(mesh, camera_looking_at_far_wall()[None], CAMERA, every=1)
    assert len(culled.faces) == int(keep.sum())


def test_every_thins_the_poses():
    vertices, faces = grid_box(*ROOM, 0.5)
    forward = camera_looking_at_far_wall()
    backward = np.asarray(geometry.look_at(np.array([3.01, 1.52, 1.23]), np.array([0.0, 1.49, 1.2])), np.float64)
    poses = np.stack([forward, backward])
    cast = numpy_caster(vertices, faces)
    near_wall = vertices[faces].mean(axis=1)[:, 0] < 0.01
    every2 = cull_mesh((vertices, faces), poses, CAMERA, every=2, caster=cast)[1]
    every1 = cull_mesh((vertices, faces), poses, CAMERA, every=1, caster=cast)[1]
    assert not np.any(vertices[every2].mean(axis=1)[:, 0] < 0.01)
    assert len(every1) > len(every2) and near_wall.any()


def test_virtual_cameras_cover_the_sphere():
    points = np.array([[1.0, 2.0, 1.5], [2.0, 1.0, 0.5]])
    poses = virtual_cameras(points, n_dirs=14)
    assert poses.shape == (28, 4, 4)
    np.testing.assert_allclose(poses[:14, :3, 3], np.repeat(points[:1], 14, axis=0), atol=1e-6)
    rot = poses[:, :3, :3]
    np.testing.assert_allclose(np.einsum("nij,nik->njk", rot, rot), np.broadcast_to(np.eye(3), rot.shape), atol=1e-5)
    np.testing.assert_allclose(rot[:14, :, 2], fibonacci_directions(14), atol=1e-5)
    # every direction is inside the field of view (45 x 29.5 deg half angles) of some camera
    probe = fibonacci_directions(2000)
    cam = np.einsum("nji,mj->mni", rot[:14], probe)  # probe in each camera's frame
    fx, fy, cx, cy = CAMERA.intrinsics
    with np.errstate(divide="ignore", invalid="ignore"):
        u, v = fx * cam[..., 0] / cam[..., 2] + cx, fy * cam[..., 1] / cam[..., 2] + cy
        inside = (cam[..., 2] > 0) & (u >= 0) & (u <= CAMERA.image_width - 1) & (v >= 0) & (v <= CAMERA.image_height - 1)
    assert inside.any(axis=1).mean() > 0.97


def test_gt_culling_with_virtual_cameras_removes_unseeable_faces():
    box_lo, box_hi = (2.0, 1.0, 0.0), (3.0, 2.0, 0.5)  # a box standing on the floor
    vertices, faces = join(grid_box(*ROOM, 0.25), grid_box(box_lo, box_hi, 0.125))
    scene = make_scene(vertices, faces, name="room", face_colors=np.full((len(faces), 3), 0.5))
    # (not round numbers: MuJoCo's ray-triangle test can let a ray through a shared edge exactly hit)
    gx, gy, gz = np.meshgrid([0.71, 2.03, 3.29], [0.62, 2.37], [1.21, 1.97], indexing="ij")
    poses = virtual_cameras(np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1), n_dirs=14)
    culled = cull_mesh(scene, poses, CAMERA, every=1)
    assert culled.faces.shape[0] == culled.face_colors.shape[0] < len(faces)
    kept = {tuple(f) for f in culled.faces.tolist()}
    keep = np.array([tuple(f) in kept for f in faces.tolist()])
    centre = vertices[faces].mean(axis=1)
    n_room = len(grid_box(*ROOM, 0.25)[1])
    box = np.arange(len(faces)) >= n_room
    # faces whose three corners lie strictly inside the box's footprint on the floor
    corner = vertices[faces]
    inner = np.all((corner[..., 0] > 2.01) & (corner[..., 0] < 2.99) & (corner[..., 1] > 1.01) & (corner[..., 1] < 1.99), axis=1)
    box_bottom_inner = box & (centre[:, 2] < 1e-6) & inner
    floor_under_box = ~box & (centre[:, 2] < 1e-6) & inner
    box_top = box & (centre[:, 2] > 0.5 - 1e-6)
    assert box_bottom_inner.sum() >= 8 and not keep[box_bottom_inner].any()
    assert floor_under_box.sum() >= 4 and not keep[floor_under_box].any()
    assert keep[box_top].all()
    assert keep[~box & ~floor_under_box].mean() > 0.99  # the room's walls, floor and ceiling stay


def test_observe_skips_observed_vertices_and_checks_arguments():
    vertices, faces = grid_box(*ROOM, 1.0)
    calls = []
    cast = numpy_caster(vertices, faces)

    def counting(origin, directions):
        calls.append(len(directions))
        return cast(origin, directions)

    pose = camera_looking_at_far_wall()
    _, observed = observe_vertices(vertices, np.stack([pose, pose]), CAMERA, counting)
    assert len(calls) == 1 and observed.sum() == calls[0]
    with pytest.raises(ValueError, match="every"):
        cull_mesh((vertices, faces), pose[None], CAMERA, every=0)
    with pytest.raises(ValueError, match="poses"):
        cull_mesh((vertices, faces), np.zeros((3, 3)), CAMERA)
    with pytest.raises(ValueError, match="n_dirs"):
        virtual_cameras(np.zeros((1, 3)), n_dirs=0)
