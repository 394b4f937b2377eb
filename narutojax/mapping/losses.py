"""Mapping losses (paper Eqs. 3-7 and Eq. 8, Co-SLAM's implementation; SPEC section 4).

With N rays of M samples, observed depth D (valid: finite and > 0), truncation tr (metres) and
s the SDF in truncation units:

- rgb: mean over N x 3 of c (c_hat - c)^2, c = 1 on rays with valid depth and ``w_rgb_no_depth``
  without (a weight on the squared error; Co-SLAM multiplies both colours by it, i.e. squares it);
- depth: mean over valid rays of (d_hat - D)^2;
- band samples |z - D| <= tr of valid rays: sdf = sum (z + s tr - D)^2 / (N M), times
  1 - N_band / (N_front + N_band);
- front samples z < D - tr: free-space = sum (s - 1)^2 / (N M), times 1 - N_front / (N_front + N_band)
  (Co-SLAM divides both by all N M samples, masked ones included); with ``miss_free_space`` (ours)
  the samples of missed rays inside the bound count as front samples too (no surface where a ray
  returned nothing; rays without any return stay out of the depth, band and uncertainty terms);
- smoothness: squared forward differences of the raw hash features on a random lattice, summed
  and divided by the lattice size (Co-SLAM);
- uncertainty (Kendall, paper Eq. 8): mean over valid rays of
  (d_hat - D)^2 / (2 sigma_hat^2) + 0.5 log sigma_hat^2, per ray (not an M x M broadcast), with
  sigma_hat^2 composited over the observed samples only (``render.observed_samples``).
  ``MappingConfig.kendall_geometry`` (default True, the paper): the term trains the geometry too,
  through d_hat and the weights inside sigma_hat^2 (Eq. 8 is the paper's depth loss). False: d_hat
  and those weights are under ``stop_gradient`` and the term trains only the uncertainty (grid or
  net); the geometry then learns depth from the plain depth loss alone.
  The plain depth loss (Co-SLAM's, weight ``w_depth``) is kept beside Eq. 8 in both forms
  (``w_depth=0`` gives the paper's "Eq. 8 replaces it"; docs/DEVIATIONS.md).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from narutojax.mapping import encoding
from narutojax.mapping.render import Rendered


def valid_depth(depth) -> jax.Array:
    """(N,) -> (N,) bool: depth finite and > 0."""
    return jnp.isfinite(depth) & (depth > 0)


def _masked_mean(values, mask) -> jax.Array:
    return jnp.sum(jnp.where(mask, values, 0.0)) / jnp.maximum(jnp.sum(mask), 1)


def rgb_loss(rgb_hat, rgb, depth, w_no_depth: float) -> jax.Array:
    """rgb_hat, rgb: (N, 3), depth: (N,) -> ()."""
    weight = jnp.where(valid_depth(depth), 1.0, w_no_depth)[:, None]
    return jnp.mean(weight * (rgb_hat - rgb) ** 2)


def depth_loss(depth_hat, depth) -> jax.Array:
    """depth_hat, depth: (N,) -> ()."""
    valid = valid_depth(depth)
    safe = jnp.where(valid, depth, 0.0)
    return _masked_mean((depth_hat - safe) ** 2, valid)


def sdf_masks(z, depth, truncation: float, miss_free=None):
    """The samples the band SDF and free-space losses take, and their sample-count balance.

    z: (N, M), depth: (N,); miss_free: (N, M) bool or None -> (front (N, M) bool, band (N, M) bool,
    d (N, 1) the depth (0 where invalid), free_balance (), band_balance ()): ``sdf_losses`` divides
    each term's sum of squares by N M and multiplies it by its balance."""
    valid = valid_depth(depth)
    d = jnp.where(valid, depth, 0.0)[:, None]
    front = (z < d - truncation) & valid[:, None]
    if miss_free is not None:
        front = front | miss_free
    band = (jnp.abs(z - d) <= truncation) & valid[:, None]
    n_front = jnp.sum(front).astype(jnp.float32)
    n_band = jnp.sum(band).astype(jnp.float32)
    total = jnp.maximum(n_front + n_band, 1.0)
    return front, band, d, 1.0 - n_front / total, 1.0 - n_band / total


