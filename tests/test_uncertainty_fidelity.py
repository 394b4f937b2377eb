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
from narutojax.runner import run
from narutojax.sim import Sensor

pytestmark = pytest.mark.xdist_group("fidelity")


def supported_vertices(sensor, poses, camera, truncation, shape, origin, voxel, step=0.02):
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


def test_unseen_vertices_hold_the_initial_sigma2_over_a_multi_room_run(tmp_path):
    cfg = C.debug()
    cfg = dataclasses.replace(
        cfg,
        scene=dataclasses.replace(cfg.scene, spec="procedural:apartment:2"),
        loop=dataclasses.replace(cfg.loop, steps=150, chunk=50, checkpoint_every=0, eval_points=5000),
    )
    result = run(cfg, tmp_path, progress=False)
    data = uncertainty_file.load(tmp_path / "uncertainty.npz")
    sigma2, origin, voxel = data["sigma2"], data["origin"].astype(np.float64), float(data["voxel"])
    scene = scenes.load(cfg.scene.spec, cfg.scene)
    sensor = Sensor(scene, cfg.camera)
    poses = result.poses[used_pose_indices(cfg)]
    support = supported_vertices(sensor, poses, cfg.camera, cfg.mapping.truncation, sigma2.shape, origin, voxel)
    sensor.close()
    outside = ~support
    held = sigma2[outside] == data["initial_sigma2"]
    assert outside.sum() > 0.2 * sigma2.size  # a multi-room scene: much of it unseen in 150 steps
    assert held.mean() >= 0.999, f"{(~held).sum()} of {outside.sum()} unseen vertices moved"
    assert np.mean(sigma2[support] < 0.5 * data["initial_sigma2"]) > 0.05  # and the seen ones did drop
