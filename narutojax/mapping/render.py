"""Ray samples and SDF volume rendering (paper section 3.1 Eq. 2, Eq. 8; SPEC section 4).

Depth is z-depth: a ray's direction has camera-frame z = 1, its points are o + z d, and z is
compared with the sensor depth D directly. Kernels are written for one ray and vmapped.

Samples: ``n_stratified`` stratified in [0, far] plus ``n_importance`` stratified in
[D - tr, D + tr] (rays without valid depth, D <= 0: ``n_importance`` more stratified in [0, far]);
every sample is jittered uniformly inside its bin (Co-SLAM jitters only the first group; jittering
both keeps the band samples from sitting at fixed offsets), clamped to z >= 0 and sorted.

Weights (Co-SLAM ``sdf2weights``): w_i = sigmoid(k s_i) sigmoid(-k s_i) with k = sharpness and s
in truncation units; samples beyond tr past the first sign change of s are dropped (with no sign
change the "first change" is sample 0, as in Co-SLAM); weights are normalised (+1e-8).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


def stratified(key, n: int, lo, hi) -> jax.Array:
    """n jittered samples, one uniform in each of n equal bins of [lo, hi]. -> (n,)."""
    u = jax.random.uniform(key, (n,), jnp.float32)
    return lo + (jnp.arange(n, dtype=jnp.float32) + u) * ((hi - lo) / n)


def sample_depths(key, depth, far: float, n_stratified: int, n_importance: int, truncation: float) -> jax.Array:
    """Sorted sample depths of one ray. depth: () observed z-depth (<= 0: invalid) -> (n_stratified + n_importance,)."""
    k_strat, k_band = jax.random.split(key)
    z_strat = stratified(k_strat, n_stratified, 0.0, far)
    valid = depth > 0
    lo = jnp.where(valid, depth - truncation, 0.0)
    hi = jnp.where(valid, depth + truncation, far)
    z_band = stratified(k_band, n_importance, lo, hi)
    return jnp.sort(jnp.maximum(jnp.concatenate([z_strat, z_band]), 0.0))


def ray_weights(sdf, z, sharpness: float, truncation: float) -> jax.Array:
    """Normalised rendering weights of one ray. sdf: (M,) truncation units, z: (M,) sorted -> (M,)."""
    w = jax.nn.sigmoid(sharpness * sdf) * jax.nn.sigmoid(-sharpness * sdf)
    change = (sdf[1:] * sdf[:-1]) < 0.0  # (M - 1,)
    first = jnp.argmax(change)  # 0 when there is no sign change (Co-SLAM)
    keep = z < z[first] + truncation
    w = jnp.where(keep, w, 0.0)
    return w / (jnp.sum(w) + 1e-8)


def composite(weights, z, rgb, sigma2) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Rendered colour, depth and sigma_hat^2 (paper Eq. 8) of one ray.

    weights: (M,) normalised, z: (M,), rgb: (M, 3), sigma2: (M,) -> colour (3,), depth (), sigma2_hat ().
    sigma_hat^2 = sum w sigma^2 / sum w; a ray whose weights all vanish (sum < 1e-6) falls back to
    the mean sigma^2 of its samples. Samples of weight 0 get exactly zero gradient otherwise.
    """
    color = jnp.sum(weights[:, None] * rgb, axis=0)
    depth = jnp.sum(weights * z)
    total = jnp.sum(weights)
    some = total > 1e-6
    sigma2_hat = jnp.where(some, jnp.sum(weights * sigma2) / jnp.where(some, total, 1.0), jnp.mean(sigma2))
    return color, depth, sigma2_hat


@struct.dataclass
class Rendered:
    """Per-ray renderings and per-sample values of a ray batch."""

    rgb: jax.Array  # (N, 3) rendered colour
    depth: jax.Array  # (N,) rendered z-depth
    sigma2: jax.Array  # (N,) sigma_hat^2, weights under stop_gradient (trains only the uncertainty)
    z: jax.Array  # (N, M) sample depths
    sdf: jax.Array  # (N, M) SDF at the samples, truncation units
    weights: jax.Array  # (N, M) normalised weights


def render_rays(field, params, key, rays, far: float) -> Rendered:
    """Sample, query and composite a batch of rays.

    field: ``Field``, params: ``FieldParams``, rays: ``RayBatch`` of N rays, far: metres.
    """
    cfg = field.cfg
    n = rays.depth.shape[0]
    keys = jax.random.split(key, n)
    sample = lambda k, d: sample_depths(k, d, far, cfg.n_stratified, cfg.n_importance, cfg.truncation)
    z = jax.vmap(sample)(keys, jnp.where(jnp.isfinite(rays.depth), rays.depth, 0.0))  # (N, M)
    m = z.shape[1]
    points = rays.origins[:, None, :] + z[:, :, None] * rays.directions[:, None, :]  # (N, M, 3)
    sdf, rgb, sigma2 = field.query_batch(params, points.reshape(n * m, 3))
    sdf, rgb, sigma2 = sdf.reshape(n, m), rgb.reshape(n, m, 3), sigma2.reshape(n, m)
    weights = jax.vmap(lambda s, zz: ray_weights(s, zz, cfg.sharpness, cfg.truncation))(sdf, z)
    color, depth, _ = jax.vmap(composite)(weights, z, rgb, sigma2)
    _, _, sigma2_hat = jax.vmap(composite)(jax.lax.stop_gradient(weights), z, jax.lax.stop_gradient(rgb), sigma2)
    return Rendered(rgb=color, depth=depth, sigma2=sigma2_hat, z=z, sdf=sdf, weights=weights)
