"""Ray samples and SDF volume rendering (paper section 3.1 Eq. 2, Eq. 8; SPEC section 4).

Depth is z-depth: a ray's direction has camera-frame z = 1, its points are o + z d, and z is
compared with the sensor depth D directly. Kernels are written for one ray and vmapped.

Samples: ``n_stratified`` stratified in [0, far] plus ``n_importance`` stratified in
[D - tr, D + tr] (rays without valid depth, D <= 0: ``n_importance`` more stratified in [0, far]);
every sample is jittered uniformly inside its bin (Co-SLAM jitters only the first group, its band samples
sit at fixed offsets: ``jitter_band=False``; jittering both, as the SPEC says, lets the band loss see every
offset), clamped to z >= 0 and sorted.

Weights (Co-SLAM ``sdf2weights``): w_i = sigmoid(k s_i) sigmoid(-k s_i) with k = sharpness and s
in truncation units; samples beyond tr past the first sign change of s are dropped (with no sign
change the "first change" is sample 0, as in Co-SLAM); weights are normalised (+1e-8).

Missed rays (depth ``MISS_DEPTH`` < 0, no return within the sensor's range) sample like rays
without depth; their samples inside the bound are free space (``miss_free``; the free-space loss).

Uncertainty (paper section 3.2: "only the uncertainties in regions that have been observed are
modified"): sigma_hat^2 of Eq. 8 is composited over the OBSERVED samples only: the ray has a valid
depth D, the sample lies at z <= min(D + tr, far) (in front of the surface or in its truncation band,
within the sampling range) and inside the bound. A young SDF puts rendering weight behind the measured surface; without this
mask that weight would pull sigma^2 down in space no ray has seen, and samples outside the bound
would be clamped onto the grid's border vertices.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


def stratified(key, n: int, lo, hi) -> jax.Array:
    """n jittered samples, one uniform in each of n equal bins of [lo, hi]. -> (n,)."""
    u = jax.random.uniform(key, (n,), jnp.float32)
    return lo + (jnp.arange(n, dtype=jnp.float32) + u) * ((hi - lo) / n)


def sample_depths(key, depth, far: float, n_stratified: int, n_importance: int, truncation: float, jitter_band: bool = True) -> jax.Array:
    """Sorted sample depths of one ray. depth: () observed z-depth (<= 0: invalid) -> (n_stratified + n_importance,).
    jitter_band: the band group is stratified (jittered in its bins); False: evenly spaced over
    [D - tr, D + tr] with both ends (no depth: [0, far]), Co-SLAM's ``linspace``."""
    k_strat, k_band = jax.random.split(key)
    z_strat = stratified(k_strat, n_stratified, 0.0, far)
    valid = depth > 0
    lo = jnp.where(valid, depth - truncation, 0.0)
    hi = jnp.where(valid, depth + truncation, far)
    if jitter_band:
        z_band = stratified(k_band, n_importance, lo, hi)
    else:
        z_band = lo + jnp.linspace(0.0, 1.0, n_importance, dtype=jnp.float32) * (hi - lo)
    return jnp.sort(jnp.maximum(jnp.concatenate([z_strat, z_band]), 0.0))


def ray_weights(sdf, z, sharpness: float, truncation: float) -> jax.Array:
    """Normalised rendering weights of one ray. sdf: (M,) truncation units, z: (M,) sorted -> (M,)."""
    w = jax.nn.sigmoid(sharpness * sdf) * jax.nn.sigmoid(-sharpness * sdf)
    change = (sdf[1:] * sdf[:-1]) < 0.0  # (M - 1,)
    first = jnp.argmax(change)  # 0 when there is no sign change (Co-SLAM)
    keep = z < z[first] + truncation
    w = jnp.where(keep, w, 0.0)
    return w / (jnp.sum(w) + 1e-8)


def composite(weights, z, rgb) -> tuple[jax.Array, jax.Array]:
    """Rendered colour and depth of one ray. weights: (M,) normalised, z: (M,), rgb: (M, 3) -> colour (3,), depth ()."""
    return jnp.sum(weights[:, None] * rgb, axis=0), jnp.sum(weights * z)


def observed_samples(z, depth, points, truncation: float, far: float, bound_lo, bound_hi) -> jax.Array:
    """Which samples of one ray observed space. z: (M,), depth: () (<= 0 or non-finite: none),
    points: (M, 3), bound_lo / bound_hi: (3,) -> (M,) bool: valid depth, z <= min(D + tr, far)
    (the sampling range; a return beyond far still trains the geometry's band), inside the bound."""
    valid = jnp.isfinite(depth) & (depth > 0)
    inside = jnp.all((points >= bound_lo[None, :]) & (points <= bound_hi[None, :]), axis=-1)
    return valid & (z <= jnp.minimum(jnp.where(valid, depth, 0.0) + truncation, far)) & inside


