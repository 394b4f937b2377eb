"""Shortest paths on the free lattice (ours; ``planning.path_planner = "lattice"``).

The paper plans each path with an E-RRT. On a multi-room map a random tree that reaches a goal
behind a wall can take a long detour (an apartment run moved 14.8 m for a goal 1.9 m away and
never got closer), and the goal score cannot know the cost of travel before the tree is grown.
The lattice reachability flood fill already visits every free lattice point in breadth-first
layers from the agent; ``reachability.lattice_distance`` keeps the layer index, a geodesic
distance field. From it:

1. ``descend``: from the goal's lattice point down the field to a seed (one axis step a layer,
   ties toward the agent), then the agent: a 6-connected lattice path, every edge free on the map
   (on an axis edge between two free lattice points the trilinear SDF is linear).
2. ``shortcut``: greedy string pulling, from each corner to the farthest of the next ``window``
   lattice points with a free segment (checked every ``collision_step``, as the E-RRT's).
3. ``resample``: the corners at most ``rrt_step`` apart, the path buffer the motion follows.

Deterministic, optimal on the lattice up to the shortcut, and it fails only where the goal's
lattice point was never reached (such a goal is not offered by the efficient goal search).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from narutojax.config import PlanningConfig

from .reachability import UNREACHED, lattice_distance
from .rrt import PlanResult, clearance
from .volumes import Volumes, grid_index, nearest_index, segment_free, segment_samples

SHORTCUT_WINDOW = 64  # lattice points ahead that one shortcut step tries (6.4 m of lattice path at 0.1 m)
_AXIS_STEPS = ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1))


def voxel_index(vol: Volumes, point):
    """Nearest lattice index of a point (3,), clipped into the lattice. -> (3,) int32."""
    return nearest_index(grid_index(vol, point), vol.shape)


def distance_at(dist, vol: Volumes, point):
    """The lattice distance field (X, Y, Z) int32 at a point's nearest lattice index. -> () int32."""
    i = voxel_index(vol, point)
    return dist[i[0], i[1], i[2]]


def descend(dist, vol: Volumes, start, goal, capacity: int):
    """The lattice path from ``goal`` (3,) down the distance field to layer 0, reversed and led by
    ``start`` (3,): points[0] = start, points[1] the seed, ..., points[count - 1] the goal's lattice
    point. Ties between equal neighbours go to the one pointing most toward the start.
    -> points (capacity, 3) padded with the last, count () int32, ok () bool (the goal was reached
    by the fill and the path fits)."""
    dims = jnp.array(vol.sdf.shape, jnp.int32)
    steps = jnp.array(_AXIS_STEPS, jnp.int32)
    g = voxel_index(vol, goal)
    depth = dist[g[0], g[1], g[2]]
    ok = (depth < UNREACHED) & (depth + 2 <= capacity)
    n = jnp.where(ok, depth + 1, 1)  # lattice points goal ... seed

    def body(k, c):
        cur, chain = c
        nb = cur[None, :] + steps
        inside = jnp.all((nb >= 0) & (nb < dims[None, :]), axis=1)
        nbc = jnp.clip(nb, 0, dims[None, :] - 1)
        d = jnp.where(inside, dist[nbc[:, 0], nbc[:, 1], nbc[:, 2]], UNREACHED)
        toward = jnp.sum(steps * (start - (vol.origin + cur * vol.voxel)).astype(jnp.float32)[None, :], axis=1)
        best = jnp.argmin(jnp.where(d == dist[cur[0], cur[1], cur[2]] - 1, -toward, jnp.inf))
        nxt = jnp.where(k < n, nbc[best], cur)
        return nxt, chain.at[k].set(jnp.where(k < n, nxt, chain[k - 1]))

    chain0 = jnp.zeros((capacity, 3), jnp.int32).at[0].set(g)
    _, chain = jax.lax.fori_loop(1, capacity, body, (g, chain0))
    # chain[0] = goal ... chain[n - 1] = seed; reverse into start, seed, ..., goal
    j = jnp.arange(capacity)
    src = jnp.clip(n - j, 0, capacity - 1)  # points[j] = chain[n - j] for 1 <= j <= n
    lattice_pts = vol.origin[None, :] + chain[src].astype(jnp.float32) * vol.voxel
    count = n + 1
    points = jnp.where((j == 0)[:, None], start[None, :], lattice_pts)
    points = jnp.where((j >= count)[:, None], points[count - 1][None, :], points)
    return points, count.astype(jnp.int32), ok


