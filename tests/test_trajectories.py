"""Pose files and the built-in passive scans (orbit, lawn-mower)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from narutojax import geometry, scenes, trajectories
from narutojax.config import CameraConfig
from narutojax.sim import Sensor


@pytest.fixture(scope="module")
def room_sensor():
    sensor = Sensor(scenes.load("procedural:room"), CameraConfig(downsample=8))
    yield sensor
    sensor.close()


def _random_poses(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    poses = [geometry.look_at(rng.uniform(-2, 2, 3), rng.uniform(-2, 2, 3) + np.array([0.0, 0.0, 0.1])) for _ in range(n)]
    return np.stack([np.asarray(p) for p in poses]).astype(np.float32)


def test_tum_quaternions_match_the_jax_conversions(tmp_path):
    poses = _random_poses(20, 3)
    flip = np.eye(4, dtype=np.float32)
    flip[:3, :3] = np.diag([1.0, -1.0, -1.0])  # a 180 deg turn: the w ~ 0 branch
    poses = np.concatenate([poses, flip[None], np.eye(4, dtype=np.float32)[None]])
    trajectories.write_tum(tmp_path / "q.txt", poses)
    rows = np.loadtxt(tmp_path / "q.txt")
    quats = rows[:, [7, 4, 5, 6]]  # (w, x, y, z)
    for pose, q in zip(poses, quats):
        np.testing.assert_allclose(q, np.asarray(geometry.rotmat_to_quat(pose[:3, :3])), atol=1e-6)
    back = trajectories.read_poses(tmp_path / "q.txt")
    for q, pose in zip(quats, back):
        np.testing.assert_allclose(pose[:3, :3], np.asarray(geometry.quat_to_rotmat(q.astype(np.float32))), atol=1e-6)
    np.testing.assert_allclose(back, poses, atol=2e-6)
    assert np.all(quats[:, 0] >= 0) and np.allclose(np.linalg.norm(quats, axis=1), 1.0, atol=1e-7)


def test_tum_round_trip_and_4x4_files(tmp_path):
    poses = _random_poses(12, 0)
    trajectories.write_tum(tmp_path / "t.txt", poses)
    np.testing.assert_allclose(trajectories.read_poses(tmp_path / "t.txt"), poses, atol=2e-6)
    np.savetxt(tmp_path / "one_line.txt", poses.reshape(len(poses), 16))
    np.testing.assert_allclose(trajectories.read_poses(tmp_path / "one_line.txt"), poses, atol=1e-6)
    np.savetxt(tmp_path / "blocks.txt", poses.reshape(-1, 4))
    np.testing.assert_allclose(trajectories.read_poses(tmp_path / "blocks.txt"), poses, atol=1e-6)
    # a straight path of 3 m in 4 steps
    line = np.stack([np.eye(4, dtype=np.float32)] * 4)
    line[:, 0, 3] = [0.0, 1.0, 2.0, 3.0]
    assert trajectories.path_length(line) == pytest.approx(3.0)


@pytest.mark.parametrize(
    "text, message",
    [
        ("", "holds no poses"),
        ("0 1 2 3 0 0 0\n", "expected TUM lines"),
        ("0 1 2 3 a 0 0 1\n", "line 1: not numbers"),
        ("1 0 0 0\n0 1 0 0\n0 0 1 0\n", "not a whole number of 4x4 poses"),
        ("0 1 2 nan 0 0 0 1\n", "non-finite"),
    ],
)
def test_bad_pose_files_name_the_file_and_the_fault(tmp_path, text, message):
    path = tmp_path / "bad.txt"
    path.write_text(text)
    with pytest.raises(ValueError, match=message) as err:
        trajectories.read_poses(path)
    assert "bad.txt" in str(err.value)
    with pytest.raises(FileNotFoundError, match="missing.txt"):
        trajectories.read_poses(tmp_path / "missing.txt")


def _step_sizes(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(translation metres (T-1,), rotation degrees (T-1,)) between consecutive poses."""
    rot = poses[:, :3, :3].astype(np.float64)
    cos = np.clip((np.einsum("nij,nij->n", rot[:-1], rot[1:]) - 1.0) / 2.0, -1.0, 1.0)
    return np.linalg.norm(np.diff(poses[:, :3, 3].astype(np.float64), axis=0), axis=1), np.degrees(np.arccos(cos))


