"""Tracking against a converged map (issue 16's oracle): the optimisers, the objectives, the pixel
gates and bundle adjustment."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_tracking import _pose

from narutojax import config as C
from narutojax import geometry
from narutojax.tracking import tracker as tracking

pytestmark = pytest.mark.xdist_group("oracle")  # one worker builds the converged map (about 40 s of map iterations), not both

COSLAM = dataclasses.replace(C.TrackingConfig(), frontend="none", backend="map")  # the map tracker alone, as Co-SLAM's

# ----------------------------------------------------------------------------- oracle: a converged map


@pytest.fixture(scope="module")
def converged(converged_state):
    """A map of procedural:room:1 converged on 6 nearby frames (debug mapper, 2^14 table, camera
    downsample 5, 400 iterations), with the scene's sensor and the frames' true poses."""
    mapper, state, sensor, camera, poses, _ = converged_state
    return mapper, state.params, sensor, camera, poses


@pytest.fixture(scope="module")
def converged_state():
    """``converged`` with the whole mapper state and the last frame: (mapper, state, sensor, camera, poses, frame)."""
    from narutojax import scenes
    from narutojax.mapping.frame import MISS_DEPTH, Frame
    from narutojax.mapping.mapper import make_mapper
    from narutojax.sim import Sensor
    from narutojax.sim.free_space import sample_free_points

    cfg = C.debug()
    camera = dataclasses.replace(cfg.camera, downsample=5)
    mapping = dataclasses.replace(cfg.mapping, log2_table_size=14, keyframe_pixel_ratio=0.25, n_rays=1024, min_current_rays=64)
    scene = scenes.load(cfg.scene.spec, cfg.scene)
    sensor = Sensor(scene, camera)
    centre = sample_free_points(sensor, 1, seed=3, clearance=0.5)[0]
    base = np.asarray(geometry.look_at(centre, centre + np.array([1.0, 0.3, -0.3])))
    rng = np.random.default_rng(0)
    poses = []
    for _ in range(6):
        pose = base.copy()
        pose[:3, :3] = base[:3, :3] @ Rotation.from_rotvec(rng.normal(0, 0.06, 3)).as_matrix()
        pose[:3, 3] += rng.normal(0, 0.05, 3)
        poses.append(pose.astype(np.float32))
    mapper = make_mapper(mapping, camera, scene.bound, capacity=len(poses))
    state = mapper.init(jax.random.PRNGKey(0))
    n_total = mapper.camera.width * mapper.camera.height
    for k, pose in enumerate(poses):
        index = np.sort(np.random.default_rng(k).choice(n_total, mapper.n_pixels, replace=False)).astype(np.int32)
        rgb, depth = sensor.render_pixels(pose, index, miss_depth=MISS_DEPTH)
        frame = Frame(c2w=jnp.asarray(pose), pixel_index=jnp.asarray(index), rgb=jnp.asarray(rgb), depth=jnp.asarray(depth))
        state = mapper.add_keyframe(state, frame)
    state, _ = mapper.update(state, jax.random.PRNGKey(1), frame, 400)
    yield mapper, state, sensor, camera, poses, frame
    sensor.close()


def _track_errors(converged, iters, shift, angle_deg, cases, **overrides):
    """Track frames at the true poses of ``cases`` from priors perturbed by ``shift`` m / ``angle_deg``
    (random directions; a list: one value per case); overrides: TrackingConfig fields.
    -> [(translation error m, rotation error deg, loss at the prior, loss)]."""
    mapper, params, sensor, camera, poses = converged
    tracker = tracking.make_tracker(dataclasses.replace(COSLAM, iters=iters, **overrides), camera, mapper.field, camera.far)
    out = []
    shifts = shift if isinstance(shift, list) else [shift] * len(cases)
    angles = angle_deg if isinstance(angle_deg, list) else [angle_deg] * len(cases)
    for j, shift, angle_deg in zip(cases, shifts, angles):
        key = jax.random.PRNGKey(10 + j)
        stencil = tracker.pixels(key)
        rgb, depth = sensor.render_pixels(poses[j], np.asarray(stencil), miss_depth=-1.0)
        frame = tracker.frame_from(stencil, jnp.asarray(rgb), jnp.asarray(depth))
        g = np.random.default_rng(j)
        axis, direction = g.normal(size=3), g.normal(size=3)
        prior = poses[j].astype(np.float64)
        prior[:3, :3] = prior[:3, :3] @ Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.radians(angle_deg)).as_matrix()
        prior[:3, 3] += shift * direction / np.linalg.norm(direction)
        pose, metrics = tracker.track(params, frame, jnp.asarray(prior, jnp.float32), key)
        pose = np.asarray(pose, np.float64)
        assert bool(metrics["tracked"]) and float(metrics["usable"]) > 0.5
        t_err = float(np.linalg.norm(pose[:3, 3] - poses[j][:3, 3]))
        r_err = float(np.degrees(Rotation.from_matrix(pose[:3, :3].T @ poses[j][:3, :3].astype(np.float64)).magnitude()))
        out.append((t_err, r_err, float(metrics["loss_init"]), float(metrics["loss"])))
    return out


@pytest.mark.integration
def test_adam_tracking_pulls_perturbed_poses_back(converged):
    # Co-SLAM's optimiser (Adam, lr 1e-3), default iterations (10), priors 1 cm / 0.5 deg off: the
    # rotation comes back within 0.25 deg (measured 0.14-0.23), the loss falls 4x or more; the
    # translation moves at most about lr_trans a step (1 mm), so it stays within 1.5 cm (measured 0.1-1.3)
    for t_err, r_err, loss0, loss in _track_errors(converged, 10, 0.01, 0.5, range(4), optimizer="adam"):
        assert r_err < 0.25 and loss < 0.25 * loss0 and t_err < 0.015, (t_err, r_err)


@pytest.mark.integration
def test_gauss_newton_tracking_meets_the_oracle_thresholds(converged):
    # issue 16's oracle with optimizer=gauss_newton: 1 cm / 0.5 deg back within 3 mm / 0.2 deg in the
    # default 10 iterations (measured 0.7-1.4 mm, 0.015-0.024 deg), 3 cm / 2 deg within 1 cm / 0.5 deg
    # in 100 (0.4-1.9 mm over 4 cases; 2 of them here, for time). Adam, the default, does not (test above); Gauss-Newton is not the default
    # because on a young map it follows the map's errors (RESULTS, session 8)
    for t_err, r_err, loss0, loss in _track_errors(converged, COSLAM.iters, 0.01, 0.5, range(4), optimizer="gauss_newton"):
        assert t_err < 0.003 and r_err < 0.2 and loss < loss0, (t_err, r_err)
    for t_err, r_err, _, _ in _track_errors(converged, 100, 0.03, 2.0, (0, 2), optimizer="gauss_newton"):  # cases 1, 3 measured too (1.8, 0.4 mm)
        assert t_err < 0.01 and r_err < 0.5, (t_err, r_err)


@pytest.mark.integration
def test_pixels_the_map_does_not_explain_at_the_prior_are_left_out(converged):
    # a third of the frame's depths 0.4 m too far (space the map never saw): with max_depth_residual
    # they are left out and the tracked pose is as good as on the clean frame; without, it is pulled off
    mapper, params, sensor, camera, poses = converged
    key = jax.random.PRNGKey(3)
    out = {}
    trackers = {t: tracking.make_tracker(dataclasses.replace(COSLAM, optimizer="gauss_newton", max_depth_residual=t), camera, mapper.field, camera.far) for t in (0.0, 0.1)}
    for name, threshold in (("clean", 0.0), ("corrupt", 0.0), ("rejected", 0.1)):
        tracker = trackers[threshold]  # one compiled tracker per threshold
        stencil = tracker.pixels(key)
        rgb, depth = sensor.render_pixels(poses[1], np.asarray(stencil), miss_depth=-1.0)
        frame = tracker.frame_from(stencil, jnp.asarray(rgb), jnp.asarray(depth))
        if name != "clean":
            bad = np.arange(frame.depth.shape[0]) % 3 == 0
            frame = frame.replace(depth=jnp.where(jnp.asarray(bad) & (frame.depth > 0), frame.depth + 0.4, frame.depth))
        prior = poses[1].astype(np.float64).copy()
        prior[:3, 3] += np.array([0.006, -0.006, 0.005])
        pose, metrics = tracker.track(params, frame, jnp.asarray(prior, jnp.float32), key)
        out[name] = (float(np.linalg.norm(np.asarray(pose)[:3, 3] - poses[1][:3, 3])), float(metrics["usable"]))
    assert out["rejected"][1] < 0.72 * out["clean"][1]  # the corrupted third is out
    assert out["rejected"][0] < 0.004 and out["clean"][0] < 0.004 and out["corrupt"][0] > 2 * out["rejected"][0], out


@pytest.mark.integration
def test_pixels_on_surface_the_map_never_observed_are_left_out(converged):
    # a view turned 60 deg away from the keyframes: its pixels whose measured surface point (placed by
    # the prior) still has the initial sigma^2 are left out with max_sigma2, exactly those of a
    # per-pixel reference, and they are a real share of the frame
    mapper, params, sensor, camera, poses = converged
    key = jax.random.PRNGKey(5)
    turned = poses[1].astype(np.float64).copy()
    turned[:3, :3] = turned[:3, :3] @ Rotation.from_rotvec([0.0, np.deg2rad(60.0), 0.0]).as_matrix()
    tracker = tracking.make_tracker(dataclasses.replace(COSLAM, iters=1, max_sigma2=1.0), camera, mapper.field, camera.far)
    stencil = tracker.pixels(key)
    rgb, depth = sensor.render_pixels(turned.astype(np.float32), np.asarray(stencil), miss_depth=-1.0)
    frame = tracker.frame_from(stencil, jnp.asarray(rgb), jnp.asarray(depth))
    _, metrics = tracker.track(params, frame, jnp.asarray(turned, jnp.float32), key)
    kept = float(metrics["usable"]) * tracker.cfg.pool_pixels
    # the reference: each pixel's surface point placed in float64, then one lookup of the map's sigma^2
    from narutojax.mapping.frame import make_camera

    cam = make_camera(camera)
    fx, fy, cx, cy = (float(v) for v in cam.intrinsics)
    index, d = np.asarray(frame.pixel_index), np.asarray(frame.depth, np.float64)
    u, v = index % cam.width, index // cam.width  # pixel centres at integers, camera z forward, z-depth
    rays = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones(len(u))], axis=1)
    points = (rays * d[:, None]) @ turned[:3, :3].T + turned[:3, 3]
    sigma2 = np.asarray(jax.jit(jax.vmap(lambda x: mapper.field.uncertainty(params, x)))(jnp.asarray(points, jnp.float32)))
    with_depth = int(np.sum(d > 0))
    count = int(np.sum((d > 0) & (sigma2 <= 1.0)))
    assert abs(kept - count) <= 2, (kept, count)  # float32 against float64 placement at the threshold
    assert 0.1 * with_depth < kept < 0.9 * with_depth, (kept, with_depth)

@pytest.mark.integration
def test_bundle_adjustment_pulls_a_displaced_keyframe_back(converged_state):
    # keyframe 3 of the converged map stored 1 cm and 0.5 deg off its true pose: map updates with
    # bundle_adjust move it back toward the truth; keyframe 0 stays bit for bit; without it nothing moves
    from narutojax.mapping.mapper import make_mapper

    mapper, state, sensor, camera, poses, frame = converged_state
    off = _pose([0.0, np.deg2rad(0.5), 0.0], [0.0, 0.0, 0.0]) @ poses[3].astype(np.float64)
    off[:3, 3] = poses[3][:3, 3] + np.array([0.006, -0.006, 0.005])
    displaced = state.replace(keyframes=state.keyframes.replace(poses=state.keyframes.poses.at[3].set(jnp.asarray(off, jnp.float32))))
    ba_mapper = make_mapper(dataclasses.replace(mapper.cfg, bundle_adjust=True), camera, mapper.bound, capacity=mapper.capacity)
    adjusted, metrics = ba_mapper.update(displaced, jax.random.PRNGKey(7), frame, 60)
    plain, plain_metrics = mapper.update(displaced, jax.random.PRNGKey(7), frame, 60)
    error = lambda p: float(np.linalg.norm(np.asarray(p)[:3, 3] - poses[3][:3, 3]))
    assert error(off) > 0.009 and error(adjusted.keyframes.poses[3]) < 0.5 * error(off), (error(off), error(adjusted.keyframes.poses[3]))
    np.testing.assert_array_equal(np.asarray(adjusted.keyframes.poses[0]), np.asarray(state.keyframes.poses[0]))
    np.testing.assert_array_equal(np.asarray(plain.keyframes.poses), np.asarray(displaced.keyframes.poses))
    # the current frame is the latest keyframe: one shared correction, reported as the refined pose
    np.testing.assert_array_equal(np.asarray(metrics["frame_c2w"]), np.asarray(adjusted.keyframes.poses[5]))
    assert "frame_c2w" not in plain_metrics and bool(metrics["finite"])


# ----------------------------------------------------------------------------- the surface objective and degeneracy-aware steps


def test_well_constrained_solve_against_numpy():
    rng = np.random.default_rng(0)
    basis, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    lam = np.array([1e-7, 0.02, 0.2, 1.0, 3.0, 10.0])
    units = np.array([3.0, 3.0, 3.0, 1.0, 1.0, 1.0])  # radians against metres: a lever arm of 3 m
    hess = units[:, None] * ((basis * lam) @ basis.T) * units[None, :]
    grad = rng.normal(size=6)
    scale = 1.0 / np.sqrt(np.diag(hess))
    s_lam, s_vec = np.linalg.eigh(hess * scale[:, None] * scale[None, :])
    for degenerate, damping in ((0.01, 0.0), (0.05, 0.3), (1e-3, 0.1)):
        kept = s_lam > degenerate * s_lam.max()
        assert 0 < kept.sum() < 6
        expected = scale * (s_vec @ np.where(kept, (s_vec.T @ (grad * scale)) / (s_lam * (1 + damping)), 0.0))
        got = np.asarray(tracking.well_constrained_solve(jnp.asarray(hess, jnp.float32), jnp.asarray(grad, jnp.float32), damping, degenerate))
        np.testing.assert_allclose(got, expected, rtol=2e-3, atol=2e-3 * np.abs(expected).max())
    # nothing degenerate: the Levenberg-Marquardt step of the whole matrix
    full = np.asarray(tracking.well_constrained_solve(jnp.asarray(hess + np.eye(6), jnp.float32), jnp.asarray(grad, jnp.float32), 0.0, 1e-9))
    np.testing.assert_allclose(full, np.linalg.solve(hess + np.eye(6), grad), rtol=1e-3, atol=1e-4)


@pytest.mark.slow
def test_a_view_of_one_plane_gets_no_step_along_it():
    # points on the plane z = 2 (camera frame = world), the pose 1 cm too far along z: the residual (the
    # points' z minus 2) fixes z, and the turns about x and y; sliding along x / y and turning about z
    # leave it unchanged, so a degeneracy-aware step does not move there (the plain one, with the
    # float32 normal matrix of a rank-3 problem, is arbitrary there)
    rng = np.random.default_rng(1)
    points = jnp.asarray(np.c_[rng.uniform(-1, 1, (200, 2)), np.full(200, 2.0)], jnp.float32)
    pose = jnp.asarray(_pose([0, 0, 0], [0.0, 0.0, 0.01]), jnp.float32)

    def residuals(xi):
        moved = geometry.tangent_update(pose, xi)
        return (points @ moved[:3, :3].T + moved[:3, 3][None, :])[:, 2] - 2.0

    r, jac = residuals(jnp.zeros(6)), jax.jacfwd(residuals)(jnp.zeros(6))
    step = -np.asarray(tracking.well_constrained_solve(jac.T @ jac, jac.T @ r, 0.0, 1e-3))
    np.testing.assert_allclose(step[5], -0.01, atol=1e-5)  # back onto the plane
    np.testing.assert_allclose(step[[2, 3, 4]], 0.0, atol=1e-5)  # no turn about the normal, no slide
    np.testing.assert_allclose(step[:2], 0.0, atol=1e-5)  # the tilt was right already


@pytest.mark.slow
def test_surface_residuals_against_a_per_point_reference():
    from narutojax.mapping.field import make_field

    cfg = C.debug()
    field = make_field(cfg.mapping, np.array([[-1.0, 3.0], [-1.0, 3.0], [-1.0, 2.0]]))
    params = field.init(jax.random.PRNGKey(3))
    rng = np.random.default_rng(2)
    cam_points = rng.uniform(-0.5, 1.5, (40, 3)).astype(np.float32)
    valid = rng.uniform(size=40) < 0.8
    pose = _pose([0.1, -0.2, 0.3], [0.5, 0.7, 0.4]).astype(np.float32)
    huber = 0.002  # below many of the random field's SDF values, so both branches of the weight are used
    got = np.asarray(tracking.surface_residuals(field, params, jnp.asarray(pose), jnp.asarray(cam_points), jnp.asarray(valid), huber))
    expected, sdf_at = [], jax.jit(field.sdf)  # one point at a time, the field's own per-point kernel
    for p, ok in zip(cam_points.astype(np.float64), valid):
        world = pose[:3, :3].astype(np.float64) @ p + pose[:3, 3]
        sdf = float(sdf_at(params, jnp.asarray(world, jnp.float32))) * cfg.mapping.truncation
        weight = 1.0 if abs(sdf) <= huber else huber / abs(sdf)
        expected.append(sdf * np.sqrt(weight) / np.sqrt(valid.sum()) if ok else 0.0)
    expected = np.asarray(expected)
    assert np.sum(np.abs(expected) * np.sqrt(valid.sum()) > huber) > 5  # the Huber branch is exercised
    np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-7)


def test_surface_objective_config_errors_name_the_field():
    cam = C.debug().camera
    with pytest.raises(ValueError, match="tracking.objective"):
        tracking.check_tracking(dataclasses.replace(C.TrackingConfig(), objective="photometric"), cam)
    with pytest.raises(ValueError, match="tracking.huber"):
        tracking.check_tracking(dataclasses.replace(C.TrackingConfig(), huber=0.0), cam)
    with pytest.raises(ValueError, match="tracking.gn_degenerate"):
        tracking.check_tracking(dataclasses.replace(C.TrackingConfig(), gn_degenerate=float("nan")), cam)


@pytest.mark.integration
def test_surface_tracking_meets_the_oracle_thresholds(converged):
    # objective=surface (point-to-SDF) with Gauss-Newton in the default 10 iterations: from 1 cm / 0.5 deg
    # within 3 mm / 0.2 deg (measured 0.8-1.3 mm, 0.02-0.03 deg), and from 3 cm / 2 deg already within
    # the 100-iteration bar of 1 cm / 0.5 deg (the same 0.8-1.3 mm: both priors reach the map's minimum)
    cases = [0, 1, 2, 3, 0, 2]
    errors = _track_errors(converged, COSLAM.iters, [0.01] * 4 + [0.03] * 2, [0.5] * 4 + [2.0] * 2, cases, objective="surface", optimizer="gauss_newton")
    for t_err, r_err, loss0, loss in errors[:4]:
        assert t_err < 0.003 and r_err < 0.2 and loss < loss0, (t_err, r_err)
    for t_err, r_err, _, _ in errors[4:]:
        assert t_err < 0.01 and r_err < 0.5, (t_err, r_err)
