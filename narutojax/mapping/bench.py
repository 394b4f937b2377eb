"""Speed of one mapping iteration (for ``narutojax bench --json``: ``map_iter_ms``, ``map_compile_s``).

The iteration is the real one (``Mapper.iterate``): active ray sampling, B = n_rays +
min_current_rays rays of n_stratified + n_importance samples, the smoothness lattice, one
gradient of all losses and the three optimiser steps, on a synthetic keyframe database over the
office0 bound (values do not change the cost; fixed shapes do).
"""

from __future__ import annotations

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


def bench_map_iter(mapping_cfg: MappingConfig | None = None, camera_cfg: CameraConfig | None = None, bound=OFFICE0_BOUND, repeats: int = 5) -> dict:
    """Median wall time of one jitted mapping iteration after compile, and its compile time.

    -> {"map_iter_ms", "map_compile_s", "map_iter_cpu_ms", "map_iter_rays", "map_iter_samples"}.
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
    return {
        "map_iter_ms": round(float(np.median(times)), 1),
        "map_compile_s": round(compile_s, 2),
        "map_iter_cpu_ms": round(float(np.median(cpu_times)), 1),  # CPU time of all threads: robust to a shared machine
        "map_iter_rays": int(rays),
        "map_iter_samples": int(rays * (mapping_cfg.n_stratified + mapping_cfg.n_importance)),
    }


if __name__ == "__main__":
    import json

    print(json.dumps(bench_map_iter()))