def test_limit_motion_keeps_the_limits_and_catches_up():
    start = np.eye(4, dtype=np.float32)
    jump = np.asarray(geometry.look_at(np.array([1.0, 0.0, 0.0]), np.array([1.0, 5.0, 0.0])), np.float32)
    poses = np.stack([start] + [jump] * 14)
    followed = trajectories.limit_motion(poses)
    step, turn = _step_sizes(followed)
    assert step.max() <= 0.1 + 1e-6 and turn.max() <= 10.0 + 1e-6
    # 1 m at 10 cm a step: the agent arrives at the 11th frame (a 90+ deg turn alongside)
    np.testing.assert_allclose(followed[-1], jump, atol=1e-3)
    assert np.linalg.norm(followed[9, :3, 3] - jump[:3, 3]) > 1e-3
    slow = np.stack([start, start.copy()])
    slow[1, 0, 3] = 0.05
    np.testing.assert_allclose(trajectories.limit_motion(slow), slow, atol=1e-6)  # within limits: unchanged


@pytest.mark.parametrize("scan", [trajectories.orbit, trajectories.lawn_mower])
@pytest.mark.slow
def test_scans_are_rigid_within_the_motion_limits_and_clear_of_the_geometry(room_sensor, scan):
    poses = scan(room_sensor, 120)
    step, turn = _step_sizes(poses)
    assert step.max() <= 0.1 + 1e-6 and turn.max() <= 10.0 + 1e-6
    rot = poses[:, :3, :3].astype(np.float64)
    np.testing.assert_allclose(rot @ np.transpose(rot, (0, 2, 1)), np.broadcast_to(np.eye(3), rot.shape), atol=1e-5)
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-5)
    centres = poses[:, :3, 3]
    bound = np.asarray(room_sensor.scene.bound)
    assert np.all((centres > bound[:, 0]) & (centres < bound[:, 1]))
    # targets keep 25 cm; where the scan is too fast, the lagging follower cuts corners, but never
    # within the planner's 8 cm (agent radius + collision margin)
    assert np.all(room_sensor.distance_to_surface(centres, 0.08) > 0.08)
    assert all(room_sensor.segment_free(a, b, radius=0.05) for a, b in zip(centres[:-1], centres[1:]))


def _surface_coverage(sensor, poses: np.ndarray, n_points: int = 40_000) -> float:
    """Percent of GT surface samples within 5 cm of a depth point seen from ``poses`` (a slow,
    obvious back-projection of every pixel)."""
    observed = []
    for c2w in poses:
        _, depth = sensor.render(c2w)
        d = depth.reshape(-1)
        hit = d > 0
        camera_points = sensor._camera_dirs[hit] * d[hit, None]
        observed.append(camera_points @ c2w[:3, :3].T + c2w[:3, 3])
    mesh = trimesh.Trimesh(sensor.scene.vertices, sensor.scene.faces, process=False)
    gt, _ = trimesh.sample.sample_surface(mesh, n_points, seed=0)
    dist, _ = cKDTree(np.concatenate(observed)).query(gt, distance_upper_bound=0.05)
    return 100.0 * float(np.mean(dist < 0.05))


@pytest.mark.integration
def test_turning_orbit_sees_the_whole_room(room_sensor):
    """The 400-frame orbit (every 8th frame rendered here, 1/8 of the pixels) sees at least 90 % of
    the room's surface (measured 96.9 %); a view fixed to the orbit does not (59 %; that was the
    first design: 67 % completion)."""
    turning = _surface_coverage(room_sensor, trajectories.orbit(room_sensor, 400)[::8])
    fixed = _surface_coverage(room_sensor, trajectories.orbit(room_sensor, 400, turns=0.0)[::8])
    assert turning >= 92.0
    assert fixed < 80.0


def test_a_closed_orbit_ends_where_and_as_it_began_within_the_motion_limits(room_sensor):
    poses = trajectories.closed_orbit(room_sensor, 600)
    assert poses.shape == (600, 4, 4)
    np.testing.assert_allclose(poses[-1, :3, 3], poses[0, :3, 3], atol=1e-4)
    assert np.degrees(float(geometry.rotation_angle(poses[-1, :3, :3], poses[0, :3, :3]))) < 0.05
    steps = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    turns = [np.degrees(float(geometry.rotation_angle(a[:3, :3], b[:3, :3]))) for a, b in zip(poses[:-1], poses[1:])]
    assert steps.max() <= 0.1 and max(turns) <= 10.0
    assert np.ptp(poses[:, 0, 3]) > 1.0  # it goes round the room, not in place
    with pytest.raises(ValueError, match="whole lap"):
        trajectories.closed_orbit(room_sensor, 20)
