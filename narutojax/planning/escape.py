"""Escape from the map's collision zone (ours; docs/DEVIATIONS.md).

When the map says the agent's own position is not free (SDF <= agent_radius + collision_margin,
e.g. a young map's surface band swelling over it), every E-RRT from there fails at its first
segment. The agent then first moves in a straight line to the nearest free lattice point within
``escape_max_dist`` (path points ``max_translation`` apart, so the motion limits hold; the
simulator still refuses moves into ground-truth geometry) and plans from there.
"""

from __future__ import annotations

import math

import jax.numpy as jnp

from narutojax.config import PlanningConfig

from .volumes import Volumes


def escape_points(cfg: PlanningConfig) -> int:
    """Path points of the longest escape line (both ends included)."""
    return int(math.ceil(cfg.escape_max_dist / cfg.max_translation - 1e-9)) + 1


def nearest_free_point(vol: Volumes, position, clearance: float, max_dist: float):
    """The lattice point nearest to ``position`` whose SDF exceeds ``clearance`` and that is not on the
    bound's border. position: (3,) -> (point (3,), found () bool: one lies within max_dist)."""
    shape = vol.shape
    axes = [vol.origin[a] + vol.voxel * jnp.arange(shape[a], dtype=jnp.float32) for a in range(3)]
    grid = jnp.stack(jnp.meshgrid(*axes, indexing="ij"), axis=-1)  # (X, Y, Z, 3)
    inner = jnp.zeros(shape, bool).at[1:-1, 1:-1, 1:-1].set(True)
    free = inner & (vol.sdf > clearance)
    d2 = jnp.sum((grid - position[None, None, None, :]) ** 2, axis=-1)
    d2 = jnp.where(free, d2, jnp.inf).reshape(-1)
    best = jnp.argmin(d2)
    return grid.reshape(-1, 3)[best], d2[best] <= max_dist**2


def escape_path(position, target, cfg: PlanningConfig, max_path_len: int):
    """A straight path position -> target with points at most ``max_translation`` apart.

    position, target: (3,) -> (path (max_path_len, 3), path_length () int32); points after the
    last repeat the target.
    """
    n = escape_points(cfg)
    if n > max_path_len:
        raise ValueError(f"PlanningConfig.escape_max_dist={cfg.escape_max_dist} needs {n} path points, max_path_len is {max_path_len}")
    dist = jnp.linalg.norm(target - position)
    step = cfg.max_translation * (1.0 - 1e-6)
    t = jnp.minimum(jnp.arange(max_path_len, dtype=jnp.float32) * step / jnp.maximum(dist, 1e-9), 1.0)
    path = position[None, :] + t[:, None] * (target - position)[None, :]
    length = jnp.ceil(dist / step).astype(jnp.int32) + 1
    return path, jnp.clip(length, 2, n).astype(jnp.int32)
