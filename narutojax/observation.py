"""Observations from the simulator inside jitted code: host callbacks for RGB-D and GT moves.

The jitted loop never syncs to the host by itself; the only crossings are these two
``jax.pure_callback``s (deterministic: the same pose, pixels and step give the same result, so a
resumed run sees the same frames). Under ``vmap`` they run sequentially.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from narutojax.mapping.frame import Frame


def stratified_pixels(key, n_total: int, n: int) -> jax.Array:
    """n distinct pixel indices, one uniformly in each of n equal runs of [0, n_total). -> (n,) int32.

    Cheaper than a random permutation of the whole image and covers it evenly.
    """
    if n > n_total:
        raise ValueError(f"cannot take {n} distinct pixels from {n_total}")
    step = n_total / n
    starts = jnp.floor(jnp.arange(n, dtype=jnp.float32) * step).astype(jnp.int32)
    ends = jnp.minimum(jnp.floor(jnp.arange(1, n + 1, dtype=jnp.float32) * step).astype(jnp.int32), n_total)
    offsets = jax.random.randint(key, (n,), 0, jnp.maximum(ends - starts, 1))
    return (starts + offsets).astype(jnp.int32)


class HostSimulator:
    """Host side of the callbacks: renders pixels and checks moves against ground truth.

    sensor: a ``narutojax.sim.Sensor``; seed: base seed of the depth noise (per step).
    Keeps wall-clock totals per query for the run's timing report.
    """

    def __init__(self, sensor, seed: int = 0):
        import time

        self._time = time.perf_counter
        self.sensor = sensor
        self.seed = int(seed)
        self.seconds = {"sim": [], "gt_collision": []}

    def render(self, c2w, pixel_index, step):
        start = self._time()
        rgb, depth = self.sensor.render_pixels(np.asarray(c2w), np.asarray(pixel_index), noise_seed=self.seed * 1_000_003 + int(step))
        self.seconds["sim"].append(self._time() - start)
        return rgb.astype(np.float32), depth.astype(np.float32)

    def move_free(self, p0, p1, radius):
        start = self._time()
        free = self.sensor.segment_free(np.asarray(p0), np.asarray(p1), float(radius))
        self.seconds["gt_collision"].append(self._time() - start)
        return np.asarray(free, np.bool_)


def observe(host: HostSimulator, c2w, pixel_index, step) -> Frame:
    """Render the given pixels of pose c2w (4, 4) through the host. pixel_index: (P,) -> Frame."""
    n = pixel_index.shape[0]
    shapes = (jax.ShapeDtypeStruct((n, 3), jnp.float32), jax.ShapeDtypeStruct((n,), jnp.float32))
    rgb, depth = jax.pure_callback(host.render, shapes, c2w, pixel_index, step, vmap_method="sequential")
    return Frame(c2w=c2w, pixel_index=pixel_index, rgb=rgb, depth=depth)


def gt_move_free(host: HostSimulator, p0, p1, radius: float) -> jax.Array:
    """Whether the agent sphere moves p0 -> p1 (3,) without entering GT geometry. -> () bool."""
    return jax.pure_callback(lambda a, b: host.move_free(a, b, radius), jax.ShapeDtypeStruct((), jnp.bool_), p0, p1, vmap_method="sequential")
