"""Ray batches for one mapping iteration: random (Co-SLAM) and active (paper section 3.4, supp.).

Shapes are fixed: a batch always has B = n_rays + min_current_rays rays (2148 with the SPEC
numbers, the paper's N). The current frame contributes n_cur = max(n_rays // N_kf, min_current)
rays (clipped so the batch stays B); the database the rest. The split is dynamic, the shapes are
not: every slot draws both a database ray and a current-frame ray and keeps one.

Active sampling draws ``active_oversample`` x as many candidates with the same split
(8192 + 400 with the SPEC numbers), scores each by sigma^2 at its observed surface point o + D d
(candidates without valid depth score -inf: they carry no depth error to learn from), keeps the
``n_active`` MOST uncertain, and fills the other B - n_active slots randomly (n_cur current-frame
rays, the rest from the database: 1548 + 100 with the SPEC numbers).
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

from narutojax.config import MappingConfig
from narutojax.mapping import keyframes
from narutojax.mapping.frame import Frame, RayBatch, pixel_rays, select_rays, take_rays
from narutojax.mapping.keyframes import KeyframeDB
from narutojax.mapping.losses import valid_depth


def batch_size(cfg: MappingConfig) -> int:
    """B = n_rays + min_current_rays rays per iteration."""
    return cfg.n_rays + cfg.min_current_rays


def current_ray_count(cfg: MappingConfig, n_keyframes) -> jax.Array:
    """n_cur = max(n_rays // N_kf, min_current_rays), at most n_rays. n_keyframes: () int -> () int32."""
    n_kf = jnp.maximum(jnp.asarray(n_keyframes, jnp.int32), 1)
    return jnp.clip(cfg.n_rays // n_kf, cfg.min_current_rays, cfg.n_rays).astype(jnp.int32)


def mixed_rays(key, db: KeyframeDB, frame: Frame, camera, n: int, n_current) -> RayBatch:
    """n rays: the last ``n_current`` from the frame's pixels, the others from the database.

    n_current: () int32 (dynamic) -> RayBatch of n rays.
    """
    k_db, k_cur = jax.random.split(key)
    from_db = keyframes.sample(db, k_db, n)
    index = jax.random.randint(k_cur, (n,), 0, frame.pixel_index.shape[0], jnp.int32)
    origins, directions = pixel_rays(camera, frame.c2w, frame.pixel_index[index])
    current = RayBatch(origins, directions, jnp.asarray(frame.rgb, jnp.float32)[index], jnp.asarray(frame.depth, jnp.float32)[index])
    is_current = jnp.arange(n) >= n - n_current
    return select_rays(is_current, current, from_db)


def random_batch(key, cfg: MappingConfig, db: KeyframeDB, frame: Frame) -> RayBatch:
    """Co-SLAM's random batch of B rays."""
    b = batch_size(cfg)
    return mixed_rays(key, db, frame, db.camera, b, current_ray_count(cfg, db.count))


def surface_points(rays: RayBatch) -> jax.Array:
    """Observed surface point o + D d of each ray (the origin where depth is invalid). -> (N, 3)."""
    d = jnp.where(valid_depth(rays.depth), rays.depth, 0.0)
    return rays.origins + d[:, None] * rays.directions


def top_uncertain(rays: RayBatch, sigma2, k: int) -> RayBatch:
    """The k rays of highest sigma2 among those with valid depth. sigma2: (N,) -> RayBatch of k."""
    score = jnp.where(valid_depth(rays.depth), sigma2, -jnp.inf)
    _, index = jax.lax.top_k(score, k)
    return take_rays(rays, index)


def active_batch(key, cfg: MappingConfig, db: KeyframeDB, frame: Frame, sigma2_fn: Callable) -> RayBatch:
    """Active ray batch of B rays: the n_active most uncertain of the candidates + random rays.

    sigma2_fn: points (N, 3) -> sigma^2 (N,) (e.g. ``functools.partial(field.uncertainty_batch, params)``).
    """
    b = batch_size(cfg)
    if not 0 < cfg.n_active < b:
        raise ValueError(f"MappingConfig.n_active must be in (0, {b}), got {cfg.n_active}")
    k_cand, k_rest = jax.random.split(key)
    n_cur = jnp.minimum(current_ray_count(cfg, db.count), b - cfg.n_active)
    candidates = mixed_rays(k_cand, db, frame, db.camera, cfg.active_oversample * b, cfg.active_oversample * n_cur)
    sigma2 = jax.lax.stop_gradient(sigma2_fn(surface_points(candidates)))
    top = top_uncertain(candidates, sigma2, cfg.n_active)
    rest = mixed_rays(k_rest, db, frame, db.camera, b - cfg.n_active, n_cur)
    return jax.tree_util.tree_map(lambda x, y: jnp.concatenate([x, y], axis=0), top, rest)
