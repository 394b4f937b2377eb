"""Speed of one mapping iteration and of the hash encoding (for ``narutojax bench --json``).

``bench_map`` gives ``map_iter_ms`` (default ``encoding_backend``) with its profile (the
``map_part_*_ms`` rows, ``mapping.profile``), ``map_iter_xla_ms`` (forced XLA;
``map_iter_xla_cpu_ms`` its CPU time),
``encode_ms`` / ``encode_xla_ms`` (forward + table gradient of the encoding alone) and the figures
of ``bench_map_iter``; ``bench_odometry`` the ICP depth odometry's ``odometry_track_ms`` (with the
keyframe bank) and ``odometry_frame_to_frame_ms``.

The iteration is the real one (``Mapper.iterate``): active ray sampling, B = n_rays +
min_current_rays rays of n_stratified + n_importance samples, the smoothness lattice, one
gradient of all losses and the three optimiser steps, on a synthetic keyframe database over the
office0 bound (values do not change the cost; fixed shapes do).
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from narutojax import geometry
from narutojax.config import CameraConfig, MappingConfig

OFFICE0_BOUND = ((-2.2, 2.6), (-3.4, 2.1), (-1.4, 2.0))


def synthetic_frame(key, mapper, c2w=None):
    """A Frame of the mapper's P pixels seeing a plane 2 m ahead (depth 2, random colours)."""
    from narutojax.mapping.frame import Frame, random_pixels

    k_pix, k_rgb = jax.random.split(key)
    pix = random_pixels(k_pix, mapper.camera, mapper.n_pixels)
    if c2w is None:
        c2w = geometry.look_at(jnp.array([0.2, -0.6, 0.3]), jnp.array([0.2, 1.4, 0.3]))
    rgb = jax.random.uniform(k_rgb, (mapper.n_pixels, 3), jnp.float32)
    return Frame(c2w=jnp.asarray(c2w, jnp.float32), pixel_index=pix, rgb=rgb, depth=jnp.full((mapper.n_pixels,), 2.0, jnp.float32))


def bench_map_iter(mapping_cfg: MappingConfig | None = None, camera_cfg: CameraConfig | None = None, bound=OFFICE0_BOUND, repeats: int = 5, profile: bool = False) -> dict:
    """Median wall time of one jitted mapping iteration after compile, and its compile time; with
    ``profile``, also each part's (``mapping.profile``) on the same inputs.

    -> {"map_iter_ms", "map_compile_s", "map_iter_cpu_ms", "map_iter_rays", "map_iter_samples"} (and
    the ``map_part_*_ms`` rows, ``other_ms`` and ``map_parts_share``).
    """
    from narutojax.mapping.mapper import make_mapper

    mapping_cfg = mapping_cfg or MappingConfig()
    camera_cfg = camera_cfg or CameraConfig()
    mapper = make_mapper(mapping_cfg, camera_cfg, bound, capacity=8)
    key = jax.random.PRNGKey(0)
    state = mapper.init(key)
    for i in range(4):
        state = mapper.add_keyframe(state, synthetic_frame(jax.random.fold_in(key, i), mapper))
    frame = synthetic_frame(jax.random.fold_in(key, 99), mapper)
    step = jax.jit(mapper.iterate)

    start = time.perf_counter()
    compiled = step.lower(state, key, frame).compile()
    compile_s = time.perf_counter() - start
    out = compiled(state, key, frame)
    jax.block_until_ready(out)
    times, cpu_times = [], []
    for i in range(repeats):
        k = jax.random.fold_in(key, i)
        t0, c0 = time.perf_counter(), time.process_time()
        state, metrics = compiled(state, k, frame)
        jax.block_until_ready(state)
        times.append((time.perf_counter() - t0) * 1e3)
        cpu_times.append((time.process_time() - c0) * 1e3)
    from narutojax.mapping.sampling import batch_size

    rays = batch_size(mapping_cfg)
    out = {
        "map_iter_ms": round(float(np.median(times)), 1),
        "map_compile_s": round(compile_s, 2),
        "map_iter_cpu_ms": round(float(np.median(cpu_times)), 1),  # CPU time of all threads: robust to a shared machine
        "map_iter_rays": int(rays),
        "map_iter_samples": int(rays * (mapping_cfg.n_stratified + mapping_cfg.n_importance)),
    }
    if profile:
        from narutojax.mapping.profile import profile_map_iter, with_other

        out = with_other({**out, **profile_map_iter(mapper, state, key, frame, repeats=repeats)})
    return out


def ray_points(key, n_rays: int, n_samples: int, bound=OFFICE0_BOUND) -> jax.Array:
    """Points as the mapper samples them: n_samples sorted depths on each of n_rays rays from the
    bound's centre, within a 90 degree cone (neighbouring points share cells as in a real batch).
    -> (n_rays * n_samples, 3) float32."""
    k_dir, k_z = jax.random.split(key)
    bound = jnp.asarray(bound, jnp.float32)
    centre = bound.mean(axis=1)
    xy = jax.random.uniform(k_dir, (n_rays, 2), jnp.float32, -1.0, 1.0)
    dirs = jnp.concatenate([xy, jnp.ones((n_rays, 1), jnp.float32)], axis=1)[:, jnp.array([0, 2, 1])]
    dirs = dirs / jnp.linalg.norm(dirs, axis=1, keepdims=True)
    z = jnp.sort(jax.random.uniform(k_z, (n_rays, n_samples), jnp.float32, 0.05, 3.0), axis=1)
    return (centre + z[..., None] * dirs[:, None, :]).reshape(-1, 3)


