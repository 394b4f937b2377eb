"""SDF and uncertainty volumes at voxel centres over the bound, and lookup kernels (SPEC section 5).

The lattice: ``n_a = floor(extent_a / voxel + 1e-3) + 1`` points per axis ``a`` at
``bound[a, 0] + i * voxel``, so every point lies inside the bound (office0's bound
[[-2.2,2.6],[-3.4,2.1],[-1.4,2.0]] gives 49 x 56 x 35). The SDF is in metres, positive in free space.

Lookups are trilinear; coordinates outside the lattice are clamped onto it (the collision
kernel treats points outside the bound as colliding).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from narutojax.bounds import check_bound, lattice_shape


@struct.dataclass
class Volumes:
    """SDF (metres) and uncertainty (sigma^2) sampled on the voxel lattice.

    sdf: (X, Y, Z); uncertainty: (X, Y, Z); origin: (3,) position of voxel (0, 0, 0);
    bound: (3, 2); voxel: lattice spacing in metres (static).
    """

    sdf: jax.Array
    uncertainty: jax.Array
    origin: jax.Array
    bound: jax.Array
    voxel: float = struct.field(pytree_node=False, default=0.1)

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.sdf.shape)


def _concrete_bound(bound) -> np.ndarray:
    return check_bound(bound, "volumes")


def grid_shape(bound, voxel: float) -> tuple[int, int, int]:
    """Lattice size per axis for a bound (3, 2) and a voxel size -> (X, Y, Z) (``bounds.lattice_shape``)."""
    return lattice_shape(_concrete_bound(bound), voxel, "volumes")


def voxel_centres(bound, voxel: float) -> np.ndarray:
    """All lattice points of a bound, (X, Y, Z, 3) float32, indexing 'ij'."""
    arr = _concrete_bound(bound)
    axes = [arr[a, 0] + voxel * np.arange(n) for a, n in enumerate(grid_shape(arr, voxel))]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).astype(np.float32)


def volumes_from_arrays(sdf, uncertainty, bound, voxel: float) -> Volumes:
    """Wrap lattice arrays (X, Y, Z) as Volumes; shapes must match ``grid_shape(bound, voxel)``."""
    arr = _concrete_bound(bound)
    shape = grid_shape(arr, voxel)
    sdf = jnp.asarray(sdf, jnp.float32)
    uncertainty = jnp.asarray(uncertainty, jnp.float32)
    if tuple(sdf.shape) != shape or tuple(uncertainty.shape) != shape:
        raise ValueError(
            f"volumes: sdf {tuple(sdf.shape)} / uncertainty {tuple(uncertainty.shape)} must have shape {shape} for bound {arr.tolist()} and voxel {voxel}"
        )
    return Volumes(
        sdf=sdf,
        uncertainty=uncertainty,
        origin=jnp.asarray(arr[:, 0], jnp.float32),
        bound=jnp.asarray(arr, jnp.float32),
        voxel=float(voxel),
    )


def make_volumes(sdf_fn, unc_fn, bound, voxel: float, chunk: int = 65536, sdf_scale: float = 1.0) -> Volumes:
    """Evaluate batched fields on the lattice (jit-able; bound must be concrete).

    sdf_fn, unc_fn: points (N, 3) -> (N,); sdf_scale multiplies sdf_fn's output to get metres
    (0.1 for the mapper's SDF in truncation units). Evaluated in chunks of ``chunk`` points
    (``lax.map``) to bound memory. -> Volumes.
    """
    arr = _concrete_bound(bound)
    shape = grid_shape(arr, voxel)
    points = jnp.asarray(voxel_centres(arr, voxel).reshape(-1, 3))
    n = points.shape[0]
    chunk = max(1, min(int(chunk), n))
    n_chunks = -(-n // chunk)
    padded = jnp.concatenate([points, jnp.broadcast_to(points[:1], (n_chunks * chunk - n, 3))], axis=0)

    def evaluate(block):
        return jnp.asarray(sdf_fn(block), jnp.float32) * sdf_scale, jnp.asarray(unc_fn(block), jnp.float32)

    sdf, unc = jax.lax.map(evaluate, padded.reshape(n_chunks, chunk, 3))
    return Volumes(
        sdf=sdf.reshape(-1)[:n].reshape(shape),
        uncertainty=unc.reshape(-1)[:n].reshape(shape),
        origin=jnp.asarray(arr[:, 0], jnp.float32),
        bound=jnp.asarray(arr, jnp.float32),
        voxel=float(voxel),
    )


# ----------------------------------------------------------------------------- lookups (one point)


def grid_index(vol: Volumes, x):
    """Continuous lattice coordinates of a point. x: (3,) -> (3,)."""
    return (x - vol.origin) / vol.voxel


def trilinear(grid, u):
    """Trilinear interpolation of grid (X, Y, Z) at continuous index u: (3,) -> (); clamped to the lattice."""
    dims = jnp.array(grid.shape, jnp.float32)
    u = jnp.clip(u, 0.0, dims - 1.0)
    i0 = jnp.clip(jnp.floor(u), 0.0, jnp.maximum(dims - 2.0, 0.0))
    f = u - i0
    i0 = i0.astype(jnp.int32)
    i1 = jnp.minimum(i0 + 1, jnp.array(grid.shape, jnp.int32) - 1)
    x0, y0, z0 = i0[0], i0[1], i0[2]
    x1, y1, z1 = i1[0], i1[1], i1[2]
    fx, fy, fz = f[0], f[1], f[2]
    c00 = grid[x0, y0, z0] * (1 - fx) + grid[x1, y0, z0] * fx
    c10 = grid[x0, y1, z0] * (1 - fx) + grid[x1, y1, z0] * fx
    c01 = grid[x0, y0, z1] * (1 - fx) + grid[x1, y0, z1] * fx
    c11 = grid[x0, y1, z1] * (1 - fx) + grid[x1, y1, z1] * fx
    c0 = c00 * (1 - fy) + c10 * fy
    c1 = c01 * (1 - fy) + c11 * fy
    return c0 * (1 - fz) + c1 * fz


def nearest_index(u, shape):
    """Index of the nearest lattice point to continuous index u (3,), clamped into a lattice of
    ``shape`` (X, Y, Z). -> (3,) int32."""
    return jnp.clip(jnp.round(u), 0.0, jnp.array(shape, jnp.float32) - 1.0).astype(jnp.int32)


def nearest(grid, u):
    """Value of the nearest lattice point to continuous index u: (3,) -> (); clamped to the lattice."""
    idx = nearest_index(u, grid.shape)
    return grid[idx[0], idx[1], idx[2]]


def sdf_at(vol: Volumes, x):
    """Trilinear SDF (metres) at a point. x: (3,) -> ()."""
    return trilinear(vol.sdf, grid_index(vol, x))


def uncertainty_at(vol: Volumes, x):
    """Trilinear uncertainty at a point. x: (3,) -> ()."""
    return trilinear(vol.uncertainty, grid_index(vol, x))


def in_bound(vol: Volumes, x):
    """Whether a point lies inside the bound (closed box). x: (3,) -> () bool."""
    return jnp.all((x >= vol.bound[:, 0]) & (x <= vol.bound[:, 1]))


def point_free(vol: Volumes, x, radius):
    """A sphere of ``radius`` at x is free on the map: inside the bound and SDF > radius. x: (3,) -> () bool."""
    return in_bound(vol, x) & (sdf_at(vol, x) > radius)


def segment_samples(max_length: float, spacing: float) -> int:
    """Samples per segment (both ends included) so that consecutive samples of a segment of
    length <= max_length are at most ``spacing`` apart."""
    return int(math.ceil(max_length / spacing - 1e-9)) + 1


def segment_free(vol: Volumes, a, b, radius, n_samples: int):
    """A sphere of ``radius`` moving from a to b stays free on the map (SPEC 5: collision where
    SDF <= radius). Samples ``n_samples`` evenly from a to b (both included, checked in that
    order, i.e. from a toward b). a, b: (3,) -> () bool."""
    t = jnp.linspace(0.0, 1.0, n_samples)
    pts = a[None, :] + t[:, None] * (b - a)[None, :]
    return jnp.all(jax.vmap(lambda p: point_free(vol, p, radius))(pts))


# ----------------------------------------------------------------------------- targets


def surface_mask(vol: Volumes, band: float):
    """Voxels where uncertainty counts: 0 <= SDF < band (as the reference). -> (X, Y, Z) bool."""
    return (vol.sdf >= 0.0) & (vol.sdf < band)


def target_uncertainty(vol: Volumes, band: float):
    """Uncertainty that counts for targets: sigma^2 where 0 <= SDF < band, else 0. -> (X, Y, Z)."""
    return jnp.where(surface_mask(vol, band), vol.uncertainty, 0.0)


def six_neighbours(mask):
    """(X, Y, Z) bool -> (X, Y, Z) bool: voxels with a 6-neighbour (along the axes) in ``mask``; the
    lattice's outside counts as False."""
    p = jnp.pad(mask, 1)
    return p[:-2, 1:-1, 1:-1] | p[2:, 1:-1, 1:-1] | p[1:-1, :-2, 1:-1] | p[1:-1, 2:, 1:-1] | p[1:-1, 1:-1, :-2] | p[1:-1, 1:-1, 2:]