def shortcut(vol: Volumes, points, count, cfg: PlanningConfig, window: int = SHORTCUT_WINDOW):
    """Greedy string pulling of a path whose consecutive points are joined by free segments:
    from each corner, jump to the farthest of the next ``window`` points reachable by one free
    segment. points: (N, 3), count: () int32 -> corners (N, 3) padded with the last, n_corners
    () int32, ok () bool (every jump found a free segment)."""
    cap = points.shape[0]
    n_check = segment_samples((window + 2) * vol.voxel, cfg.collision_step)  # a jump spans <= window path edges, each <= one voxel (the start's and the goal's <= sqrt(3) / 2 voxel more)
    ahead = jnp.arange(1, window + 1)

    def cond(c):
        i, _, _, ok = c
        return (i < count - 1) & ok

    def body(c):
        i, corners, m, ok = c
        j = jnp.minimum(i + ahead, count - 1)
        free = jax.vmap(lambda q: segment_free(vol, points[i], q, clearance(cfg), n_check))(points[j])
        far = jnp.max(jnp.where(free, j, -1))
        return jnp.maximum(far, i), corners.at[m].set(points[jnp.maximum(far, 0)]), m + 1, far > i

    corners0 = jnp.broadcast_to(points[0], (cap, 3)).at[0].set(points[0])
    i, corners, m, ok = jax.lax.while_loop(cond, body, (jnp.int32(0), corners0, jnp.int32(1), jnp.bool_(True)))
    last = corners[jnp.maximum(m - 1, 0)]
    corners = jnp.where((jnp.arange(cap) >= m)[:, None], last[None, :], corners)
    return corners, m.astype(jnp.int32), ok & (i >= count - 1)


def resample(corners, n_corners, step: float, capacity: int):
    """Points along the polyline of the first ``n_corners`` corners (N, 3), at most ``step`` apart
    (each segment cut into equal parts), corners included. -> path (capacity, 3) padded with the
    last point, length () int32, fits () bool."""
    n = corners.shape[0]
    seg = corners[1:] - corners[:-1]
    used = jnp.arange(n - 1) < n_corners - 1
    parts = jnp.where(used, jnp.maximum(1, jnp.ceil(jnp.linalg.norm(seg, axis=1) / step - 1e-6)), 0).astype(jnp.int32)
    ends = jnp.cumsum(parts)
    total = ends[-1]
    k = jnp.arange(capacity)
    s = jnp.clip(jnp.searchsorted(ends, k, side="left"), 0, n - 2)
    frac = (k - (ends[s] - parts[s])) / jnp.maximum(parts[s], 1)
    path = corners[s] + frac[:, None] * seg[s]
    path = jnp.where((k == 0)[:, None], corners[0][None, :], path)
    length = jnp.minimum(total + 1, capacity)
    path = jnp.where((k >= length)[:, None], corners[n_corners - 1][None, :], path)
    return path, length.astype(jnp.int32), total + 1 <= capacity


@functools.partial(jax.jit, static_argnames=("cfg",))
def lattice_plan(vol: Volumes, dist, start, goal, cfg: PlanningConfig) -> PlanResult:
    """A shortest lattice path from ``start`` to ``goal`` (3,) on a ``lattice_distance`` field from
    ``start`` (X, Y, Z) int32, shortcut and resampled (module doc). -> PlanResult (n_nodes: lattice
    points on the unshortened path, iterations: corners)."""
    start = jnp.asarray(start, jnp.float32)
    goal = jnp.asarray(goal, jnp.float32)
    capacity = cfg.max_path_len
    points, count, reached = descend(dist, vol, start, goal, capacity)
    # the goal itself, where it is off its lattice point
    off = jnp.linalg.norm(points[count - 1] - goal) > 1e-6
    count = jnp.where(reached & off & (count < capacity), count + 1, count)
    points = jnp.where((jnp.arange(capacity) >= count - 1)[:, None] & reached, goal[None, :], points)
    corners, n_corners, pulled = shortcut(vol, points, count, cfg)
    path, length, fits = resample(corners, n_corners, cfg.rrt_step, capacity)
    ok = reached & pulled & fits
    return PlanResult(
        path=jnp.where(ok, path, jnp.broadcast_to(start, path.shape)),
        path_length=jnp.where(ok, length, 1).astype(jnp.int32),
        success=ok,
        n_nodes=jnp.where(reached, count, 0).astype(jnp.int32),
        iterations=n_corners,
        attempts=jnp.int32(1),
        overflow=(distance_at(dist, vol, goal) < UNREACHED) & ~(reached & fits),
    )


@functools.partial(jax.jit, static_argnames=("cfg",))
def plan_on_lattice(vol: Volumes, start, goal, cfg: PlanningConfig) -> PlanResult:
    """``lattice_plan`` with the distance field computed here. start, goal: (3,) -> PlanResult."""
    start = jnp.asarray(start, jnp.float32)
    return lattice_plan(vol, lattice_distance(vol, start, cfg), start, goal, cfg)