def bench_encode(mapping_cfg: MappingConfig | None = None, bound=OFFICE0_BOUND, repeats: int = 5) -> float:
    """Median ms of the hash encoding's forward + table gradient on one iteration's ray points
    (B rays x (n_stratified + n_importance) samples, ``ray_points``) with ``mapping_cfg``'s backend."""
    from narutojax.mapping import encoding
    from narutojax.mapping.sampling import batch_size
    from narutojax.timing import median_ms

    mapping_cfg = mapping_cfg or MappingConfig()
    spec = encoding.make_hash_spec(mapping_cfg, bound)
    key = jax.random.PRNGKey(0)
    table = encoding.init_table(key, spec, 0.1)
    points = ray_points(jax.random.fold_in(key, 1), batch_size(mapping_cfg), mapping_cfg.n_stratified + mapping_cfg.n_importance, bound)
    probe = jax.random.normal(jax.random.fold_in(key, 2), (points.shape[0], spec.out_dim), jnp.float32)
    step = jax.jit(jax.value_and_grad(lambda t, p: jnp.sum(encoding.hash_encode_batch(spec, t, p) * probe)))
    return median_ms(lambda: jax.block_until_ready(step(table, points)), repeats=repeats)


def bench_map(mapping_cfg: MappingConfig | None = None, repeats: int = 5) -> dict:
    """``bench_map_iter`` with the default backend, plus the forced-XLA iteration and the encoding alone.

    -> bench_map_iter's figures and {"map_iter_xla_ms", "map_iter_xla_cpu_ms", "encode_ms", "encode_xla_ms", "encode_backend"}.
    """
    from narutojax.mapping import encoding

    mapping_cfg = mapping_cfg or MappingConfig()
    xla_cfg = dataclasses.replace(mapping_cfg, encoding_backend="xla")
    out = bench_map_iter(mapping_cfg, repeats=repeats, profile=True)
    xla = bench_map_iter(xla_cfg, repeats=repeats)
    out["map_iter_xla_ms"], out["map_iter_xla_cpu_ms"] = xla["map_iter_ms"], xla["map_iter_cpu_ms"]
    out["encode_ms"] = round(bench_encode(mapping_cfg, repeats=repeats), 1)
    out["encode_xla_ms"] = round(bench_encode(xla_cfg, repeats=repeats), 1)
    native = encoding.uses_native(encoding.make_hash_spec(mapping_cfg, OFFICE0_BOUND))
    out["encode_backend"] = "native" if native else "xla"  # what the default backend resolved to
    return out


if __name__ == "__main__":
    import json

    print(json.dumps(bench_map()))


def bench_odometry(repeats: int = 7) -> dict:
    """The ICP depth odometry's ``track`` on the demo camera in procedural:room (frames along the orbit,
    the reference bank filled from the first six), with the keyframe bank (the default) and frame to
    frame only (``tracking.icp_keyframes=0``).
    -> {"odometry_track_ms", "odometry_frame_to_frame_ms", "odometry_grid_pixels"}."""
    from narutojax import config as C
    from narutojax import scenes
    from narutojax.mapping.frame import make_camera
    from narutojax.passive import passive_poses
    from narutojax.sim import Sensor
    from narutojax.timing import median_ms
    from narutojax.tracking.odometry import make_odometry

    base = C.assemble("procedural:room", "demo", ["tracking.enabled=true"])
    sensor = Sensor(scenes.load(base.scene.spec, base.scene), base.camera)
    poses = passive_poses(sensor, "orbit", 60)[:7]
    out = {}
    for name, slots in (("odometry_track_ms", base.tracking.icp_keyframes), ("odometry_frame_to_frame_ms", 0)):
        odometry = make_odometry(dataclasses.replace(base.tracking, icp_keyframes=slots), make_camera(base.camera))
        track, next_reference = jax.jit(odometry.track), jax.jit(odometry.next_reference)
        grids = [jnp.asarray(sensor.render_pixels(p, odometry.pixel_index)[1].reshape(odometry.shape)) for p in poses]
        reference = odometry.blank_reference()
        for grid, pose in zip(grids[:-1], poses[:-1]):
            reference = next_reference(reference, grid, jnp.asarray(pose, jnp.float32), True)
        prior = jnp.asarray(poses[-1], jnp.float32)
        args = (prior, grids[-1], reference)
        out[name] = round(median_ms(lambda track=track, args=args: jax.block_until_ready(track(*args)), repeats=repeats), 1)
        out["odometry_grid_pixels"] = int(np.prod(odometry.shape))
    sensor.close()
    return out