def composite_sigma2(weights, sigma2, observed) -> jax.Array:
    """sigma_hat^2 (paper Eq. 8) of one ray over its observed samples.

    weights: (M,) normalised, sigma2: (M,), observed: (M,) bool -> ().
    sigma_hat^2 = sum w sigma^2 / sum w over the observed samples; when their weights vanish
    (sum < 1e-6) it is the mean sigma^2 of the observed samples, and a ray with none observed
    gets the constant 1 (it is masked out of the loss, and no gradient reaches any sigma^2).
    """
    w = jnp.where(observed, weights, 0.0)
    total = jnp.sum(w)
    some = total > 1e-6
    n_obs = jnp.sum(observed)
    weighted = jnp.sum(w * sigma2) / jnp.where(some, total, 1.0)
    mean_obs = jnp.sum(jnp.where(observed, sigma2, 0.0)) / jnp.maximum(n_obs, 1)
    return jnp.where(some, weighted, jnp.where(n_obs > 0, mean_obs, 1.0))


@struct.dataclass
class Rendered:
    """Per-ray renderings and per-sample values of a ray batch."""

    rgb: jax.Array  # (N, 3) rendered colour
    depth: jax.Array  # (N,) rendered z-depth
    sigma2: jax.Array  # (N,) sigma_hat^2 over the observed samples (Eq. 8)
    z: jax.Array  # (N, M) sample depths
    sdf: jax.Array  # (N, M) SDF at the samples, truncation units
    weights: jax.Array  # (N, M) normalised weights
    observed: jax.Array  # (N, M) bool samples that may train the uncertainty (``observed_samples``)
    miss_free: jax.Array  # (N, M) bool samples of missed rays (no return) inside the bound: free space


def render_rays(field, params, key, rays, far: float, geometry_in_sigma2: bool = True) -> Rendered:
    """Sample, query and composite a batch of rays.

    field: ``Field``, params: ``FieldParams``, rays: ``RayBatch`` of N rays, far: metres.
    geometry_in_sigma2: the weights inside sigma_hat^2 carry gradient to the geometry (Eq. 8 as
    written); False puts them under ``stop_gradient`` (sigma_hat^2 then trains only sigma^2).
    """
    z, points = sample_points(field, key, rays, far)  # (N, M), (N, M, 3)
    n, m = z.shape
    sdf, rgb, sigma2 = field.query_batch(params, points.reshape(n * m, 3))
    return composite_rays(field, rays, z, points, sdf.reshape(n, m), rgb.reshape(n, m, 3), sigma2.reshape(n, m), far, geometry_in_sigma2)


def sample_points(field, key, rays, far: float):
    """The sample depths and points of a batch of N rays (``sample_depths`` per ray). -> z (N, M), points (N, M, 3)."""
    cfg = field.cfg
    keys = jax.random.split(key, rays.depth.shape[0])
    depth = jnp.where(jnp.isfinite(rays.depth), rays.depth, 0.0)
    z = jax.vmap(lambda k, d: sample_depths(k, d, far, cfg.n_stratified, cfg.n_importance, cfg.truncation, cfg.jitter_band))(keys, depth)
    return z, rays.origins[:, None, :] + z[:, :, None] * rays.directions[:, None, :]


def composite_rays(field, rays, z, points, sdf, rgb, sigma2, far: float, geometry_in_sigma2: bool = True) -> Rendered:
    """The field's values at a batch's samples composited (weights, colour, depth, sigma_hat^2, the
    observed and free-space masks). z: (N, M), points: (N, M, 3), sdf: (N, M) truncation units, rgb:
    (N, M, 3), sigma2: (N, M). -> Rendered."""
    cfg = field.cfg
    depth = jnp.where(jnp.isfinite(rays.depth), rays.depth, 0.0)
    weights = jax.vmap(lambda s, zz: ray_weights(s, zz, cfg.sharpness, cfg.truncation))(sdf, z)
    color, rendered_depth = jax.vmap(composite)(weights, z, rgb)
    lo = jnp.asarray(field.hash_spec.bound_min, jnp.float32)
    hi = lo + jnp.asarray(field.hash_spec.bound_extent, jnp.float32)
    observed = jax.vmap(lambda zz, d, p: observed_samples(zz, d, p, cfg.truncation, far, lo, hi))(z, depth, points)
    sigma_weights = weights if geometry_in_sigma2 else jax.lax.stop_gradient(weights)
    sigma2_hat = jax.vmap(composite_sigma2)(sigma_weights, sigma2, observed)
    inside = jnp.all((points >= lo[None, None, :]) & (points <= hi[None, None, :]), axis=-1)
    miss_free = (rays.depth < 0)[:, None] & (z <= far) & inside
    return Rendered(rgb=color, depth=rendered_depth, sigma2=sigma2_hat, z=z, sdf=sdf, weights=weights, observed=observed, miss_free=miss_free)
