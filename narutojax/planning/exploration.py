"""What the "efficient" planner adds to the paper's targets (planning.variant="efficient"; ours).

- Observation counts (``observe_counts``): every step the planner casts a coarse grid of the
  camera's rays through the MAP (its SDF volume) from the pose; each voxel a ray crosses before its
  first map surface (SDF <= 0), within ``far``, counts one observation (once per step). A ray that
  meets no surface observes the free space it crosses. "Unknown" = count 0 (SPEC section 8);
  sigma^2 stays the paper's surface uncertainty. With ``planning.counts_from="sensor"``
  (``observe_counts_sensed``) the same grid of pixels is cast by the simulator instead and each ray
  observes the voxels up to its MEASURED range: where the young map is still free in front of real
  geometry (low furniture, a door frame), the map's rays run on through it and count the unseen
  space behind as observed, so it never becomes a frontier.
- Retirement (``retired``): a target voxel observed ``retire_after`` times whose sigma^2 has not
  dropped below ``retire_ratio`` of its value at its first observation is no target any more
  (e.g. spurious surface behind an opening, where rays return nothing and sigma^2 never learns).
- Pending targets: a surface voxel observed within the last ``pending_steps`` steps is no target
  until then; its sigma^2 drops only after map updates have trained on those frames, and until
  they have, every replan would pick a goal next to the last one for the same targets (an apartment
  run: 85 of its 98 revisited goals lay within 0.5 m of the goal just before).
- Frontiers (``frontier``): unknown voxels next to a known free voxel (count > 0, map SDF above
  the agent's clearance) are targets whatever the map's SDF sign there, with the initial sigma^2:
  the network fills unseen space in as solid or free, so without them unexplored rooms stop being
  targets.
- Egress on the map (``open_to_outside``): a lattice point from which at least ``open_dirs`` of the
  four horizontal axis directions run through observed free space (count > 0, map SDF > 0) out of
  the bound. The simulator's egress guard refuses a move that ends where most of a horizontal band
  of rays escapes; above the walls of a scan without a ceiling the map is free all the way across,
  so shortest paths would fly over the walls and be refused there. Unobserved space never counts as
  open (a young map knows little), so it stays explorable.
Kernels are for one ray and vmapped; everything is fixed-shape and jit-able.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from narutojax.mapping.frame import MISS_DEPTH

from .volumes import Volumes, six_neighbours


def view_pixels(intrinsics, width: int, height: int, n_u: int, n_v: int):
    """The camera pixels nearest an n_u x n_v grid of the image (the sensed observation rays).
    -> (flat pixel indices (n_u n_v,) int32 row-major, camera-frame directions (n_u n_v, 3), z = 1)."""
    fx, fy, cx, cy = intrinsics
    u = np.clip(np.round((np.arange(n_u) + 0.5) * (width / n_u) - 0.5), 0, width - 1)
    v = np.clip(np.round((np.arange(n_v) + 0.5) * (height / n_v) - 0.5), 0, height - 1)
    uu, vv = np.meshgrid(u, v, indexing="xy")
    index = (vv * width + uu).astype(np.int32).reshape(-1)
    dirs = np.stack([(uu - cx) / fx, (vv - cy) / fy, np.ones_like(uu)], axis=-1).reshape(-1, 3).astype(np.float32)
    return index, dirs


def view_directions(intrinsics, width: int, height: int, n_u: int, n_v: int):
    """Camera-frame directions (z = 1) of an n_u x n_v grid of pixel centres. -> (n_u n_v, 3)."""
    fx, fy, cx, cy = intrinsics
    u = (jnp.arange(n_u, dtype=jnp.float32) + 0.5) * (width / n_u) - 0.5
    v = (jnp.arange(n_v, dtype=jnp.float32) + 0.5) * (height / n_v) - 0.5
    uu, vv = jnp.meshgrid(u, v, indexing="xy")
    return jnp.stack([(uu - cx) / fx, (vv - cy) / fy, jnp.ones_like(uu)], axis=-1).reshape(-1, 3)


def count_ray_directions(hfov_deg: float, vfov_deg: float, n_u: int, n_v: int):
    """The observation counts' rays of the planner's camera model: an n_u x n_v grid of pixel centres
    spanning ``hfov_deg`` x ``vfov_deg`` (``view_directions`` of that pinhole). -> (n_u n_v, 3), z = 1."""
    half_u, half_v = np.tan(np.radians(hfov_deg) / 2), np.tan(np.radians(vfov_deg) / 2)
    return view_directions((n_u / (2 * half_u), n_v / (2 * half_v), n_u / 2 - 0.5, n_v / 2 - 0.5), n_u, n_v, n_u, n_v)


def _ray_lattice(vol: Volumes, origin, unit_direction, far: float, n_samples: int):
    """The samples every far / n_samples along a unit ray and their voxels: -> (t (n_samples,),
    flat voxel indices (n_samples,) int32, inside (n_samples,) bool: the ray has not left the lattice yet)."""
    t = (jnp.arange(n_samples, dtype=jnp.float32) + 0.5) * (far / n_samples)
    pts = origin[None, :] + t[:, None] * unit_direction[None, :]
    dims = jnp.array(vol.shape, jnp.int32)
    idx = jnp.round((pts - vol.origin[None, :]) / vol.voxel).astype(jnp.int32)
    inside = jnp.all((idx >= 0) & (idx < dims[None, :]), axis=1)
    idx = jnp.clip(idx, 0, dims[None, :] - 1)
    flat = (idx[:, 0] * dims[1] + idx[:, 1]) * dims[2] + idx[:, 2]
    return t, flat, inside & (jnp.cumsum(~inside) == 0)


def ray_voxels(vol: Volumes, origin, direction, far: float, n_samples: int):
    """Voxels one ray observes on the map: samples every far / n_samples along the unit direction
    until the first sample with map SDF <= 0 (that one included: the surface is seen). origin,
    direction: (3,) -> flat voxel indices (n_samples,) int32, valid (n_samples,) bool."""
    _, flat, inside = _ray_lattice(vol, origin, direction / jnp.linalg.norm(direction), far, n_samples)
    solid = vol.sdf.reshape(-1)[flat] <= 0.0
    before = jnp.cumsum(solid) - solid  # surfaces met before this sample
    return flat, inside & (before == 0)


def observe_counts(counts, first_sigma2, vol: Volumes, pose, dirs_cam, far: float, n_samples: int):
    """Add one step's observations. counts: (X, Y, Z) int32, first_sigma2: (X, Y, Z) (sigma^2 at the
    first observation, 0 before), pose: (4, 4), dirs_cam: (R, 3) -> (counts, first_sigma2)."""
    dirs = dirs_cam @ pose[:3, :3].T
    flat, valid = jax.vmap(lambda d: ray_voxels(vol, pose[:3, 3], d, far, n_samples))(dirs)
    return add_observations(counts, first_sigma2, vol, flat, valid)


def sensed_ray_voxels(vol: Volumes, origin, direction, depth, far: float, n_samples: int):
    """Voxels one ray of the sensor observes: samples every far / n_samples along the unit direction
    up to its measured range plus half a voxel (the surface voxel is seen). origin, direction: (3,)
    (direction as cast: camera z = 1, so the range is depth x |direction|); depth: () z-depth as in
    ``mapping.frame`` (> 0 a return, 0 invalid: observes nothing, ``MISS_DEPTH`` no return: free up
    to far) -> flat voxel indices (n_samples,) int32, valid (n_samples,) bool."""
    norm = jnp.linalg.norm(direction)
    t, flat, inside = _ray_lattice(vol, origin, direction / norm, far, n_samples)
    reach = jnp.where(depth == MISS_DEPTH, far, jnp.where(depth > 0.0, depth * norm + 0.5 * vol.voxel, 0.0))
    return flat, inside & (t <= reach)


def add_observations(counts, first_sigma2, vol: Volumes, flat, valid):
    """One step's observed voxels (flat indices (R, S) with valid (R, S)) counted once each.
    -> (counts (X, Y, Z) int32, first_sigma2 (X, Y, Z))."""
    seen = jnp.zeros((counts.size,), bool).at[flat.reshape(-1)].max(valid.reshape(-1)).reshape(counts.shape)
    first = seen & (counts == 0)
    return counts + seen.astype(counts.dtype), jnp.where(first, vol.uncertainty, first_sigma2)


def observe_counts_sensed(counts, first_sigma2, vol: Volumes, pose, dirs_cam, depth, far: float, n_samples: int):
    """``observe_counts`` from the sensor's depths of the same rays: dirs_cam (R, 3) camera-frame
    directions (z = 1) of the pixels the simulator cast at ``pose`` (4, 4), depth (R,) their depths.
    -> (counts, first_sigma2)."""
    dirs = dirs_cam @ pose[:3, :3].T
    flat, valid = jax.vmap(lambda d, z: sensed_ray_voxels(vol, pose[:3, 3], d, z, far, n_samples))(dirs, depth)
    return add_observations(counts, first_sigma2, vol, flat, valid)


def retired(counts, first_sigma2, vol: Volumes, retire_after: int, retire_ratio: float):
    """(X, Y, Z) bool: observed ``retire_after`` times and sigma^2 still >= retire_ratio of its first value."""
    return (counts >= retire_after) & (vol.uncertainty >= retire_ratio * first_sigma2)


def frontier(counts, vol: Volumes, clearance: float):
    """(X, Y, Z) bool: unknown voxels (count 0) with a 6-neighbour that is known free (count > 0 and
    map SDF > clearance)."""
    known_free = (counts > 0) & (vol.sdf > clearance)
    return (counts == 0) & six_neighbours(known_free)


def target_values(counts, first_sigma2, vol: Volumes, band: float, clearance: float, retire_after: int, retire_ratio: float, pending=None, seen_halving: float = 0.0):
    """The efficient planner's target values: sigma^2 on surface-band voxels that have not retired and
    are not ``pending`` ((X, Y, Z) bool or None: observed so recently that the map has not learnt
    from those frames yet), and on frontier voxels, 0 elsewhere. seen_halving > 0: a surface voxel
    observed n times is worth sigma^2 / (1 + n / seen_halving) (its surface is in the keyframes
    already; what is left is the map's learning, not coverage). -> (values (X, Y, Z), frontier (X, Y, Z) bool)."""
    surface = (vol.sdf >= 0.0) & (vol.sdf < band) & ~retired(counts, first_sigma2, vol, retire_after, retire_ratio)
    if pending is not None:
        surface = surface & ~pending
    front = frontier(counts, vol, clearance)
    value = vol.uncertainty
    if seen_halving > 0:  # frontier and never-observed voxels have count 0: undiscounted
        value = value / (1.0 + counts.astype(value.dtype) / seen_halving)
    return jnp.where(surface | front, value, 0.0), front


def open_to_outside(counts, vol: Volumes, open_dirs: int):
    """(X, Y, Z) bool: lattice points with at least ``open_dirs`` of the four horizontal axis
    directions (+x, -x, +y, -y) known free up to the bound's side, the point itself included
    (``open_dirs`` <= 0: none)."""
    if open_dirs <= 0:
        return jnp.zeros(vol.sdf.shape, bool)
    known_free = (counts > 0) & (vol.sdf > 0.0)
    n_open = jnp.zeros(vol.sdf.shape, jnp.int32)
    for axis in (0, 1):
        # all known free from here to the high / low end of the axis
        up = jnp.flip(jnp.cumprod(jnp.flip(known_free, axis).astype(jnp.int32), axis=axis), axis)
        down = jnp.cumprod(known_free.astype(jnp.int32), axis=axis)
        n_open = n_open + up + down
    return n_open >= open_dirs