def sdf_losses(z, sdf, depth, truncation: float, miss_free=None) -> tuple[jax.Array, jax.Array]:
    """Band SDF and free-space losses (already weighted by the sample-count balance).

    z: (N, M), sdf: (N, M) truncation units, depth: (N,); miss_free: (N, M) bool or None, samples
    of missed rays that count as free space (front samples) -> (sdf_loss (), free_loss ()).
    """
    front, band, d, free_balance, band_balance = sdf_masks(z, depth, truncation, miss_free)
    n_all = z.size
    free = jnp.sum(jnp.where(front, (sdf - 1.0) ** 2, 0.0)) / n_all * free_balance
    band_loss = jnp.sum(jnp.where(band, (z + sdf * truncation - d) ** 2, 0.0)) / n_all * band_balance
    return band_loss, free


def uncertainty_loss(depth_hat, sigma2_hat, depth, train_geometry: bool = True) -> jax.Array:
    """Kendall depth-uncertainty loss (Eq. 8). depth_hat, sigma2_hat, depth: (N,) -> ().

    train_geometry: gradient flows into depth_hat (Eq. 8 as written); False: only into sigma2_hat.
    """
    valid = valid_depth(depth)
    d_hat = depth_hat if train_geometry else jax.lax.stop_gradient(depth_hat)
    err2 = (d_hat - jnp.where(valid, depth, 0.0)) ** 2
    per_ray = err2 / (2.0 * sigma2_hat) + 0.5 * jnp.log(sigma2_hat)
    return _masked_mean(per_ray, valid)


def smoothness_lattice(key, bound, n: int, spacing: float, margin: float) -> jax.Array:
    """A random axis-aligned lattice of n^3 points, ``spacing`` apart, inside ``bound`` (3, 2).

    Its corner is uniform in [lo + margin, hi - margin - (n - 1) spacing] per axis (clamped when the
    bound is smaller than the lattice; points are clipped to the bound). -> (n, n, n, 3).
    """
    bound = jnp.asarray(bound, jnp.float32)
    lo, hi = bound[:, 0], bound[:, 1]
    slack = jnp.maximum(hi - lo - (n - 1) * spacing - 2.0 * margin, 0.0)
    corner = lo + margin + jax.random.uniform(key, (3,), jnp.float32) * slack
    ticks = jnp.arange(n, dtype=jnp.float32) * spacing
    grid = jnp.stack(jnp.meshgrid(ticks, ticks, ticks, indexing="ij"), axis=-1)  # (n, n, n, 3)
    return jnp.clip(corner[None, None, None, :] + grid, lo[None, None, None, :], hi[None, None, None, :])


def smoothness_loss(hash_spec: encoding.HashGridSpec, table, lattice) -> jax.Array:
    """Feature smoothness of the hash grid on a lattice. lattice: (n, n, n, 3) -> ()."""
    n = lattice.shape[0]
    # materialised: else XLA recomputes the features (forward) and their cotangent (backward) per use
    feats = encoding.materialised(encoding.hash_encode_batch(hash_spec, table, lattice.reshape(-1, 3))).reshape(n, n, n, -1)
    tv_x = jnp.sum((feats[1:] - feats[:-1]) ** 2)
    tv_y = jnp.sum((feats[:, 1:] - feats[:, :-1]) ** 2)
    tv_z = jnp.sum((feats[:, :, 1:] - feats[:, :, :-1]) ** 2)
    return (tv_x + tv_y + tv_z) / (n**3)


def mapping_losses(cfg, rendered: Rendered, rays) -> dict:
    """All per-batch terms but smoothness. cfg: MappingConfig, rays: RayBatch -> dict of ()."""
    sdf_loss, free_loss = sdf_losses(rendered.z, rendered.sdf, rays.depth, cfg.truncation, rendered.miss_free if cfg.miss_free_space else None)
    return {
        "rgb": rgb_loss(rendered.rgb, rays.rgb, rays.depth, cfg.w_rgb_no_depth),
        "depth": depth_loss(rendered.depth, rays.depth),
        "sdf": sdf_loss,
        "free": free_loss,
        "uncertainty": uncertainty_loss(rendered.depth, rendered.sigma2, rays.depth, cfg.kendall_geometry),
    }


def total_loss(cfg, terms: dict) -> jax.Array:
    """Weighted sum of the terms (keys rgb, depth, sdf, free, smooth, uncertainty)."""
    return (
        cfg.w_rgb * terms["rgb"]
        + cfg.w_depth * terms["depth"]
        + cfg.w_sdf * terms["sdf"]
        + cfg.w_free * terms["free"]
        + cfg.w_smooth * terms["smooth"]
        + cfg.w_uncertainty * terms["uncertainty"]
    )
