"""Reachability filtering (paper section 3.3): voxels the agent cannot get within one step of
leave the uncertainty aggregation.

Two definitions (``PlanningConfig.reachability``):
- ``"rrt"``: the paper's. A full-volume RRT is grown from the agent (``reach_max_nodes``,
  ``reach_max_iters``); a voxel farther than ``reach_radius`` (one step, 0.1 m) from every node
  is unreachable. With a few 10^4 nodes this covers only part of the free space (the reference
  grows trees of up to one iteration per voxel on a GPU), and the surface voxels that matter lie
  within centimetres of obstacles, where random trees are sparse.
- ``"lattice"`` (default): the dense limit of that tree on the voxel lattice. Nodes are the free
  lattice points (SDF > agent_radius + collision_margin, off the lattice's outermost layer) connected to the agent by steps of one voxel (0.1 m = one
  RRT step) along the axes; on such an edge the trilinear SDF is linear, so the 2 cm segment
  check passes exactly when both ends are free. The seeds are the lattice points within one step
  of the agent with a free segment from it. A voxel is reachable when it lies within
  ``reach_radius`` of a node or of the agent. Deterministic, complete on the lattice, and a
  flood fill of a few hundred dilations.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp

from narutojax.config import PlanningConfig

from .rrt import Tree, clearance, grow_tree
from .volumes import Volumes, segment_free, segment_samples, six_neighbours


def _offsets(radius: float, voxel: float):
    """Integer lattice offsets o with |o| * voxel <= radius. -> python list of (3,) tuples."""
    r = int(math.ceil(radius / voxel - 1e-6))
    rng = range(-r, r + 1)
    return [(i, j, k) for i in rng for j in rng for k in rng if math.sqrt(i * i + j * j + k * k) * voxel <= radius + 1e-6]


def _box_offsets(radius: float, voxel: float):
    """Offsets from a point's nearest lattice point that cover every voxel within ``radius`` of the point."""
    m = int(math.floor(radius / voxel + 0.5 + 1e-6))
    rng = range(-m, m + 1)
    return [(i, j, k) for i in rng for j in rng for k in rng]


def _shift(mask, offset):
    """out[x] = mask[x - offset] (False where that falls outside). mask: (X, Y, Z) bool."""
    out = mask
    for axis, o in enumerate(offset):
        if o == 0:
            continue
        n = out.shape[axis]
        pad = [(0, 0)] * 3
        pad[axis] = (o, 0) if o > 0 else (0, -o)
        sl = [slice(None)] * 3
        sl[axis] = slice(0, n) if o > 0 else slice(-o, n - o)
        out = jnp.pad(out, pad)[tuple(sl)]
    return out


def dilate(mask, radius: float, voxel: float):
    """Voxels within ``radius`` of a True voxel (lattice distance). (X, Y, Z) bool -> same."""
    out = mask
    for o in _offsets(radius, voxel):
        if o != (0, 0, 0):
            out = out | _shift(mask, o)
    return out


def near_point_mask(vol: Volumes, point, radius: float):
    """Voxels within ``radius`` of a point. point: (3,) -> (X, Y, Z) bool."""
    return nodes_to_mask(
        Tree(nodes=point[None, :], parents=jnp.full((1,), -1, jnp.int32), count=jnp.int32(1), overflow=jnp.bool_(False)),
        vol,
        radius,
    )


def nodes_to_mask(tree: Tree, vol: Volumes, radius: float):
    """Voxels within ``radius`` of some valid tree node. -> (X, Y, Z) bool."""
    offsets = jnp.array(_box_offsets(radius, vol.voxel), jnp.int32)
    dims = jnp.array(vol.sdf.shape, jnp.int32)
    size = int(vol.sdf.size)

    def cells(p, valid):
        ijk = jnp.round((p - vol.origin) / vol.voxel).astype(jnp.int32)[None, :] + offsets
        centre = vol.origin[None, :] + ijk * vol.voxel
        ok = (
            valid
            & jnp.all((ijk >= 0) & (ijk < dims[None, :]), axis=1)
            & (jnp.linalg.norm(centre - p[None, :], axis=1) <= radius + 1e-6)
        )
        flat = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
        return jnp.where(ok, flat, size)

    flat = jax.vmap(cells)(tree.nodes, tree.valid).reshape(-1)
    return jnp.zeros((size,), bool).at[flat].set(True, mode="drop").reshape(vol.sdf.shape)


def rrt_reachability_mask(key, vol: Volumes, start, cfg: PlanningConfig):
    """The paper's filter from a full-volume RRT. start: (3,) -> (X, Y, Z) bool reachable."""
    tree = grow_tree(key, vol, start, cfg, cfg.reach_max_nodes, cfg.reach_max_iters)
    return nodes_to_mask(tree, vol, cfg.reach_radius)


UNREACHED = 2**30  # lattice_distance of a voxel the flood fill never reached


