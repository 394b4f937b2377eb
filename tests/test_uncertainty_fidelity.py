"""Paper section 3.2 on a whole run: sigma^2 changes only where a ray observed.

A multi-room procedural scene, 150 active steps of the debug preset. The support of what the
mapper could have seen is computed independently, from the GT mesh (MuJoCo depth of every pixel)
and the run's poses: the segments [0, min(GT depth + truncation, far)] of the frames the mapper used
(the first frame and every keyframe / map-update step), and the 8 lattice vertices of every cell
they pass through. Vertices outside that support must hold the initial sigma^2.
"""

import dataclasses

import numpy as np
import pytest

from narutojax import config as C
from narutojax import geometry, scenes
from narutojax.mapping import uncertainty_file
from narutojax.sim import Sensor

pytestmark = pytest.mark.xdist_group("fidelity")


def supported_vertices(sensor, poses, camera, truncation, shape, origin, voxel, step=0.03):
    """(nx, ny, nz) bool: vertices of every lattice cell some ray segment of ``poses`` passes through."""
    w, h = camera.image_width, camera.image_height
    uv = np.stack(np.meshgrid(np.arange(w), np.arange(h)), -1).reshape(-1, 2).astype(np.float32)
    dirs_cam = np.asarray(geometry.pixel_directions(uv, camera.intrinsics))  # (N, 3), z = 1
    support = np.zeros(shape, bool)
    shape_arr = np.array(shape)
    for c2w in poses:
        _, depth = sensor.render(c2w)
        depth = depth.reshape(-1)
        end = np.where(depth > 0, np.minimum(depth + truncation, camera.far), camera.far)
        origins = np.asarray(c2w[:3, 3], np.float64)
        dirs = dirs_cam @ np.asarray(c2w[:3, :3], np.float64).T
        n_samples = int(np.ceil(camera.far * np.sqrt(3.0) / step)) + 1
        for chunk in np.array_split(np.arange(len(end)), 8):
            t = np.linspace(0.0, 1.0, n_samples)[None, :] * end[chunk, None]  # z-depths along each ray
            pts = origins + t[..., None] * dirs[chunk, None, :]
            g = (pts.reshape(-1, 3) - origin) / voxel
            inside = np.all((g >= 0) & (g <= shape_arr - 1), axis=1)
            cell = np.minimum(np.floor(g[inside]).astype(int), shape_arr - 2)
            for c in range(8):
                off = np.array([(c >> 2) & 1, (c >> 1) & 1, c & 1])
                idx = cell + off
                support[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    return support


def used_pose_indices(cfg) -> list:
    """Indices into the run's poses of the frames the mapper used: the start (first frame) and, for a
    step t that stores a keyframe or updates the map, pose t - 1 (step t observes the pose before its move)."""
    steps = range(1, cfg.loop.steps + 1)
    return [0] + [t - 1 for t in steps if t % cfg.mapping.keyframe_every == 0 or t % cfg.mapping.map_every == 0]


@pytest.mark.integration
def test_unseen_vertices_hold_the_initial_sigma2_over_a_multi_room_run():
    import jax
    import jax.numpy as jnp

    from narutojax.loop import make_loop
    from narutojax.runner import start_pose

    cfg = C.debug()
    cfg = dataclasses.replace(cfg, scene=dataclasses.replace(cfg.scene, spec="procedural:apartment:2"), loop=dataclasses.replace(cfg.loop, steps=150, chunk=50))
    scene = scenes.load(cfg.scene.spec, cfg.scene)
    sensor = Sensor(scene, cfg.camera)
    loop = make_loop(cfg, sensor)  # the loop itself (no mesh, evaluation or timing afterwards)
    first = start_pose(sensor, cfg.loop.seed, cfg.loop, cfg.planning.agent_radius)
    state, _ = loop.init(jax.random.PRNGKey(cfg.loop.seed), jnp.asarray(first))
    poses = [first]
    for _ in range(cfg.loop.steps // cfg.loop.chunk):
        state, records = loop.run_chunk(state, cfg.loop.chunk)
        poses.extend(np.asarray(records.pose))
    poses = np.asarray(poses)
    assert len(poses) == cfg.loop.steps + 1
    field = loop.mapper.field
    sigma2 = uncertainty_file.vertex_sigma2(field, state.mapper.params)
    initial = uncertainty_file.initial_sigma2(cfg.mapping)
    spec = field.grid_spec
    support = supported_vertices(sensor, poses[used_pose_indices(cfg)], cfg.camera, cfg.mapping.truncation, sigma2.shape, np.asarray(spec.origin, np.float64), spec.voxel)
    sensor.close()
    outside = ~support
    held = sigma2[outside] == np.float32(initial)
    assert outside.sum() > 0.2 * sigma2.size  # a multi-room scene: much of it unseen in 150 steps
    assert held.mean() >= 0.999, f"{(~held).sum()} of {outside.sum()} unseen vertices moved"
    assert np.sum(sigma2[support] < 0.5 * initial) > 1000  # and the observed surfaces' vertices did drop
