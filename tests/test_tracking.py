"""Camera tracking (Neural SLAM), actuation / depth noise and trajectory errors."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from narutojax import actuation, geometry
from narutojax import config as C
from narutojax.eval.trajectory_error import align_se3, ate_rmse, relative_pose_error, trajectory_metrics
from narutojax.tracking import tracker as tracking


def _pose(rotvec, t):
    out = np.eye(4)
    out[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    out[:3, 3] = t
    return out


# ----------------------------------------------------------------------------- tangent space


@pytest.mark.parametrize("omega", [(0.0, 0.0, 0.0), (1e-5, -2e-5, 3e-6), (0.3, -0.2, 0.1), (2.0, 1.0, -0.5)])
def test_so3_exp_and_log_match_scipy(omega):
    omega = np.asarray(omega)
    np.testing.assert_allclose(np.asarray(geometry.so3_exp(jnp.asarray(omega))), Rotation.from_rotvec(omega).as_matrix(), atol=2e-6)
    rot = Rotation.from_rotvec(omega).as_matrix()
    np.testing.assert_allclose(np.asarray(geometry.so3_log(jnp.asarray(rot))), omega, atol=2e-5)


@pytest.mark.slow
def test_so3_exp_gradient_at_zero_is_the_hat_map():
    # d/d omega of Exp(omega) v at 0 is -[v]x: the Jacobian of omega x v
    v = jnp.array([0.3, -1.2, 2.0])
    jac = jax.jacobian(lambda w: geometry.so3_exp(w) @ v)(jnp.zeros(3))
    np.testing.assert_allclose(np.asarray(jac), -np.asarray([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]]), atol=1e-6)


def test_tangent_update_against_a_slow_reference():
    rng = np.random.default_rng(0)
    for _ in range(5):
        pose = _pose(rng.normal(size=3), rng.normal(size=3))
        xi = rng.normal(scale=0.2, size=6)
        pivot = rng.normal(size=3)
        ref = np.eye(4)
        ref[:3, :3] = pose[:3, :3] @ Rotation.from_rotvec(xi[:3]).as_matrix()
        ref[:3, 3] = pose[:3, 3] + xi[3:]
        got = np.asarray(geometry.tangent_update(jnp.asarray(pose, jnp.float32), jnp.asarray(xi, jnp.float32)))
        np.testing.assert_allclose(got, ref, atol=2e-5)
        # about a pivot: the same rotation, the centre rotated about the pivot (world rotation R Exp R^T)
        world = pose[:3, :3] @ Rotation.from_rotvec(xi[:3]).as_matrix() @ pose[:3, :3].T
        ref[:3, 3] = pivot + world @ (pose[:3, 3] - pivot) + xi[3:]
        got = np.asarray(geometry.tangent_update(jnp.asarray(pose, jnp.float32), jnp.asarray(xi, jnp.float32), jnp.asarray(pivot, jnp.float32)))
        np.testing.assert_allclose(got, ref, atol=2e-5)
    inv = np.asarray(geometry.pose_inverse(jnp.asarray(pose, jnp.float32)))
    np.testing.assert_allclose(inv, np.linalg.inv(pose), atol=1e-5)


def test_motion_priors():
    a, b, c = _pose([0, 0, 0.1], [0, 0, 0]), _pose([0, 0, 0.2], [0.1, 0, 0]), _pose([0.05, 0, 0.3], [0.2, 0.1, 0])
    est = _pose([0, 0.01, 0.2], [0.11, 0.0, 0.01])
    j = lambda x: jnp.asarray(x, jnp.float32)
    command = np.asarray(tracking.motion_prior("command", j(est), j(a), j(b), j(c)))
    np.testing.assert_allclose(command, est @ np.linalg.inv(b) @ c, atol=1e-5)
    velocity = np.asarray(tracking.motion_prior("velocity", j(b), j(a), j(b), j(c)))
    np.testing.assert_allclose(velocity, b @ np.linalg.inv(a) @ b, atol=1e-5)
    with pytest.raises(ValueError, match="tracking.motion_prior"):
        tracking.motion_prior("psychic", j(a), j(a), j(a), j(a))


# ----------------------------------------------------------------------------- noise


def test_actuation_noise_comes_from_the_key():
    noise = C.NoiseConfig(translation_std=0.01, rotation_std_deg=1.0)
    true_pose, belief = jnp.asarray(_pose([0, 0, 0.5], [1, 2, 1]), jnp.float32), jnp.asarray(_pose([0, 0, 0.4], [1.1, 2, 1]), jnp.float32)
    commanded = jnp.asarray(_pose([0, 0, 0.5], [1.15, 2.05, 1]), jnp.float32)
    key = jax.random.PRNGKey(3)
    a = actuation.executed_move(key, true_pose, belief, commanded, noise)
    b = actuation.executed_move(key, true_pose, belief, commanded, noise)
    c = actuation.executed_move(jax.random.PRNGKey(4), true_pose, belief, commanded, noise)
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert not np.array_equal(np.asarray(a), np.asarray(c))
    exact = actuation.executed_move(key, true_pose, belief, commanded, C.NoiseConfig())
    np.testing.assert_allclose(np.asarray(exact), np.asarray(true_pose @ geometry.pose_inverse(belief) @ commanded), atol=1e-6)
    # a step that commands nothing executes exactly, noise or not
    np.testing.assert_array_equal(np.asarray(actuation.executed_move(key, true_pose, belief, belief, noise)), np.asarray(true_pose))
    # the statistics: per-axis stds as configured
    draws = np.asarray(jax.vmap(lambda k: actuation.move_noise(k, noise))(jax.random.split(key, 4000)))
    np.testing.assert_allclose(draws[:, :3].std(axis=0), np.radians(1.0), rtol=0.08)
    np.testing.assert_allclose(draws[:, 3:].std(axis=0), 0.01, rtol=0.08)


def test_actuation_noise_proportional_to_the_commanded_move():
    noise = C.NoiseConfig(translation_std=0.002, rotation_std_deg=0.2, translation_std_per_m=0.05, rotation_std_per_deg=0.1)
    move = _pose([0.0, 0.0, np.radians(10.0)], [0.1, 0.0, 0.0])  # 10 cm and 10 deg
    rotation, translation = actuation.move_std(noise, jnp.asarray(move, jnp.float32))
    # by hand: added in variance, 5 mm for 10 cm and 1 deg for 10 deg beside the per-step terms
    assert float(translation) == pytest.approx(np.hypot(0.002, 0.005), rel=1e-5)
    assert float(rotation) == pytest.approx(np.radians(np.hypot(0.2, 1.0)), rel=1e-4)
    key = jax.random.PRNGKey(5)
    draws = np.asarray(jax.vmap(lambda k: actuation.move_noise(k, noise, jnp.asarray(move, jnp.float32)))(jax.random.split(key, 4000)))
    np.testing.assert_allclose(draws[:, 3:].std(axis=0), np.hypot(0.002, 0.005), rtol=0.08)
    np.testing.assert_allclose(draws[:, :3].std(axis=0), np.radians(np.hypot(0.2, 1.0)), rtol=0.08)
    # a move twice as long slips more; a Stay still executes exactly
    longer = actuation.move_std(noise, jnp.asarray(_pose([0, 0, 0], [0.2, 0, 0]), jnp.float32))[1]
    assert float(longer) == pytest.approx(np.hypot(0.002, 0.01), rel=1e-5)
    pose = jnp.asarray(_pose([0, 0, 0.3], [1, 2, 1]), jnp.float32)
    np.testing.assert_array_equal(np.asarray(actuation.executed_move(key, pose, pose, pose, noise)), np.asarray(pose))
    assert noise.moves and C.NoiseConfig(translation_std_per_m=0.01).moves and not C.NoiseConfig().moves


def test_the_odometry_prior_follows_the_noise_model_unless_set():
    from narutojax.tracking.odometry import PRIOR_FLOOR_DEG, PRIOR_FLOOR_M, prior_std

    move = jnp.asarray(_pose([0.0, 0.0, np.radians(10.0)], [0.1, 0.0, 0.0]), jnp.float32)
    auto = C.TrackingConfig()
    assert prior_std(auto) == (pytest.approx(np.radians(PRIOR_FLOOR_DEG)), PRIOR_FLOOR_M)  # no noise: the floor
    noise = C.NoiseConfig(translation_std=0.01, rotation_std_deg=1.0, translation_std_per_m=0.05)
    rotation, translation = prior_std(auto, noise, move)
    assert float(translation) == pytest.approx(np.hypot(PRIOR_FLOOR_M, np.hypot(0.01, 0.005)), rel=1e-5)
    assert float(rotation) == pytest.approx(np.radians(np.hypot(PRIOR_FLOOR_DEG, 1.0)), rel=1e-4)
    # set explicitly, a prior std is the user's, noise or not (here: translation set, rotation from the model)
    mixed = dataclasses.replace(auto, icp_prior_translation=0.03)
    rotation, translation = prior_std(mixed, noise, move)
    assert translation == 0.03 and float(rotation) == pytest.approx(np.radians(np.hypot(PRIOR_FLOOR_DEG, 1.0)), rel=1e-4)


@pytest.mark.parametrize("field", ["translation_std", "rotation_std_deg", "depth_std", "depth_std_per_m", "translation_std_per_m", "rotation_std_per_deg"])
@pytest.mark.parametrize("value", [-0.01, float("nan"), float("inf")])
def test_a_bad_std_is_refused_naming_the_field(field, value):
    with pytest.raises(ValueError, match=f"noise.{field}"):
        C.NoiseConfig(**{field: value})
    with pytest.raises(ValueError, match=f"noise.{field}"):
        C.override(C.debug(), [f"noise.{field}={value}"])


def test_depth_noise_alias():
    cfg = C.override(C.debug(), ["camera.depth_noise_std=0.01"])
    assert C.depth_noise(cfg) == (0.01, 0.0)
    cfg = C.override(C.debug(), ["noise.depth_std=0.005", "noise.depth_std_per_m=0.002"])
    assert C.depth_noise(cfg) == (0.005, 0.002)
    with pytest.raises(ValueError, match="camera.depth_noise_std.*noise.depth_std.*both set"):
        C.override(C.debug(), ["camera.depth_noise_std=0.01", "noise.depth_std=0.005"])
    with pytest.raises(ValueError, match="camera.depth_noise_std"):
        C.override(C.debug(), ["camera.depth_noise_std=-1"])


@pytest.mark.slow
def test_depth_noise_is_drawn_from_the_seed_and_grows_with_depth():
    from narutojax import scenes
    from narutojax.sim import Sensor

    cfg = C.debug()
    scene = scenes.load(cfg.scene.spec, cfg.scene)
    clean = Sensor(scene, cfg.camera)
    noisy = Sensor(scene, cfg.camera, depth_noise=(0.0, 0.02))
    pose = np.asarray(geometry.look_at(np.asarray(scene.bound).mean(axis=1), np.asarray(scene.bound).mean(axis=1) + np.array([1.0, 0.0, 0.0])))
    pixels = np.arange(0, clean.width * clean.height, 3)
    _, d0 = clean.render_pixels(pose, pixels)
    _, d1 = noisy.render_pixels(pose, pixels, noise_seed=[1, 2])
    _, d2 = noisy.render_pixels(pose, pixels, noise_seed=[1, 2])
    np.testing.assert_array_equal(d1, d2)
    hit = d0 > 0
    ratio = np.std((d1 - d0)[hit] / d0[hit])
    assert ratio == pytest.approx(0.02, rel=0.15)


# ----------------------------------------------------------------------------- trajectory errors


def test_trajectory_errors_against_known_offsets():
    rng = np.random.default_rng(1)
    gt = np.stack([_pose(rng.normal(scale=0.5, size=3), rng.normal(size=3)) for _ in range(20)])
    shifted = gt.copy()
    shifted[:, :3, 3] += np.array([0.03, 0.0, -0.04])  # a constant 5 cm offset
    assert ate_rmse(shifted, gt) == pytest.approx(0.05, rel=1e-9)
    assert ate_rmse(shifted, gt, align=True) == pytest.approx(0.0, abs=1e-9)
    rpe_t, rpe_r = relative_pose_error(gt, gt)
    assert rpe_t == pytest.approx(0.0, abs=1e-9) and rpe_r == pytest.approx(0.0, abs=1e-6)
    # a rigid motion of the whole estimate: aligned away exactly, RPE unchanged
    motion = _pose([0.1, -0.2, 0.3], [1.0, -2.0, 0.5])
    moved = np.einsum("ij,tjk->tik", motion, gt)
    rot, t = align_se3(moved[:, :3, 3], gt[:, :3, 3])
    np.testing.assert_allclose(rot, motion[:3, :3].T, atol=1e-9)
    metrics = trajectory_metrics(moved, gt)
    assert metrics["ate_rmse_aligned_cm"] == pytest.approx(0.0, abs=1e-6) and metrics["ate_rmse_cm"] > 10
    assert metrics["rpe_trans_cm"] == pytest.approx(0.0, abs=1e-6)


def test_tracking_config_errors_name_the_field():
    cam = C.debug().camera
    with pytest.raises(ValueError, match="tracking.n_pixels"):
        tracking.check_tracking(dataclasses.replace(C.TrackingConfig(), n_pixels=4096, pool_pixels=2048), cam)
    with pytest.raises(ValueError, match="tracking.border"):
        tracking.check_tracking(dataclasses.replace(C.TrackingConfig(), border=1000), cam)
    with pytest.raises(ValueError, match="tracking.motion_prior"):
        tracking.check_tracking(dataclasses.replace(C.TrackingConfig(), motion_prior="magic"), cam)



def test_tracking_summary_reports_untracked_frames_and_the_usable_share():
    from narutojax.run_parts import tracking_summary

    # step 1's pose is known (its share is left out); steps 3 and 4 kept the prior
    records = {"track_usable": np.array([1.0, 0.5, 0.9, 0.7]), "track_kept": np.array([False, False, True, True])}
    out = tracking_summary(C.override(C.debug(), ["tracking.enabled=true"]), records)
    assert out == {"tracking": True, "tracking_usable_share": pytest.approx(0.7), "tracking_untracked_frames": 2}
    off = tracking_summary(C.debug(), {"track_usable": np.zeros(3), "track_kept": np.zeros(3, bool)})
    assert off == {"tracking": False, "tracking_usable_share": None, "tracking_untracked_frames": 0}


def test_refined_keyframe_poses_land_on_the_frames_they_were_taken_at():
    from narutojax.run_parts import with_refined_keyframes

    poses = np.repeat(np.eye(4, dtype=np.float32)[None], 12, axis=0)
    keyframes = np.repeat(np.eye(4, dtype=np.float32)[None], 3, axis=0)
    keyframes[:, 0, 3] = [10.0, 11.0, 12.0]
    out = with_refined_keyframes(poses, keyframes, keyframe_every=5)
    # keyframe 0 is the start; keyframe r the frame of step 5 r, taken at pose 5 r - 1 (before the step's move)
    assert [i for i in range(12) if out[i, 0, 3] != 0] == [0, 4, 9]
    np.testing.assert_array_equal(out[[0, 4, 9], 0, 3], [10.0, 11.0, 12.0])


@pytest.mark.integration
def test_bundle_adjustment_pulls_a_perturbed_keyframe_back_in_an_active_run():
    from narutojax import scenes
    from narutojax.ground_truth import start_pose
    from narutojax.loop import make_loop
    from narutojax.sim import Sensor

    cfg = C.override(C.debug(), ["mapping.bundle_adjust=true", "loop.steps=60", "mapping.map_iters=10"])
    scene = scenes.load(cfg.scene.spec, cfg.scene)
    sensor = Sensor(scene, cfg.camera)
    loop = make_loop(cfg, sensor)
    first = start_pose(sensor, 0, cfg.loop, cfg.planning.agent_radius)
    state, _ = loop.init(jax.random.PRNGKey(0), jnp.asarray(first))
    state, records = loop.run_chunk(state, 20)
    true = np.concatenate([first[None], np.asarray(records.gt_pose)])  # keyframe 2: the frame of step 10, at pose 9
    keyframe = lambda s: np.asarray(s.mapper.keyframes.poses)[2, :3, 3]
    poses = np.array(state.mapper.keyframes.poses)
    offset = np.array([0.02, -0.01, 0.01])  # 2.4 cm
    poses[2, :3, 3] += offset
    perturbed = state.replace(mapper=state.mapper.replace(keyframes=state.mapper.keyframes.replace(poses=jnp.asarray(poses))))
    control = state
    for _ in range(2):  # eight map updates
        control, _ = loop.run_chunk(control, 20)
        perturbed, after_records = loop.run_chunk(perturbed, 20)
    sensor.close()
    # the perturbed keyframe is pulled back to where the unperturbed run's bundle adjustment has it (on the
    # debug map that itself lies 1-3 cm off the truth: with true poses BA can only move them off)
    assert np.linalg.norm(keyframe(perturbed) - keyframe(control)) < 0.4 * np.linalg.norm(offset)
    assert np.linalg.norm(keyframe(perturbed) - true[9, :3, 3]) < np.linalg.norm(keyframe(control) - true[9, :3, 3]) + 0.008
    # the agent goes on from the refined pose: on a map step the pose its frame was taken at is the update's
    # refinement of the commanded one; between map steps it is the commanded pose itself
    mapped = np.asarray(after_records.mapped)
    moved = np.abs(np.asarray(after_records.tracked_pose)[1:] - np.asarray(after_records.pose)[:-1]).max(axis=(1, 2))
    assert mapped.sum() == 4 and np.all(moved[mapped[1:]] > 1e-5) and np.all(moved[~mapped[1:]] == 0)


def test_gauss_newton_residuals_square_to_the_tracking_loss():
    from narutojax.mapping.render import Rendered

    rng = np.random.default_rng(0)
    n, m = 16, 12
    z = jnp.asarray(np.sort(rng.uniform(0.1, 3.0, (n, m)), axis=1), jnp.float32)
    depth = jnp.asarray(np.where(rng.uniform(size=n) < 0.8, rng.uniform(0.5, 2.5, n), 0.0), jnp.float32)
    fields = {f.name: None for f in dataclasses.fields(Rendered)}
    fields.update(rgb=jnp.asarray(rng.uniform(size=(n, 3)), jnp.float32), depth=jnp.asarray(rng.uniform(0.5, 2.5, n), jnp.float32), z=z, sdf=jnp.asarray(rng.normal(size=(n, m)), jnp.float32))
    rendered = Rendered(**fields)
    cfg = C.TrackingConfig()
    rgb = jnp.asarray(rng.uniform(size=(n, 3)), jnp.float32)
    r = tracking.tracking_residuals(cfg, 0.1, rendered, rgb, depth)
    np.testing.assert_allclose(float(jnp.sum(r**2)), float(tracking.tracking_loss(cfg, 0.1, rendered, rgb, depth)), rtol=1e-5)


# ----------------------------------------------------------------------------- the loop with tracking and noise


def slam_debug(steps: int = 10) -> C.Config:
    cfg = C.debug()
    cfg = dataclasses.replace(cfg, loop=dataclasses.replace(cfg.loop, steps=steps, chunk=5, checkpoint_every=5, eval_points=3000))
    # the default tracker (ICP odometry with its keyframe bank, which rides in the checkpoints)
    sets = ["tracking.enabled=true", "noise.translation_std=0.005", "noise.rotation_std_deg=0.5", "noise.depth_std=0.005"]
    return C.override(cfg, sets)


@pytest.mark.integration
def test_slam_run_resumes_bit_exactly_and_reports_pose_errors(tmp_path):
    import json

    from narutojax.runner import run

    full = run(slam_debug(), tmp_path / "full", progress=False)
    first = run(slam_debug(), tmp_path / "resumed", progress=False, stop_after=5)
    assert first.metrics["interrupted"]
    resumed = run(slam_debug(), tmp_path / "resumed", resume=True, progress=False)
    np.testing.assert_array_equal(resumed.poses, full.poses)
    np.testing.assert_array_equal(resumed.gt_poses, full.gt_poses)
    for name in full.records:
        np.testing.assert_array_equal(resumed.records[name], full.records[name], err_msg=name)
    metrics = json.loads((tmp_path / "full" / "metrics.json").read_text())
    # the noise moved the true path away from the agent's belief, and the errors are reported
    assert not np.allclose(full.poses, full.gt_poses)
    assert metrics["ate_rmse_cm"] > 0 and metrics["ate_rmse_aligned_cm"] <= metrics["ate_rmse_cm"] + 1e-9
    assert metrics["rpe_trans_cm"] > 0 and metrics["tracking"] is True and metrics["gt_collisions"] == 0
    np.testing.assert_allclose(full.poses[0], full.gt_poses[0])  # the first pose is known
    from narutojax import trajectories

    np.testing.assert_allclose(trajectories.read_poses(tmp_path / "full" / "trajectory_gt.txt"), full.gt_poses, atol=1e-5)
    np.testing.assert_allclose(trajectories.read_poses(tmp_path / "full" / "trajectory_est.txt"), full.poses, atol=1e-5)
    timing = json.loads((tmp_path / "full" / "timing.json").read_text())
    assert timing["tracking_ms_per_frame"] > 0 and timing["tracking_frames"] == 10 and timing["sim_frames"] == 1 + 10 // 5
