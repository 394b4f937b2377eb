"""The efficient planner's sensed observation counts (planning.counts_from = "sensor"): the sensed
march against a Python one, counts that stop at geometry the map does not know, and one loop step
that counts what the simulator measured."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from narutojax.geometry import look_at
from narutojax.planning import exploration as ex
from narutojax.planning.planner import make_planner
from narutojax.planning.volumes import volumes_from_arrays
from tests.planning_worlds import CFG, small_world


def reference_sensed_voxels(vol, origin, direction, depth, far, n):
    """Python loop: march the samples up to the measured range (+ half a voxel), or far on a miss."""
    norm = np.linalg.norm(direction)
    d = np.asarray(direction, np.float64) / norm
    reach = far if depth == -1.0 else (depth * norm + 0.5 * vol.voxel if depth > 0 else 0.0)
    out = []
    org, dims = np.asarray(vol.origin, np.float64), np.array(vol.shape)
    for i in range(n):
        t = (i + 0.5) * far / n
        if t > reach + 1e-6:
            break
        idx = np.round((np.asarray(origin, np.float64) + t * d - org) / vol.voxel).astype(int)
        if np.any(idx < 0) or np.any(idx >= dims):
            break
        out.append((idx[0] * dims[1] + idx[1]) * dims[2] + idx[2])
    return out


def test_sensed_ray_voxels_match_a_python_march():
    vol, _ = small_world()
    rng = np.random.default_rng(1)
    march = jax.jit(lambda o, d, z: ex.sensed_ray_voxels(vol, o, d, z, 5.0, 100))
    for depth in (0.0, -1.0, 0.37, 1.2, 2.05, 7.0):
        for _ in range(6):
            origin = rng.uniform([0.3, 0.3, 0.3], [1.5, 1.7, 1.7]).astype(np.float32)
            direction = np.array([*rng.uniform(-0.8, 0.8, 2), 1.0], np.float32)[rng.permutation(3)] * rng.choice([-1, 1])
            flat, valid = march(jnp.asarray(origin), jnp.asarray(direction), jnp.float32(depth))
            got = np.asarray(flat)[np.asarray(valid)].tolist()
            assert got == reference_sensed_voxels(vol, origin, direction, depth, 5.0, 100), depth
    assert not np.any(np.asarray(march(jnp.array([1.0, 1.0, 1.0]), jnp.array([0.0, 0.0, 1.0]), jnp.float32(0.0))[1]))


@pytest.mark.slow
def test_sensed_counts_stop_at_real_geometry_the_map_does_not_know():
    # the map is free everywhere (young), the sensor sees a wall 0.8 m ahead: the map's rays count
    # the space behind the wall as observed, the sensed ones count only up to the wall
    _, bound = small_world()
    shape = tuple(int(v) for v in np.round((bound[:, 1] - bound[:, 0]) / 0.1) + 1)
    vol = volumes_from_arrays(np.full(shape, 1.0, np.float32), np.full(shape, 3.0, np.float32), bound, 0.1)
    pose = look_at(jnp.array([0.6, 1.0, 1.0]), jnp.array([2.0, 1.0, 1.0]))
    index, dirs = ex.view_pixels((60.0, 60.0, 59.5, 34.5), 120, 70, 12, 7)
    assert index.shape == (84,) and index.min() >= 0 and index.max() < 120 * 70
    depth = jnp.full((84,), 0.8, jnp.float32)  # z-depth: a wall plane at x = 1.4
    zero = jnp.zeros(vol.shape, jnp.int32), jnp.zeros(vol.shape, jnp.float32)
    sensed, first = ex.observe_counts_sensed(*zero, vol, pose, jnp.asarray(dirs), depth, 5.0, 100)
    mapped, _ = ex.observe_counts(*zero, vol, pose, jnp.asarray(dirs), 5.0, 100)
    xs = np.asarray(vol.origin)[0] + np.arange(shape[0]) * 0.1
    behind = xs >= 1.6  # beyond the wall and its half-voxel surface band
    assert np.asarray(sensed)[behind].sum() == 0 and np.asarray(mapped)[behind].sum() > 100
    assert np.asarray(sensed)[(xs > 0.7) & (xs < 1.35)].sum() > 50  # the free space in front is observed
    assert np.asarray(sensed)[np.abs(xs - 1.4) < 0.05].sum() > 0  # and the wall's voxels
    assert np.all(np.asarray(first)[np.asarray(sensed) > 0] == 3.0)


def test_the_planner_with_sensed_counts_needs_its_camera_and_the_depths():
    from narutojax.config import CameraConfig

    _, bound = small_world()
    cfg = dataclasses.replace(CFG, counts_from="sensor")
    try:
        make_planner(cfg, bound)
        raise AssertionError("no error without a camera")
    except ValueError as err:
        assert "counts_from='sensor'" in str(err) and "camera" in str(err)
    camera = CameraConfig(downsample=10)
    planner = make_planner(cfg, bound, camera=camera)
    assert planner.sensed_pixels.shape == (cfg.view_rays[0] * cfg.view_rays[1],)
    assert planner.sensed_pixels.max() < camera.image_width * camera.image_height
    try:
        planner.step(planner.init(np.eye(4, dtype=np.float32)), jax.random.PRNGKey(0), small_world()[0], np.eye(4, dtype=np.float32))
        raise AssertionError("no error without the sensed depths")
    except ValueError as err:
        assert "sensed" in str(err)
    try:
        make_planner(dataclasses.replace(CFG, counts_from="lidar"), bound)
        raise AssertionError("no error for a bad counts_from")
    except ValueError as err:
        assert "counts_from" in str(err) and "lidar" in str(err)


@pytest.mark.integration
def test_the_loop_counts_what_the_simulator_measured_at_the_sensed_pixels():
    # counts_from=sensor: one step of the loop adds exactly the observations of the depths the sensor
    # returns at the planner's pixels from the start pose (recomputed here on the host)
    from narutojax import config as C
    from narutojax import scenes
    from narutojax.loop import make_loop
    from narutojax.mapping.frame import MISS_DEPTH
    from narutojax.runner import start_pose
    from narutojax.sim import Sensor

    cfg = C.override(C.debug(), ["planning.variant=efficient", "planning.counts_from=sensor", "loop.steps=2"])
    sensor = Sensor(scenes.load(cfg.scene.spec, cfg.scene), cfg.camera, depth_noise=C.depth_noise(cfg))
    loop = make_loop(cfg, sensor)
    pixels = loop.planner.sensed_pixels
    assert pixels is not None and len(pixels) == cfg.planning.view_rays[0] * cfg.planning.view_rays[1]
    pose = np.asarray(start_pose(sensor, 0, cfg.loop), np.float32)
    state, _ = loop.init(jax.random.PRNGKey(0), pose)
    after, _ = loop.run_chunk(state, 1)
    _, depth = sensor.render_pixels(pose, pixels, miss_depth=MISS_DEPTH)
    n_samples = int(np.ceil(cfg.planning.view_range / (cfg.planning.voxel / 2)))
    zero = jnp.zeros(state.volumes.shape, jnp.int32), jnp.zeros(state.volumes.shape, jnp.float32)
    _, view_dirs = ex.view_pixels(cfg.camera.intrinsics, cfg.camera.image_width, cfg.camera.image_height, *cfg.planning.view_rays)
    expected, _ = ex.observe_counts_sensed(*zero, state.volumes, jnp.asarray(pose), jnp.asarray(view_dirs), jnp.asarray(depth), cfg.planning.view_range, n_samples)
    assert int(np.sum(expected)) > 100
    np.testing.assert_array_equal(np.asarray(after.planner.seen_count), np.asarray(expected))
    assert len(loop.host.seconds["view_sim"]) == 1  # cast once, under its own timer
    sensor.close()