def lattice_seeds(vol: Volumes, start, cfg: PlanningConfig, exclude=None, free=None):
    """The flood fill's seeds: free lattice points within one step of ``start`` (3,) with a free
    segment from it, not in ``exclude`` ((X, Y, Z) bool or None). free: ``free_lattice(vol, cfg,
    exclude)`` when the caller has it, or None. -> (X, Y, Z) bool."""
    if free is None:
        free = free_lattice(vol, cfg, exclude)
    n_check = segment_samples(cfg.rrt_step, cfg.collision_step)
    offsets = jnp.array(_box_offsets(cfg.rrt_step, vol.voxel), jnp.int32)
    base = jnp.round((start - vol.origin) / vol.voxel).astype(jnp.int32)
    ijk = base[None, :] + offsets
    dims = jnp.array(vol.sdf.shape, jnp.int32)
    centre = vol.origin[None, :] + ijk * vol.voxel
    inside = jnp.all((ijk >= 0) & (ijk < dims[None, :]), axis=1)
    close = jnp.linalg.norm(centre - start[None, :], axis=1) <= cfg.rrt_step + 1e-6
    link = jax.vmap(lambda c: segment_free(vol, start, c, clearance(cfg), n_check))(centre)
    flat = jnp.where(inside & close & link, (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2], vol.sdf.size)
    return jnp.zeros((vol.sdf.size,), bool).at[flat].set(True, mode="drop").reshape(vol.sdf.shape) & free


def free_lattice(vol: Volumes, cfg: PlanningConfig, exclude=None):
    """Lattice points the fill may visit: map SDF > the agent's clearance, not on the lattice's
    outermost layer (it lies in the bound's margin around the mesh: outside the building, or above
    the walls of a scan without a ceiling; goals there are never free either, ``goal_is_free``), and
    not in ``exclude`` ((X, Y, Z) bool or None, e.g. ``exploration.open_to_outside``). -> (X, Y, Z) bool."""
    free = jnp.pad((vol.sdf > clearance(cfg))[1:-1, 1:-1, 1:-1], 1)
    return free if exclude is None else free & ~exclude


def lattice_distance(vol: Volumes, start, cfg: PlanningConfig, dilations_per_check: int = 8, exclude=None):
    """Geodesic distance on the free lattice (see the module doc), in one-voxel axis steps from the
    nearest seed: breadth-first layers of the flood fill, ``UNREACHED`` where it never gets.
    start: (3,) -> (X, Y, Z) int32. Times ``vol.voxel`` it is the length of the shortest 6-connected
    lattice path, at most sqrt(3) times the free-space geodesic (the staircase of a diagonal).
    exclude: (X, Y, Z) bool lattice points left out of the fill, or None."""
    free = free_lattice(vol, cfg, exclude)
    seeds = lattice_seeds(vol, start, cfg, exclude, free)

    def grow(carry):  # dilations_per_check one-voxel steps along the axes, staying on free lattice points
        def one(_, c):
            m, dist, layer = c
            grown = (m | six_neighbours(m)) & free
            return grown, jnp.where(grown & ~m, layer + 1, dist), layer + 1

        return jax.lax.fori_loop(0, dilations_per_check, one, carry)

    def cond(c):
        return c[3]

    def body(c):
        mask, dist, layer, _ = c
        new, dist, layer = grow((mask, dist, layer))
        return new, dist, layer, jnp.any(new != mask)

    dist0 = jnp.where(seeds, 0, UNREACHED).astype(jnp.int32)
    _, dist, _, _ = jax.lax.while_loop(cond, body, (seeds, dist0, jnp.int32(0), jnp.bool_(True)))
    return dist


def lattice_reachability_mask(vol: Volumes, start, cfg: PlanningConfig, dilations_per_check: int = 8):
    """Flood fill of the free lattice from the agent (see the module doc). start: (3,) -> (X, Y, Z) bool."""
    return reach_from_distance(vol, lattice_distance(vol, start, cfg, dilations_per_check), start, cfg)


def reach_from_distance(vol: Volumes, dist, start, cfg: PlanningConfig):
    """The lattice reachability mask from a ``lattice_distance`` field (X, Y, Z) int32: voxels within
    ``reach_radius`` of a reached lattice point or of the agent (3,). -> (X, Y, Z) bool."""
    return dilate(dist < UNREACHED, cfg.reach_radius, vol.voxel) | near_point_mask(vol, start, cfg.reach_radius)


@functools.partial(jax.jit, static_argnames=("cfg",))
def reachability_mask(key, vol: Volumes, start, cfg: PlanningConfig):
    """Reachable voxels from the agent by ``cfg.reachability`` ("lattice" or "rrt").
    key: PRNG key (used by "rrt"); start: (3,) -> (X, Y, Z) bool."""
    start = jnp.asarray(start, jnp.float32)
    if cfg.reachability == "rrt":
        return rrt_reachability_mask(key, vol, start, cfg)
    if cfg.reachability == "lattice":
        return lattice_reachability_mask(vol, start, cfg)
    raise ValueError(f"planning.reachability must be 'lattice' or 'rrt', got {cfg.reachability!r}")
