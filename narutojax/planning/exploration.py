"""What the "efficient" planner adds to the paper's targets (planning.variant="efficient"; ours).

- Observation counts (``observe_counts``): every step the planner casts a coarse grid of the
  camera's rays through the MAP (its SDF volume) from the pose; each voxel a ray crosses before its
  first map surface (SDF <= 0), within ``far``, counts one observation (once per step). A ray that
  meets no surface observes the free space it crosses. "Unknown" = count 0 (SPEC section 8);
  sigma^2 stays the paper's surface uncertainty.
- Retirement (``retired``): a target voxel observed ``retire_after`` times whose sigma^2 has not
  dropped below ``retire_ratio`` of its value at its first observation is no target any more
  (e.g. spurious surface behind an opening, where rays return nothing and sigma^2 never learns).
- Frontiers (``frontier``): unknown voxels next to a known free voxel (count > 0, map SDF above
  the agent's clearance) are targets whatever the map's SDF sign there, with the initial sigma^2:
  the network fills unseen space in as solid or free, so without them unexplored rooms stop being
  targets.
Kernels are for one ray and vmapped; everything is fixed-shape and jit-able.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .volumes import Volumes


def view_directions(intrinsics, width: int, height: int, n_u: int, n_v: int):
    """Camera-frame directions (z = 1) of an n_u x n_v grid of pixel centres. -> (n_u n_v, 3)."""
    fx, fy, cx, cy = intrinsics
    u = (jnp.arange(n_u, dtype=jnp.float32) + 0.5) * (width / n_u) - 0.5
    v = (jnp.arange(n_v, dtype=jnp.float32) + 0.5) * (height / n_v) - 0.5
    uu, vv = jnp.meshgrid(u, v, indexing="xy")
    return jnp.stack([(uu - cx) / fx, (vv - cy) / fy, jnp.ones_like(uu)], axis=-1).reshape(-1, 3)


def ray_voxels(vol: Volumes, origin, direction, far: float, n_samples: int):
    """Voxels one ray observes on the map: samples every far / n_samples along the unit direction
    until the first sample with map SDF <= 0 (that one included: the surface is seen). origin,
    direction: (3,) -> flat voxel indices (n_samples,) int32, valid (n_samples,) bool."""
    d = direction / jnp.linalg.norm(direction)
    t = (jnp.arange(n_samples, dtype=jnp.float32) + 0.5) * (far / n_samples)
    pts = origin[None, :] + t[:, None] * d[None, :]
    dims = jnp.array(vol.shape, jnp.int32)
    idx = jnp.round((pts - vol.origin[None, :]) / vol.voxel).astype(jnp.int32)
    inside = jnp.all((idx >= 0) & (idx < dims[None, :]), axis=1)
    idx = jnp.clip(idx, 0, dims[None, :] - 1)
    flat = (idx[:, 0] * dims[1] + idx[:, 1]) * dims[2] + idx[:, 2]
    solid = vol.sdf.reshape(-1)[flat] <= 0.0
    before = jnp.cumsum(solid) - solid  # surfaces met before this sample
    return flat, inside & (before == 0) & (jnp.cumsum(~inside) == 0)


def observe_counts(counts, first_sigma2, vol: Volumes, pose, dirs_cam, far: float, n_samples: int):
    """Add one step's observations. counts: (X, Y, Z) int32, first_sigma2: (X, Y, Z) (sigma^2 at the
    first observation, 0 before), pose: (4, 4), dirs_cam: (R, 3) -> (counts, first_sigma2)."""
    dirs = dirs_cam @ pose[:3, :3].T
    flat, valid = jax.vmap(lambda d: ray_voxels(vol, pose[:3, 3], d, far, n_samples))(dirs)
    seen = jnp.zeros((counts.size,), bool).at[flat.reshape(-1)].max(valid.reshape(-1)).reshape(counts.shape)
    first = seen & (counts == 0)
    return counts + seen.astype(counts.dtype), jnp.where(first, vol.uncertainty, first_sigma2)


def retired(counts, first_sigma2, vol: Volumes, retire_after: int, retire_ratio: float):
    """(X, Y, Z) bool: observed ``retire_after`` times and sigma^2 still >= retire_ratio of its first value."""
    return (counts >= retire_after) & (vol.uncertainty >= retire_ratio * first_sigma2)


def frontier(counts, vol: Volumes, clearance: float):
    """(X, Y, Z) bool: unknown voxels (count 0) with a 6-neighbour that is known free (count > 0 and
    map SDF > clearance)."""
    known_free = (counts > 0) & (vol.sdf > clearance)
    pad = jnp.pad(known_free, 1)
    near = (
        pad[2:, 1:-1, 1:-1] | pad[:-2, 1:-1, 1:-1] | pad[1:-1, 2:, 1:-1] | pad[1:-1, :-2, 1:-1] | pad[1:-1, 1:-1, 2:] | pad[1:-1, 1:-1, :-2]
    )
    return (counts == 0) & near


def target_values(counts, first_sigma2, vol: Volumes, band: float, clearance: float, retire_after: int, retire_ratio: float):
    """The efficient planner's target values: sigma^2 on surface-band voxels that have not retired and
    on frontier voxels, 0 elsewhere. -> (values (X, Y, Z), frontier (X, Y, Z) bool)."""
    surface = (vol.sdf >= 0.0) & (vol.sdf < band) & ~retired(counts, first_sigma2, vol, retire_after, retire_ratio)
    front = frontier(counts, vol, clearance)
    return jnp.where(surface | front, vol.uncertainty, 0.0), front
