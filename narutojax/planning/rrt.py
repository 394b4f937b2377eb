"""E-RRT (paper section 3.3 and supplementary): a jitted RRT with a fixed-capacity node array.

Each iteration (one ``lax.while_loop`` step):
1. ``rrt_direct_line``: extend from the NEWEST node straight toward the goal, adding every
   collision-free step (RRT-Connect's CONNECT); reaching the goal ends the search.
2. Otherwise sample a free point in the bound (``rrt_sample_tries`` uniform candidates, the
   first where the agent is free), find its nearest node (one masked batched distance over all
   nodes) and extend toward it by up to ``rrt_extend_steps`` steps ("fast tree"; off: one
   step), adding every collision-free intermediate node. A new node within one step of the goal
   whose segment to the goal is free ends the search.
A segment is free when the agent sphere is free (SDF > agent_radius + collision_margin, inside
the bound) at samples at most ``collision_step`` apart, checked from the tree TOWARD the new
node / goal (the reference checks them backwards from the goal and lets paths cross walls).
The 3 cm default margin covers the trilinear SDF of a 0.1 m distance volume overestimating the
clearance near convex edges and thin legs (up to 2 cm measured over 100 seeded pairs per preset,
experiments/rrt_ablation.py), and the dip between two samples 2 cm apart inside a cell
(|d^2 f / dt^2| <= 4 / voxel for a 1-Lipschitz SDF, so the dip is <= h^2 / (2 voxel) = 2 mm).
Steps are ``rrt_step`` long, the last one of a line may be shorter.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
from flax import struct

from narutojax.config import PlanningConfig

from .volumes import Volumes, point_free, segment_free, segment_samples


@struct.dataclass
class Tree:
    """nodes: (N, 3); parents: (N,) int32 (-1: root); count: () int32 nodes in use (the
    validity mask is ``arange(N) < count``); overflow: () bool, growth stopped at capacity."""

    nodes: jax.Array
    parents: jax.Array
    count: jax.Array
    overflow: jax.Array

    @property
    def valid(self):
        return jnp.arange(self.nodes.shape[0]) < self.count


@struct.dataclass
class PlanResult:
    """path: (P, 3) start ... goal, padded with the goal; path_length: () int32 points used;
    success: () bool; n_nodes: () int32 tree size; iterations: () int32 loop iterations (of the
    last attempt); attempts: () int32; overflow: () bool (tree capacity or path buffer hit)."""

    path: jax.Array
    path_length: jax.Array
    success: jax.Array
    n_nodes: jax.Array
    iterations: jax.Array
    attempts: jax.Array
    overflow: jax.Array


def clearance(cfg: PlanningConfig) -> float:
    """The map SDF a free agent position needs: agent_radius + collision_margin (metres)."""
    return cfg.agent_radius + cfg.collision_margin


def failed_plan(start, max_path_len: int) -> PlanResult:
    """A PlanResult with no path (the start repeated), no success and zero counters. start: (3,)."""
    return PlanResult(
        path=jnp.broadcast_to(start, (max_path_len, 3)),
        path_length=jnp.int32(1),
        success=jnp.bool_(False),
        n_nodes=jnp.int32(0),
        iterations=jnp.int32(0),
        attempts=jnp.int32(0),
        overflow=jnp.bool_(False),
    )


def init_tree(start, capacity: int) -> Tree:
    """A tree holding only the root. start: (3,) -> Tree with ``capacity`` slots."""
    nodes = jnp.zeros((capacity, 3), jnp.float32).at[0].set(jnp.asarray(start, jnp.float32))
    return Tree(nodes=nodes, parents=jnp.full((capacity,), -1, jnp.int32), count=jnp.int32(1), overflow=jnp.bool_(False))


def nearest_node(tree: Tree, point):
    """Index of the valid node nearest to point (one batched masked distance). point: (3,) -> () int32."""
    n = tree.nodes  # per-column arithmetic: a reduction over the size-3 axis is ~5x slower on CPU
    d2 = (n[:, 0] - point[0]) ** 2 + (n[:, 1] - point[1]) ** 2 + (n[:, 2] - point[2]) ** 2
    return jnp.argmin(jnp.where(tree.valid, d2, jnp.inf)).astype(jnp.int32)


def sample_free_point(key, vol: Volumes, cfg: PlanningConfig):
    """A uniform point of the bound where the agent is free (first of rrt_sample_tries
    candidates; the last candidate if none is). -> (3,)."""
    lo, hi = vol.bound[:, 0], vol.bound[:, 1]
    cand = lo[None, :] + jax.random.uniform(key, (cfg.rrt_sample_tries, 3)) * (hi - lo)[None, :]
    free = jax.vmap(lambda p: point_free(vol, p, clearance(cfg)))(cand)
    return cand[jnp.where(jnp.any(free), jnp.argmax(free), cfg.rrt_sample_tries - 1)]


def extend_line(tree: Tree, vol: Volumes, parent, target, max_steps: int, cfg: PlanningConfig):
    """Add nodes from node ``parent`` toward ``target``: steps of rrt_step (the last one ends at
    the target if it is within max_steps steps), kept while every segment so far is free.

    Needs count + max_steps <= capacity. -> (tree, n_added () int32, reached () bool)."""
    step = cfg.rrt_step
    n_check = segment_samples(step, cfg.collision_step)
    q = tree.nodes[parent]
    delta = target - q
    dist = jnp.linalg.norm(delta)
    unit = delta / jnp.maximum(dist, 1e-12)
    length = jnp.minimum(dist, max_steps * step)
    n_need = jnp.clip(jnp.ceil(length / step - 1e-6), 0, max_steps).astype(jnp.int32)
    i = jnp.arange(max_steps)
    pts = q[None, :] + unit[None, :] * jnp.minimum(step * (i + 1), length)[:, None]
    prev = jnp.concatenate([q[None, :], pts[:-1]], axis=0)
    free = jax.vmap(lambda a, b: segment_free(vol, a, b, clearance(cfg), n_check))(prev, pts)
    keep = jnp.cumprod((free & (i < n_need)).astype(jnp.int32))
    n_added = jnp.sum(keep).astype(jnp.int32)
    parents = jnp.where(i == 0, parent, tree.count + i - 1).astype(jnp.int32)
    tree = tree.replace(
        nodes=jax.lax.dynamic_update_slice(tree.nodes, pts.astype(jnp.float32), (tree.count, 0)),
        parents=jax.lax.dynamic_update_slice(tree.parents, parents, (tree.count,)),
        count=tree.count + n_added,
    )
    reached = (n_added == n_need) & (dist <= max_steps * step)
    return tree, n_added, reached


def _direct_steps(vol: Volumes, cfg: PlanningConfig) -> int:
    """Steps of the longest straight line in the bound (static)."""
    extent = [(n - 1) * vol.voxel for n in vol.sdf.shape]
    return max(1, int(math.ceil(math.sqrt(sum(e * e for e in extent)) / cfg.rrt_step)) + 1)


def _random_extension(key, tree: Tree, vol: Volumes, cfg: PlanningConfig):
    max_steps = cfg.rrt_extend_steps if cfg.rrt_fast_tree else 1
    sample = sample_free_point(key, vol, cfg)
    return extend_line(tree, vol, nearest_node(tree, sample), sample, max_steps, cfg)


def _check(cfg: PlanningConfig):
    if not (cfg.rrt_step > 0 and cfg.collision_step > 0 and cfg.rrt_extend_steps >= 1 and cfg.rrt_sample_tries >= 1):
        raise ValueError(
            f"planning: need rrt_step > 0, collision_step > 0, rrt_extend_steps >= 1, rrt_sample_tries >= 1, got "
            f"{cfg.rrt_step}, {cfg.collision_step}, {cfg.rrt_extend_steps}, {cfg.rrt_sample_tries}"
        )


def _search(key, vol: Volumes, start, goal, cfg: PlanningConfig):
    """The goal-directed E-RRT loop. -> (tree, success, leaf index, iterations)."""
    _check(cfg)
    max_steps = cfg.rrt_extend_steps if cfg.rrt_fast_tree else 1
    n_direct = _direct_steps(vol, cfg)
    block = max_steps + (n_direct if cfg.rrt_direct_line else 0)  # most nodes one iteration adds
    capacity = cfg.rrt_max_nodes
    if capacity < block + 1:
        raise ValueError(f"planning.rrt_max_nodes={capacity} is below one extension ({block} nodes) + the root")
    n_check = segment_samples(cfg.rrt_step, cfg.collision_step)

    def cond(state):
        tree, _, it, success, _ = state
        return (~success) & (it < cfg.rrt_max_iters) & (tree.count + block <= capacity)

    def body(state):
        tree, key, it, _, _ = state
        key, k_sample = jax.random.split(key)
        success, leaf = jnp.bool_(False), jnp.int32(-1)
        if cfg.rrt_direct_line:
            tree, _, success = extend_line(tree, vol, tree.count - 1, goal, n_direct, cfg)
            leaf = tree.count - 1

        def random_branch(tree):
            old = tree.count
            tree, n_added, _ = _random_extension(k_sample, tree, vol, cfg)
            idx = old + jnp.arange(max_steps)
            new = tree.nodes[jnp.clip(idx, 0, capacity - 1)]
            close = (jnp.arange(max_steps) < n_added) & (jnp.linalg.norm(new - goal[None, :], axis=1) <= cfg.rrt_step + 1e-6)
            link = close & jax.vmap(lambda a: segment_free(vol, a, goal, clearance(cfg), n_check))(new)
            return tree, jnp.any(link), idx[jnp.argmax(link)].astype(jnp.int32)

        tree, success, leaf = jax.lax.cond(success, lambda t: (t, success, leaf.astype(jnp.int32)), random_branch, tree)
        return tree, key, it + 1, success, leaf

    tree = init_tree(start, capacity)
    # a start already within one step of the goal, with a free segment, needs no search
    at_goal = (jnp.linalg.norm(goal - start) <= cfg.rrt_step + 1e-6) & segment_free(vol, start, goal, clearance(cfg), n_check)
    state = (tree, key, jnp.int32(0), at_goal, jnp.int32(0))
    tree, _, it, success, leaf = jax.lax.while_loop(cond, body, state)
    tree = tree.replace(overflow=(~success) & (tree.count + block > capacity))
    return tree, success, leaf, it


def extract_path(tree: Tree, leaf, goal, max_len: int):
    """Root-to-leaf node positions, plus the goal when the leaf is not at it.

    -> path (max_len, 3) padded with its last point, length () int32, complete () bool (False
    when the path does not fit)."""

    def cond(c):
        i, cur, _ = c
        return (cur >= 0) & (i < max_len)

    def body(c):
        i, cur, chain = c
        return i + 1, tree.parents[cur], chain.at[i].set(cur)

    depth, rest, chain = jax.lax.while_loop(cond, body, (jnp.int32(0), leaf.astype(jnp.int32), jnp.zeros((max_len,), jnp.int32)))
    j = jnp.arange(max_len)
    src = jnp.clip(depth - 1 - j, 0, max_len - 1)
    path = tree.nodes[chain[src]]
    need_goal = jnp.linalg.norm(tree.nodes[leaf] - goal) > 1e-6
    length = depth + need_goal.astype(jnp.int32)
    last = jnp.where(need_goal, goal, tree.nodes[leaf])
    path = jnp.where((j >= depth)[:, None], last[None, :], path)
    complete = (rest < 0) & (length <= max_len)
    return path, jnp.minimum(length, max_len).astype(jnp.int32), complete


@functools.partial(jax.jit, static_argnames=("cfg",))
def plan(key, vol: Volumes, start, goal, cfg: PlanningConfig) -> PlanResult:
    """One E-RRT plan on the map. start, goal: (3,) -> PlanResult (path from start to goal)."""
    start = jnp.asarray(start, jnp.float32)
    goal = jnp.asarray(goal, jnp.float32)
    tree, success, leaf, it = _search(key, vol, start, goal, cfg)
    path, length, complete = extract_path(tree, jnp.maximum(leaf, 0), goal, cfg.max_path_len)
    ok = success & complete
    return PlanResult(
        path=jnp.where(ok, path, jnp.broadcast_to(start, path.shape)),
        path_length=jnp.where(ok, length, 1).astype(jnp.int32),
        success=ok,
        n_nodes=tree.count,
        iterations=it,
        attempts=jnp.int32(1),
        overflow=tree.overflow | (success & ~complete),
    )


@functools.partial(jax.jit, static_argnames=("cfg",))
def plan_with_retry(key, vol: Volumes, start, goal, cfg: PlanningConfig) -> PlanResult:
    """``plan``, and up to ``plan_retries`` more times with fresh keys while it fails."""
    start = jnp.asarray(start, jnp.float32)
    goal = jnp.asarray(goal, jnp.float32)

    def cond(c):
        res, _ = c
        return (~res.success) & (res.attempts <= cfg.plan_retries)

    def body(c):
        res, key = c
        key, sub = jax.random.split(key)
        again = plan(sub, vol, start, goal, cfg)
        return again.replace(attempts=res.attempts + 1), key

    res, _ = jax.lax.while_loop(cond, body, (failed_plan(start, cfg.max_path_len), key))
    return res


@functools.partial(jax.jit, static_argnames=("cfg", "capacity", "iterations"))
def grow_tree(key, vol: Volumes, start, cfg: PlanningConfig, capacity: int, iterations: int) -> Tree:
    """Full-volume RRT (no goal): random extensions until ``iterations`` or the capacity. start: (3,) -> Tree."""
    _check(cfg)
    max_steps = cfg.rrt_extend_steps if cfg.rrt_fast_tree else 1
    if capacity < max_steps + 1:
        raise ValueError(f"grow_tree: capacity {capacity} is below one extension ({max_steps} nodes) + the root")

    def cond(c):
        tree, _, it = c
        return (it < iterations) & (tree.count + max_steps <= capacity)

    def body(c):
        tree, key, it = c
        key, sub = jax.random.split(key)
        tree, _, _ = _random_extension(sub, tree, vol, cfg)
        return tree, key, it + 1

    tree, _, _ = jax.lax.while_loop(cond, body, (init_tree(jnp.asarray(start, jnp.float32), capacity), key, jnp.int32(0)))
    return tree.replace(overflow=tree.count + max_steps > capacity)
