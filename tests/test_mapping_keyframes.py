"""Keyframe database and ray batches (random and active) vs Python references."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from narutojax import geometry
from narutojax.config import CameraConfig, MappingConfig
from narutojax.mapping import keyframes, sampling
from narutojax.mapping.frame import Frame, frame_rays, keyframe_pixel_count, make_camera, pixel_rays

CAM = make_camera(CameraConfig(width=40, height=30, fx=20.0, fy=20.0, cx=19.5, cy=14.5))


def make_frame(seed, n_pixels=12, eye=(0.0, 0.0, 1.0)):
    rng = np.random.default_rng(seed)
    c2w = geometry.look_at(jnp.asarray(eye, jnp.float32) + jnp.asarray(rng.normal(size=3) * 0.1, jnp.float32), jnp.array([0.0, 3.0, 1.0]))
    return Frame(
        c2w=c2w,
        pixel_index=jnp.asarray(rng.choice(CAM.width * CAM.height, n_pixels, replace=False), jnp.int32),
        rgb=jnp.asarray(rng.uniform(0, 1, (n_pixels, 3)), jnp.float32),
        depth=jnp.asarray(np.where(rng.uniform(size=n_pixels) < 0.2, 0.0, rng.uniform(0.5, 4.0, n_pixels)), jnp.float32),
    )


def test_pixel_rays_follow_the_pinhole_model():
    frame = make_frame(0)
    o, d = pixel_rays(CAM, frame.c2w, frame.pixel_index)
    c2w = np.asarray(frame.c2w)
    for p, oi, di in zip(np.asarray(frame.pixel_index), np.asarray(o), np.asarray(d)):
        u, v = p % CAM.width, p // CAM.width
        cam = np.array([(u - 19.5) / 20.0, (v - 14.5) / 20.0, 1.0])
        np.testing.assert_allclose(di, c2w[:3, :3] @ cam, atol=1e-5)
        np.testing.assert_allclose(oi, c2w[:3, 3], atol=1e-6)
        # z-depth: the point at depth D lies D along the optical axis
        np.testing.assert_allclose(np.dot(2.0 * di, c2w[:3, 2]), 2.0, atol=1e-5)


def test_add_sample_and_overflow():
    db = keyframes.init_keyframes(3, 12, CAM)
    frames = [make_frame(i) for i in range(4)]
    add = jax.jit(keyframes.add)
    for f in frames:
        db = add(db, f)
    assert int(db.count) == 3 and bool(db.overflow) and np.asarray(db.valid).tolist() == [True, True, True]
    for k in range(3):  # stored exactly (colour quantised to uint8), the 4th frame dropped
        np.testing.assert_array_equal(db.pixel_index[k], frames[k].pixel_index)
        np.testing.assert_array_equal(db.depth[k], frames[k].depth)
        np.testing.assert_array_equal(db.poses[k], frames[k].c2w)
        np.testing.assert_array_equal(db.rgb[k], np.round(np.asarray(frames[k].rgb) * 255).astype(np.uint8))
    frame_idx, pixel_idx, rays = jax.jit(lambda db, k: (lambda f, p: (f, p, keyframes.gather_rays(db, f, p)))(*keyframes.sample_slots(db, k, 6000)))(
        db, jax.random.PRNGKey(0)
    )
    all_rays = [jax.jit(pixel_rays, static_argnums=0)(CAM, f.c2w, f.pixel_index) for f in frames[:3]]
    for i in range(0, 6000, 499):
        k, p = int(frame_idx[i]), int(pixel_idx[i])
        np.testing.assert_allclose(rays.origins[i], all_rays[k][0][p], atol=1e-6)
        np.testing.assert_allclose(rays.directions[i], all_rays[k][1][p], atol=1e-6)
        assert float(rays.depth[i]) == float(frames[k].depth[p])
        np.testing.assert_allclose(rays.rgb[i], frames[k].rgb[p], atol=0.5 / 255 + 1e-6)
    # uniform over the 3 x 12 stored rays: each slot about 6000 / 36 times, never the dropped frame
    counts = np.zeros((3, 12))
    np.add.at(counts, (np.asarray(frame_idx), np.asarray(pixel_idx)), 1)
    assert np.asarray(frame_idx).max() == 2
    assert counts.min() > 6000 / 36 * 0.6 and counts.max() < 6000 / 36 * 1.4


def test_add_rejects_wrong_pixel_count():
    db = keyframes.init_keyframes(2, 12, CAM)
    with pytest.raises(ValueError, match="pixels"):
        keyframes.add(db, make_frame(0, n_pixels=10))


def test_memory_of_400_replica_keyframes():
    cam = make_camera(CameraConfig())
    p = keyframe_pixel_count(MappingConfig(), cam)
    assert p == math.ceil(0.05 * 1200 * 680) == 40800
    db = jax.eval_shape(lambda: keyframes.init_keyframes(400, p, cam))
    held = sum(x.size * x.dtype.itemsize for x in jax.tree_util.tree_leaves(db))
    assert held == keyframes.memory_bytes(400, p)
    assert held < 1e9 and abs(held / 1e6 - 179.5) < 1.0  # 11 bytes per ray


def test_current_ray_count():
    cfg = MappingConfig()
    assert [int(sampling.current_ray_count(cfg, n)) for n in (1, 2, 10, 20, 21, 400)] == [2048, 1024, 204, 102, 100, 100]
    assert sampling.batch_size(cfg) == 2148


SMALL = MappingConfig(n_rays=48, min_current_rays=8, n_active=16, active_oversample=4)


def filled_db(n_frames):
    db = keyframes.init_keyframes(8, 12, CAM)
    add = jax.jit(keyframes.add)
    for i in range(n_frames):
        db = add(db, make_frame(10 + i))
    return db


@pytest.mark.parametrize("n_frames", [1, 8])
def test_random_batch_split(n_frames):
    db = filled_db(n_frames)
    current = make_frame(99, eye=(5.0, 5.0, 5.0))  # far from the keyframes: its rays are recognisable
    rays = jax.jit(lambda k: sampling.random_batch(k, SMALL, db, current))(jax.random.PRNGKey(1))
    assert rays.depth.shape == (56,)
    n_cur = max(48 // n_frames, 8)
    from_current = np.all(np.isclose(np.asarray(rays.origins), np.asarray(current.c2w[:3, 3])), axis=1)
    assert from_current.tolist() == [False] * (56 - n_cur) + [True] * n_cur


def test_active_batch_keeps_the_most_uncertain():
    db = filled_db(5)
    current = make_frame(99, eye=(5.0, 5.0, 5.0))
    sigma2_fn = lambda pts: pts[:, 0] * 3.0 + pts[:, 2]  # planted uncertainty: grows with x and z
    key = jax.random.PRNGKey(2)
    batch = jax.jit(lambda k: sampling.active_batch(k, SMALL, db, current, sigma2_fn))(key)
    assert batch.depth.shape == (56,)
    # rebuild the candidates exactly as active_batch draws them
    k_cand, _ = jax.random.split(key)
    n_cur = min(max(48 // 5, 8), 56 - 16)
    cand = jax.jit(lambda k: sampling.mixed_rays(k, db, current, CAM, 4 * 56, 4 * n_cur))(k_cand)
    score = np.asarray(sigma2_fn(sampling.surface_points(cand)))
    score = np.where(np.asarray(cand.depth) > 0, score, -np.inf)
    top = np.sort(score)[::-1][:16]
    got = np.asarray(sigma2_fn(sampling.surface_points(batch)))[:16]
    np.testing.assert_allclose(np.sort(got)[::-1], top, rtol=1e-6)
    assert np.all(np.asarray(batch.depth[:16]) > 0)
    # the other 40: n_cur current-frame rays at the end, database rays before them
    from_current = np.all(np.isclose(np.asarray(batch.origins[16:]), np.asarray(current.c2w[:3, 3])), axis=1)
    assert from_current.tolist() == [False] * (40 - n_cur) + [True] * n_cur


def test_frame_rays_shapes():
    rays = frame_rays(CAM, make_frame(3))
    assert rays.origins.shape == (12, 3) and rays.rgb.shape == (12, 3) and rays.depth.shape == (12,)
