"""Depth odometry (the tracker's ICP front end) against slow references on an analytic box room."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from narutojax import config as C
from narutojax.mapping.frame import CameraModel
from narutojax.tracking.odometry import (
    OdometryReference,
    make_odometry,
    odometry_grid,
    point_to_plane_system,
    smooth_points,
    vertex_normal_map,
)
from tests.box_room import CAMERA, ROOM, box_room_depth
from tests.box_room import looking as _looking
from tests.box_room import pose as _pose


def _cfg(**fields):
    return dataclasses.replace(C.TrackingConfig(), **{"frontend": "icp", "icp_stride": 1, **fields})


def test_the_grid_and_its_errors():
    index, shape = odometry_grid(CAMERA, 2)
    assert shape == (24, 32) and index[0] == 1 * 64 + 1 and index[1] == 1 * 64 + 3
    with pytest.raises(ValueError, match="tracking.icp_stride"):
        odometry_grid(CAMERA, 0)
    with pytest.raises(ValueError, match="tracking.icp_stride=40"):
        odometry_grid(CAMERA, 40)


def test_vertex_normal_map_matches_a_per_pixel_loop():
    rng = np.random.default_rng(0)
    h, w, r, jump = 9, 11, 1, 0.1
    depth = 2.0 + 0.05 * rng.normal(size=(h, w))
    depth[4:, 6:] += 0.5  # a step: its border pixels are edges
    depth[1, 2] = 0.0  # no return
    depth[7, 3] = -1.0  # a miss
    dirs = np.stack(list(np.meshgrid((np.arange(w) - 5.0) / 10, (np.arange(h) - 4.0) / 10)) + [np.ones((h, w))], axis=-1)
    points, normals, ok = (np.asarray(a) for a in vertex_normal_map(jnp.asarray(depth, jnp.float32), jnp.asarray(dirs, jnp.float32), r, jump))
    for i in range(h):
        for j in range(w):
            def d(a, b):
                return depth[a, b] if 0 <= a < h and 0 <= b < w and depth[a, b] > 0 else 0.0

            def p(a, b):
                return dirs[a, b] * d(a, b) if 0 <= a < h and 0 <= b < w else np.zeros(3)

            centre = d(i, j)
            neighbours = [d(i, j + r), d(i, j - r), d(i + r, j), d(i - r, j)]
            expect_ok = centre > 0 and all(n > 0 and abs(n - centre) <= jump for n in neighbours)
            assert ok[i, j] == expect_ok, (i, j)
            if expect_ok:
                n = np.cross(p(i, j + r) - p(i, j - r), p(i + r, j) - p(i - r, j))
                n /= np.linalg.norm(n)
                n = -n if n @ p(i, j) > 0 else n
                np.testing.assert_allclose(normals[i, j], n, atol=1e-5)
                np.testing.assert_allclose(points[i, j], p(i, j), atol=1e-6)


def test_smooth_points_matches_a_per_pixel_loop():
    rng = np.random.default_rng(2)
    h, w, k, jump = 7, 9, 2, 0.1
    depth = 2.0 + 0.02 * rng.normal(size=(h, w))
    depth[:, 5:] += 0.4  # another surface: never averaged with the first
    depth[3, 3] = 0.0
    points = rng.normal(size=(h, w, 3))
    got = np.asarray(smooth_points(jnp.asarray(points, jnp.float32), jnp.asarray(depth, jnp.float32), k, jump))
    for i in range(h):
        for j in range(w):
            if depth[i, j] <= 0:
                assert np.all(got[i, j] == 0)
                continue
            window = [(a, b) for a in range(i - k, i + k + 1) for b in range(j - k, j + k + 1) if 0 <= a < h and 0 <= b < w and depth[a, b] > 0 and abs(depth[a, b] - depth[i, j]) <= jump]
            np.testing.assert_allclose(got[i, j], np.mean([points[a, b] for a, b in window], axis=0), atol=1e-5)


@pytest.mark.parametrize("interpolate", [False, True])
@pytest.mark.slow
def test_point_to_plane_system_matches_a_brute_force_linearisation(interpolate):
    rng = np.random.default_rng(1)
    index, shape = odometry_grid(CAMERA, 2)
    odo = make_odometry(_cfg(icp_stride=2), CAMERA)
    ref_pose = _looking([1.0, 0.8, 1.4], [3.0, 2.5, 0.4])
    ref_depth = box_room_depth(ref_pose, index).reshape(shape)
    ref_points, ref_normals, ref_ok = vertex_normal_map(jnp.asarray(ref_depth), odo.dirs, 1, 0.1)
    src = np.asarray(ref_points).reshape(-1, 3)[::3] + rng.normal(0, 0.004, (len(index[::3]), 3))
    valid = rng.uniform(size=len(src)) < 0.9
    rel = _pose([0.01, -0.02, 0.01], [0.02, -0.01, 0.015])
    fx, fy, cx, cy = CAMERA.intrinsics
    gi = (fx / 2, fy / 2, (cx - 1) / 2, (cy - 1) / 2)
    max_dist, huber = 0.08, 0.004
    hess, grad, cost, n = point_to_plane_system(jnp.asarray(rel, jnp.float32), jnp.asarray(src, jnp.float32), jnp.asarray(valid), ref_points, ref_normals, ref_ok, gi, max_dist, huber, interpolate)
    P, N, ok = (np.asarray(a, np.float64) for a in (ref_points, ref_normals, ref_ok))
    H_ref, g_ref, cost_ref, n_ref = np.zeros((6, 6)), np.zeros(6), 0.0, 0
    for p, is_valid in zip(src, valid):
        q = rel[:3, :3] @ p + rel[:3, 3]
        x, y = gi[0] * q[0] / q[2] + gi[2], gi[1] * q[1] / q[2] + gi[3]
        if interpolate:  # bilinear between the 4 pixels around the projection, all usable
            col, row = int(np.floor(x)), int(np.floor(y))
            if not (is_valid and q[2] > 1e-3 and 0 <= col < shape[1] - 1 and 0 <= row < shape[0] - 1 and ok[row : row + 2, col : col + 2].all()):
                continue
            fu, fv = x - col, y - row
            weights = {(0, 0): (1 - fu) * (1 - fv), (0, 1): fu * (1 - fv), (1, 0): (1 - fu) * fv, (1, 1): fu * fv}
            v = sum(wt * P[row + a, col + b] for (a, b), wt in weights.items())
            nrm = sum(wt * N[row + a, col + b] for (a, b), wt in weights.items())
            nrm = nrm / np.linalg.norm(nrm)
        else:
            col, row = int(np.round(x)), int(np.round(y))
            if not (is_valid and q[2] > 1e-3 and 0 <= col < shape[1] and 0 <= row < shape[0] and ok[row, col]):
                continue
            v, nrm = P[row, col], N[row, col]
        if np.linalg.norm(q - v) > max_dist:
            continue

        def residual(xi, p=p, v=v, nrm=nrm):
            moved = rel @ _pose(xi[:3], [0, 0, 0])
            return nrm @ (moved[:3, :3] @ p + rel[:3, 3] + xi[3:] - v)

        r = residual(np.zeros(6))
        jac = np.array([(residual(e * 1e-6) - residual(-e * 1e-6)) / 2e-6 for e in np.eye(6)])
        weight = 1.0 if abs(r) <= huber else huber / abs(r)
        H_ref += weight * np.outer(jac, jac)
        g_ref += weight * jac * r
        cost_ref += weight * r * r
        n_ref += 1
    assert int(n) == n_ref > 40
    np.testing.assert_allclose(np.asarray(hess), H_ref, rtol=2e-3, atol=2e-3 * np.abs(H_ref).max())
    np.testing.assert_allclose(np.asarray(grad), g_ref, rtol=2e-3, atol=2e-3 * np.abs(g_ref).max())
    assert float(cost) == pytest.approx(cost_ref, rel=2e-3)


def _aligned(odo, ref_pose, true_pose, prior):
    ref = OdometryReference(depth=jnp.asarray(box_room_depth(ref_pose, odo.pixel_index).reshape(odo.shape)), pose=jnp.asarray(ref_pose, jnp.float32))
    depth = jnp.asarray(box_room_depth(true_pose, odo.pixel_index).reshape(odo.shape))
    pose, metrics = jax.jit(odo.track)(jnp.asarray(prior, jnp.float32), depth, ref)
    return np.asarray(pose, np.float64), metrics


def _errors(pose, truth):
    rel = np.linalg.inv(truth) @ pose
    return 1000 * np.linalg.norm(pose[:3, 3] - truth[:3, 3]), np.degrees(np.linalg.norm(Rotation.from_matrix(rel[:3, :3]).as_rotvec()))


@pytest.mark.parametrize("offset", [([0.01, -0.005, 0.008], [0.006, -0.004, 0.005]), ([-0.015, 0.01, 0.012], [-0.01, 0.008, 0.0])])
@pytest.mark.slow
def test_icp_recovers_the_motion_from_a_perturbed_prior(offset):
    odo = make_odometry(_cfg(), CAMERA)
    ref_pose = _looking([0.9, 0.7, 1.5], [3.5, 2.6, 0.3])  # a corner with the obstacle: every direction is fixed
    true_pose = ref_pose @ _pose([0.02, 0.05, -0.01], [0.05, 0.02, 0.06])
    prior = true_pose @ _pose(*offset)
    assert _errors(prior, true_pose)[0] > 5
    pose, metrics = _aligned(odo, ref_pose, true_pose, prior)
    trans_mm, rot_deg = _errors(pose, true_pose)
    assert trans_mm < 0.5 and rot_deg < 0.02, (trans_mm, rot_deg)
    assert bool(metrics["odometry_ok"]) and float(metrics["matched"]) > 0.6 and float(metrics["rms"]) < 1e-3


@pytest.mark.slow
def test_a_view_of_one_wall_keeps_the_prior_along_the_wall():
    odo = make_odometry(_cfg(), CAMERA)
    ref_pose = _looking([2.0, 2.0, 1.25], [2.0, 0.0, 1.25])  # facing the y = 0 wall, nothing else in view
    assert np.all(np.abs(box_room_depth(ref_pose, odo.pixel_index) - 2.0) < 0.6)
    true_pose = ref_pose @ _pose([0.0, 0.0, 0.0], [0.0, 0.0, 0.05])
    slide = np.array([0.01, 0.0, 0.0])  # world x: along the wall
    prior = true_pose.copy()
    prior[:3, 3] += slide + np.array([0.0, -0.008, 0.0])  # and 8 mm toward the wall, which the view fixes
    pose, _ = _aligned(odo, ref_pose, true_pose, prior)
    np.testing.assert_allclose(pose[:3, 3] - true_pose[:3, 3], slide, atol=5e-4)


@pytest.mark.slow
def test_a_correction_far_beyond_the_prior_is_refused():
    # the prior 6 cm off (6 prior stds): ICP would find the motion, but a correction that long is taken for a wrong minimum
    ref_pose = _looking([0.9, 0.7, 1.5], [3.5, 2.6, 0.3])
    true_pose = ref_pose @ _pose([0.0, 0.0, 0.0], [0.06, 0.0, 0.0])
    pose, metrics = _aligned(make_odometry(_cfg(), CAMERA), ref_pose, true_pose, ref_pose)
    np.testing.assert_allclose(pose, ref_pose, atol=1e-5)
    assert not bool(metrics["odometry_ok"])
    pose, metrics = _aligned(make_odometry(_cfg(icp_max_correction=10.0), CAMERA), ref_pose, true_pose, ref_pose)
    assert _errors(pose, true_pose)[0] < 3.0 and bool(metrics["odometry_ok"])


def test_without_enough_pairs_the_prior_is_kept():
    odo = make_odometry(_cfg(icp_min_matches=10**6), CAMERA)
    ref_pose = _looking([0.9, 0.7, 1.5], [3.5, 2.6, 0.3])
    prior = ref_pose @ _pose([0.01, 0.0, 0.0], [0.01, 0.0, 0.0])
    pose, metrics = _aligned(odo, ref_pose, ref_pose, prior)
    np.testing.assert_allclose(pose, prior, atol=1e-5)
    assert not bool(metrics["odometry_ok"])


def test_a_noisy_sequence_drifts_less_than_dead_reckoning():
    # 14 moves of 8 cm / 4 deg through the room, each executed with 5 mm / 0.5 deg of noise, depth noise 3 mm
    camera = CameraModel(128, 96, (80.0, 80.0, 63.5, 47.5))
    odo = make_odometry(_cfg(icp_stride=2), camera)
    track = jax.jit(odo.track)
    rng = np.random.default_rng(3)
    truth, belief, dead = [_looking([1.0, 0.8, 1.4], [3.2, 2.4, 0.5])], [], []
    belief.append(truth[0]), dead.append(truth[0])
    step = _pose([0.0, np.radians(4.0), 0.0], [0.06, 0.0, 0.05])
    def depth_at(pose):
        d = box_room_depth(pose, odo.pixel_index, camera)
        return jnp.asarray((d + rng.normal(0, 0.003, d.shape)).reshape(odo.shape).astype(np.float32))
    ref = OdometryReference(depth=depth_at(truth[0]), pose=jnp.asarray(truth[0], jnp.float32))
    for _ in range(14):
        noise = _pose(rng.normal(0, np.radians(0.5), 3), rng.normal(0, 0.005, 3))
        truth.append(truth[-1] @ step @ noise)
        dead.append(dead[-1] @ step)
        depth = depth_at(truth[-1])
        pose, _ = track(jnp.asarray(belief[-1] @ step, jnp.float32), depth, ref)
        belief.append(np.asarray(pose, np.float64))
        ref = OdometryReference(depth=depth, pose=pose)
    err = lambda poses: np.sqrt(np.mean([np.sum((p[:3, 3] - t[:3, 3]) ** 2) for p, t in zip(poses, truth)]))  # noqa: E731
    assert np.all(ROOM[0] < truth[-1][:3, 3]) and np.all(truth[-1][:3, 3] < ROOM[1])
    assert err(belief) < 0.1 * err(dead) and err(belief) < 0.002, (err(belief), err(dead))


def test_icp_config_errors_name_the_field():
    from narutojax.tracking import tracker as tracking

    cam = C.debug().camera
    with pytest.raises(ValueError, match="tracking.frontend"):
        tracking.check_tracking(dataclasses.replace(C.TrackingConfig(), frontend="lidar"), cam)
    with pytest.raises(ValueError, match="tracking.backend"):
        tracking.check_tracking(dataclasses.replace(C.TrackingConfig(), backend="slam"), cam)
    with pytest.raises(ValueError, match="both 'none'"):
        tracking.check_tracking(dataclasses.replace(C.TrackingConfig(), frontend="none", backend="none"), cam)
    for name, bad in (("icp_max_dist", 0.0), ("icp_residual_std", float("nan")), ("icp_prior_translation", -1.0), ("icp_iters", 0), ("icp_smooth", -1)):
        with pytest.raises(ValueError, match=f"tracking.{name}"):
            tracking.check_tracking(_cfg(**{name: bad}), cam)
