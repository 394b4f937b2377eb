"""The odometry's keyframe bank (frame-to-keyframe ICP) against slow references on an analytic box room."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from narutojax import config as C
from narutojax import geometry
from narutojax.tracking import tracker as tracking
from narutojax.tracking.keyframe_bank import OVERLAP_STRIDE, empty_bank, overlap, store, world_system
from narutojax.tracking.odometry import OdometryReference, make_odometry
from tests.box_room import CAMERA, box_room_depth, looking, pose

CORNER = looking([0.9, 0.7, 1.5], [3.5, 2.6, 0.3])  # a corner with the obstacle: every direction is fixed


def _cfg(**fields):
    return dataclasses.replace(C.TrackingConfig(), **{"frontend": "icp", "icp_stride": 1, "icp_keyframes": 4, **fields})


def _grid(odo, c2w):
    return jnp.asarray(box_room_depth(c2w, odo.pixel_index).reshape(odo.shape))


def _errors(estimate, truth):
    rel = np.linalg.inv(truth) @ estimate
    return 1000 * np.linalg.norm(estimate[:3, 3] - truth[:3, 3]), np.degrees(np.linalg.norm(Rotation.from_matrix(rel[:3, :3]).as_rotvec()))


def test_a_full_bank_with_replacement_gives_the_most_redundant_slot_to_a_novel_frame():
    from narutojax.tracking.keyframe_bank import pose_distance, redundant_slot

    depth = jnp.ones((3, 4), jnp.float32)
    start = jnp.asarray(CORNER, jnp.float32)
    places = [start, start.at[:3, 3].add(jnp.asarray([2.0, 0.0, 0.0])), start.at[:3, 3].add(jnp.asarray([0.5, 0.0, 0.0])), start.at[:3, 3].add(jnp.asarray([2.4, 0.0, 0.0]))]
    bank = empty_bank(4, (3, 4))
    for k, place in enumerate(places):
        bank = store(bank, (k + 1) * depth, place, jnp.bool_(True), 0.3, 20.0, replace=True)
    assert bank.used.all() and bank.order.tolist() == [0, 1, 2, 3] and int(bank.stored) == 4
    # by hand: slots 1 and 3 are 0.4 m apart, the closest pair without slot 0; slot 1 is the first of them
    d = np.asarray(pose_distance(bank.pose, bank.pose, 0.3, 20.0))
    assert d[1, 3] == pytest.approx(0.4 / 0.3, rel=1e-5) and int(redundant_slot(bank, 0.3, 20.0)) == 1
    novel = start.at[:3, 3].add(jnp.asarray([0.0, 3.0, 0.0]))
    bank = store(bank, 9 * depth, novel, jnp.bool_(True), 0.3, 20.0, replace=True)
    assert np.allclose(bank.pose[1], novel) and float(bank.depth[1, 0, 0]) == 9.0 and bank.order.tolist() == [0, 4, 2, 3]
    assert np.allclose(bank.pose[0], start)  # the first keyframe, the known start, is never given up
    # without replacement the full bank keeps what it has
    kept = store(bank, depth, start.at[:3, 3].add(jnp.asarray([0.0, -3.0, 0.0])), jnp.bool_(True), 0.3, 20.0)
    np.testing.assert_array_equal(np.asarray(kept.pose), np.asarray(bank.pose))


def test_store_keeps_novel_tracked_frames_in_order_until_full():
    bank = empty_bank(2, (3, 4))
    depth = jnp.ones((3, 4), jnp.float32)
    first = jnp.asarray(CORNER, jnp.float32)
    bank = store(bank, depth, first, jnp.bool_(True), 0.3, 20.0)
    assert bank.used.tolist() == [True, False] and np.allclose(bank.pose[0], first)
    near = first.at[:3, 3].add(jnp.asarray([0.1, 0.0, 0.0]))  # 10 cm away, same heading: not novel
    assert store(bank, depth, near, jnp.bool_(True), 0.3, 20.0).used.tolist() == [True, False]
    turned = jnp.asarray(CORNER @ pose([0.0, np.radians(30.0), 0.0], [0.0, 0.0, 0.0]), jnp.float32)  # same place, 30 deg turned: novel
    assert store(bank, depth, turned, jnp.bool_(False), 0.3, 20.0).used.tolist() == [True, False]  # not tracked: not stored
    bank = store(bank, 2 * depth, turned, jnp.bool_(True), 0.3, 20.0)
    assert bank.used.tolist() == [True, True] and np.allclose(bank.pose[1], turned) and float(bank.depth[1, 0, 0]) == 2.0
    far = first.at[:3, 3].add(jnp.asarray([1.0, 0.0, 0.0]))
    full = store(bank, 3 * depth, far, jnp.bool_(True), 0.3, 20.0)  # a full bank keeps its (older, less drifted) keyframes
    for a, b in zip(jax.tree_util.tree_leaves(full), jax.tree_util.tree_leaves(bank)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.slow
def test_overlap_matches_a_per_point_loop():
    odo = make_odometry(_cfg(), CAMERA)
    h, w = odo.shape
    fx, fy, cx, cy = CAMERA.intrinsics
    frame_pose = CORNER @ pose([0.05, -0.2, 0.03], [0.3, 0.1, 0.0])
    depth = np.array(_grid(odo, frame_pose))
    depth[5:9, 10:20] = 0.0  # no returns there
    key_poses = [CORNER, frame_pose, looking([3.0, 2.0, 1.5], [0.5, 0.5, 1.0])]  # partly, fully and not overlapping
    key_depths = [np.asarray(_grid(odo, p)) for p in key_poses]
    bank = empty_bank(4, odo.shape)
    for d, p in zip(key_depths, key_poses):
        bank = store(bank, jnp.asarray(d), jnp.asarray(p, jnp.float32), jnp.bool_(True), 0.0, 0.0)
    points = np.asarray(odo.dirs) * depth[..., None]
    shares = np.asarray(overlap(bank, jnp.asarray(frame_pose, jnp.float32), jnp.asarray(points), jnp.asarray(depth > 0), (fx, fy, cx, cy), 0.05))
    expected = []
    for d_key, p_key in zip(key_depths, key_poses):
        seen = total = 0
        for i in range(OVERLAP_STRIDE // 2, h, OVERLAP_STRIDE):
            for j in range(OVERLAP_STRIDE // 2, w, OVERLAP_STRIDE):
                if depth[i, j] <= 0:
                    continue
                total += 1
                q = np.linalg.inv(p_key) @ frame_pose @ np.append(points[i, j], 1.0)
                if q[2] <= 1e-3:
                    continue
                col, row = int(np.round(fx * q[0] / q[2] + cx)), int(np.round(fy * q[1] / q[2] + cy))
                if 0 <= col < w and 0 <= row < h and d_key[row, col] > 0 and abs(d_key[row, col] - q[2]) <= 0.05:
                    seen += 1
        expected.append(seen / total)
    np.testing.assert_allclose(shares[:3], expected, atol=1e-6)
    assert shares[1] == pytest.approx(1.0) and 0.1 < shares[0] < 0.9 and shares[2] < 0.05 and shares[3] == -1.0


def test_world_system_is_the_reference_system_in_world_terms():
    rng = np.random.default_rng(1)
    frame_pose = CORNER
    ref_pose = CORNER @ pose([0.1, -0.3, 0.2], [0.4, -0.2, 0.1])
    hess_ref = rng.normal(size=(6, 6))
    hess_ref = jnp.asarray(hess_ref @ hess_ref.T, jnp.float32)
    grad_ref = jnp.asarray(rng.normal(size=6), jnp.float32)
    seen = []

    def system(rel):
        seen.append(rel)
        return hess_ref, grad_ref, jnp.float32(2.0), jnp.int32(7)

    hess, grad, cost, n = world_system(system, jnp.asarray(frame_pose, jnp.float32), jnp.asarray(ref_pose, jnp.float32))
    np.testing.assert_allclose(np.asarray(seen[0]), np.linalg.inv(ref_pose) @ frame_pose, atol=1e-5)
    # a world step (omega, dt) moves rel = inv(ref) pose as the reference step (omega, R_ref^T dt) does
    delta = np.array([0.01, -0.02, 0.015, 0.03, 0.01, -0.02])
    moved = np.linalg.inv(ref_pose) @ np.asarray(geometry.tangent_update(jnp.asarray(frame_pose, jnp.float32), jnp.asarray(delta, jnp.float32)))
    ref_delta = np.concatenate([delta[:3], ref_pose[:3, :3].T @ delta[3:]])
    np.testing.assert_allclose(moved, np.asarray(geometry.tangent_update(seen[0], jnp.asarray(ref_delta, jnp.float32))), atol=1e-5)
    a = np.eye(6)
    a[3:, 3:] = ref_pose[:3, :3].T
    np.testing.assert_allclose(np.asarray(hess), a.T @ np.asarray(hess_ref) @ a, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(np.asarray(grad), a.T @ np.asarray(grad_ref), rtol=1e-4, atol=1e-5)
    assert float(cost) == 2.0 and int(n) == 7


@pytest.mark.integration
def test_keyframes_from_before_the_drift_pull_the_estimate_back():
    # the previous frame's estimate drifted by 12 mm / 0.6 deg; three keyframes stored at their true poses see the same corner
    previous_truth = CORNER
    truth = previous_truth @ pose([0.02, 0.04, -0.01], [0.04, 0.02, 0.05])
    drift = pose([0.004, -0.008, 0.005], [0.008, -0.006, 0.006])
    previous_estimate = previous_truth @ drift
    prior = previous_estimate @ np.linalg.inv(previous_truth) @ truth
    keyframe_poses = [previous_truth @ pose([0.0, 0.0, 0.0], offset) for offset in ([0.0, 0.0, 0.0], [0.03, 0.0, 0.0], [0.0, 0.03, 0.0])]
    errors = {}
    for slots in (0, 4):
        odo = make_odometry(_cfg(icp_keyframes=slots, icp_keyframe_translation=0.02), CAMERA)
        reference = odo.blank_reference()
        for key_pose in keyframe_poses:
            reference = odo.next_reference(reference, _grid(odo, key_pose), jnp.asarray(key_pose, jnp.float32), True)
        reference = odo.next_reference(reference, _grid(odo, previous_truth), jnp.asarray(previous_estimate, jnp.float32), False)  # the drifted previous frame
        assert reference.keyframes is None or reference.keyframes.used.tolist() == [True, True, True, False]
        estimate, metrics = jax.jit(odo.track)(jnp.asarray(prior, jnp.float32), _grid(odo, truth), reference)
        errors[slots] = _errors(np.asarray(estimate, np.float64), truth)
        assert bool(metrics["odometry_ok"])
        if slots:
            assert int(metrics["keyframes_aligned"]) == 3
    drift_mm, drift_deg = _errors(previous_estimate, previous_truth)
    assert errors[0][0] > 0.7 * drift_mm and errors[0][1] > 0.7 * drift_deg  # frame to frame: the drift stays
    # the previous frame and three keyframes weigh alike: about a quarter of the drift is left
    assert errors[4][0] < 0.4 * drift_mm and errors[4][1] < 0.4 * drift_deg, (errors, drift_mm, drift_deg)


@pytest.mark.slow
def test_a_bank_without_overlap_changes_nothing_but_the_reference():
    odo0, odo = make_odometry(_cfg(icp_keyframes=0), CAMERA), make_odometry(_cfg(), CAMERA)
    far_view = looking([3.0, 2.0, 1.5], [0.5, 0.5, 1.0])  # the keyframe looks the other way
    truth = CORNER @ pose([0.02, 0.04, -0.01], [0.04, 0.02, 0.05])
    prior = truth @ pose([0.005, -0.004, 0.003], [0.006, -0.004, 0.005])
    ref0 = OdometryReference(depth=_grid(odo, CORNER), pose=jnp.asarray(CORNER, jnp.float32))
    ref = odo.next_reference(odo.next_reference(odo.blank_reference(), _grid(odo, far_view), jnp.asarray(far_view, jnp.float32), True), ref0.depth, ref0.pose, True)
    assert ref.keyframes.used.tolist() == [True, True, False, False]
    plain, _ = jax.jit(odo0.track)(jnp.asarray(prior, jnp.float32), _grid(odo, truth), ref0)
    banked, metrics = jax.jit(odo.track)(jnp.asarray(prior, jnp.float32), _grid(odo, truth), ref)
    assert int(metrics["keyframes_aligned"]) == 1  # the corner keyframe (the previous frame itself), not the far one
    assert _errors(np.asarray(banked, np.float64), truth)[0] < 0.5 and _errors(np.asarray(plain, np.float64), truth)[0] < 0.5


def test_keyframe_config_errors_name_the_field():
    cam = C.debug().camera
    for name, bad in (("icp_keyframes", -1), ("icp_keyframe_refs", 0), ("icp_keyframe_iters", 0), ("icp_keyframe_min_overlap", float("nan")), ("icp_keyframe_translation", -0.1)):
        with pytest.raises(ValueError, match=f"tracking.{name}"):
            tracking.check_tracking(_cfg(**{name: bad}), cam)
