"""Uncertainty aggregation over the goal space (paper section 3.3, SPEC section 5).

Goal space: x, y every ``goal_xy_step`` from the bound's minimum corner, z at the bound's floor
plus ``goal_z_offsets`` (the efficient planner: ``efficient_goal_z_offsets``; clipped to the bound). Goals fall on the 0.1 m voxel lattice, so their
SDF tests read voxel values (nearest lookup, as the reference).

Targets: the top-k most uncertain voxels that count (0 <= SDF < surface_band) and are reachable.
A goal-target pair counts when the target is valid, the goal is free (SDF >= goal_free_sdf at it
and its 6 lattice neighbours, and the neighbours lie inside the lattice, i.e. the goal is not on
the bound's border), min_goal_dist < |g - t| < max_goal_dist, and the segment is visible: the
SDF is > 0 at ``visibility_samples`` points evenly spaced from the goal to the target (both
included; nearest-voxel lookup by default, as the reference, or trilinear).
The visibility test, the expensive part, runs only on the pairs that pass the cheap tests,
compacted per batch of goals into ``pair_capacity`` of the batch's pairs (a batch with more falls
back to the dense computation; same result either way).
score(g) = sum of the uncertainties of the counted targets; the goal is the argmax over allowed
goals; its look-at points are its n_lookat most uncertain counted targets. The efficient planner
(ours) adds to this its target values, diminishing returns, travel cost, revisit discount, look-at
views and, optionally, a turning cost for the best few goals (``views.turn_factors``).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from narutojax.config import PlanningConfig

from .views import cover_views, turn_factors
from .volumes import Volumes, _concrete_bound, nearest, surface_mask, trilinear


def goal_layers(cfg: PlanningConfig) -> tuple:
    """The goal layers' heights above the bound's floor (metres): ``efficient_goal_z_offsets`` for the
    efficient planner where set, else ``goal_z_offsets``."""
    if cfg.variant == "efficient" and len(cfg.efficient_goal_z_offsets) > 0:
        return tuple(cfg.efficient_goal_z_offsets)
    return tuple(cfg.goal_z_offsets)


def search_config(cfg: PlanningConfig) -> PlanningConfig:
    """The config a goal search of ``cfg``'s variant runs with: the efficient planner's goal-target
    range ends at ``efficient_max_goal_dist`` where set (ours), the paper's at ``max_goal_dist``."""
    if cfg.variant == "efficient" and cfg.efficient_max_goal_dist > 0:
        return dataclasses.replace(cfg, max_goal_dist=cfg.efficient_max_goal_dist)
    return cfg


def goal_space(bound, cfg: PlanningConfig) -> np.ndarray:
    """Candidate goal positions of a bound (3, 2), at the heights of ``goal_layers(cfg)``.
    -> (G, 3) float32, ordered x, y, z ('ij')."""
    b = _concrete_bound(bound)
    layers = goal_layers(cfg)
    if not cfg.goal_xy_step > 0 or len(layers) == 0:
        raise ValueError(f"goal space: goal_xy_step must be > 0 and goal_z_offsets non-empty, got {cfg.goal_xy_step}, {layers}")
    axes = []
    for a in range(2):
        n = int(math.floor((b[a, 1] - b[a, 0]) / cfg.goal_xy_step + 1e-3)) + 1
        axes.append(b[a, 0] + cfg.goal_xy_step * np.arange(n))
    axes.append(np.clip(b[2, 0] + np.asarray(layers, np.float64), b[2, 0], b[2, 1]))
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3).astype(np.float32)


@struct.dataclass
class GoalSearchResult:
    """goal: (3,), goal_index: () int32, score: (), found: () bool (some allowed goal scores > 0);
    lookat: (L, 3), lookat_uncertainty: (L,), lookat_valid: (L,) bool, most uncertain first;
    scores: (G,) (disallowed goals -1), goal_free: (G,) bool;
    targets: (K, 3), target_uncertainty: (K,), target_valid: (K,) bool."""

    goal: jax.Array
    goal_index: jax.Array
    score: jax.Array
    found: jax.Array
    lookat: jax.Array
    lookat_uncertainty: jax.Array
    lookat_valid: jax.Array
    scores: jax.Array
    goal_free: jax.Array
    targets: jax.Array
    target_uncertainty: jax.Array
    target_valid: jax.Array


def select_targets(vol: Volumes, reachable, cfg: PlanningConfig, agent=None, values=None, target_cell: float = 0.0, spread_mask=None):
    """True top-k (lax.top_k) of the uncertainty that counts, among reachable voxels.

    reachable: (X, Y, Z) bool; agent: (3,) or None -> targets (K, 3) voxel centres, uncertainty
    (K,) (0 where invalid), valid (K,) bool. Every never-observed voxel keeps the same initial
    uncertainty, so ties are common; with ``agent`` given they are broken toward the agent (rank
    by sigma^2 - 1e-5 * distance in metres, far below any learned difference), else by index,
    which would pull all targets into one corner of the bound. values: (X, Y, Z) or None, target
    values to use instead of sigma^2 on the surface band (a voxel counts where its value is > 0).
    target_cell: metres (0: the plain top-k, the paper); > 0: each cube of this size on the lattice
    gives at most ``cfg.targets_per_cell`` of the k (the efficient planner: the targets spread over
    the scene, so a goal is scored by how many uncertain places it sees, not by one nearby patch).
    spread_mask: (X, Y, Z) bool or None (all): with target_cell > 0, only these voxels are capped per
    cube (e.g. the frontier: unexplored space spreads, learned surface uncertainty keeps its plain
    ranking); the k are the best of both."""
    if values is None:
        counts = surface_mask(vol, cfg.surface_band) & reachable
        values = vol.uncertainty
    else:
        counts = (values > 0.0) & reachable
    rank = values
    if agent is not None:
        grid = jnp.stack(jnp.meshgrid(*(jnp.arange(n, dtype=jnp.float32) for n in vol.sdf.shape), indexing="ij"), axis=-1)
        centres = vol.origin[None, None, None, :] + grid * vol.voxel
        rank = rank - 1e-5 * jnp.linalg.norm(centres - jnp.asarray(agent, jnp.float32)[None, None, None, :], axis=-1)
    flat = jnp.where(counts, rank, -jnp.inf).reshape(-1)
    per_cell = max(1, int(round(target_cell / vol.voxel))) if target_cell > 0 else 0
    k = min(spread_capacity(counts.shape, per_cell, cfg) if target_cell > 0 else cfg.top_k, flat.shape[0])
    if target_cell > 0:
        if spread_mask is None:
            index, ok = _spread_top_k(flat.reshape(counts.shape), k, per_cell, cfg.targets_per_cell)
        else:
            capped = spread_mask.reshape(-1)
            spread_index, spread_ok = _spread_top_k(jnp.where(capped, flat, -jnp.inf).reshape(counts.shape), k, per_cell, cfg.targets_per_cell)
            _, plain_index = jax.lax.top_k(jnp.where(capped, -jnp.inf, flat), k)
            both = jnp.concatenate([spread_index, plain_index])
            both_rank = jnp.concatenate([jnp.where(spread_ok, flat[spread_index], -jnp.inf), flat[plain_index]])
            _, pick = jax.lax.top_k(both_rank, k)
            index, ok = both[pick], both_rank[pick] > -jnp.inf
    else:
        _, index = jax.lax.top_k(flat, k)
        ok = True
    values = jnp.where(ok & counts.reshape(-1)[index], values.reshape(-1)[index], -jnp.inf)
    ijk = jnp.stack(jnp.unravel_index(index, vol.sdf.shape), axis=-1).astype(jnp.float32)
    valid = values > -jnp.inf
    return vol.origin[None, :] + ijk * vol.voxel, jnp.where(valid, values, 0.0), valid


def spread_capacity(dims, per_cell: int, cfg: PlanningConfig) -> int:
    """How many targets a spread search keeps on a lattice of ``dims`` (X, Y, Z) voxels with cubes of
    per_cell^3 voxels: ``cfg.efficient_top_k`` when > 0, ``cfg.top_k`` when 0, and when -1
    ``targets_per_cell`` for each cube's worth of the lattice's volume (prod(dims) / per_cell^3,
    rounded), never fewer than ``cfg.top_k``. -> int (static: the shapes under jit depend on it)."""
    if cfg.efficient_top_k >= 0:
        return int(cfg.efficient_top_k or cfg.top_k)
    cubes = math.prod(int(n) for n in dims) / per_cell**3
    return max(int(cfg.top_k), int(round(cubes * min(int(cfg.targets_per_cell), per_cell**3))))


def _spread_top_k(rank, k: int, per_cell: int, per_cell_k: int):
    """The k best ranks (X, Y, Z) when each cube of per_cell^3 voxels gives at most per_cell_k of
    them (the targets spread over the scene instead of piling up in the nearest unknown patch).
    Cubes are aligned to the lattice's origin; -inf ranks never count.
    -> flat indices (k,) int32, valid (k,) bool."""
    dims = rank.shape
    pad = [(0, (-n) % per_cell) for n in dims]
    cells = [(n + (-n) % per_cell) // per_cell for n in dims]
    blocks = jnp.pad(rank, pad, constant_values=-jnp.inf)
    flat_id = jnp.pad(jnp.arange(rank.size, dtype=jnp.int32).reshape(dims), pad)

    def to_cells(a):
        a = a.reshape(cells[0], per_cell, cells[1], per_cell, cells[2], per_cell)
        return a.transpose(0, 2, 4, 1, 3, 5).reshape(-1, per_cell**3)
    blocks, flat_id = to_cells(blocks), to_cells(flat_id)
    m = min(per_cell_k, per_cell**3)
    best, where = jax.lax.top_k(blocks, m)
    cand_rank = best.reshape(-1)
    cand_id = jnp.take_along_axis(flat_id, where, axis=1).reshape(-1)
    _, pick = jax.lax.top_k(cand_rank, min(k, cand_rank.shape[0]))
    index, ok = cand_id[pick], jnp.isfinite(cand_rank[pick])
    if index.shape[0] < k:  # fewer candidates than k: pad with invalid slots
        index = jnp.concatenate([index, jnp.zeros((k - index.shape[0],), jnp.int32)])
        ok = jnp.concatenate([ok, jnp.zeros((k - ok.shape[0],), bool)])
    return index, ok


def goal_is_free(vol: Volumes, goal, cfg: PlanningConfig):
    """SDF >= goal_free_sdf at the goal and its 6 lattice neighbours, all inside the lattice. goal: (3,) -> () bool."""
    u = (goal - vol.origin) / vol.voxel
    dims = jnp.array(vol.sdf.shape, jnp.float32)
    interior = jnp.all(u >= 1.0 - 1e-3) & jnp.all(u <= dims - 2.0 + 1e-3)
    offsets = jnp.concatenate([jnp.zeros((1, 3)), jnp.eye(3), -jnp.eye(3)], axis=0)
    values = jax.vmap(lambda o: nearest(vol.sdf, u + o))(offsets)
    return interior & jnp.all(values >= cfg.goal_free_sdf)


def segment_visible(vol: Volumes, goal, target, cfg: PlanningConfig, clip: bool = True):
    """SDF > 0 at visibility_samples points from goal to target (both included). (3,), (3,) -> () bool.

    clip=False skips clamping the nearest-voxel indices (valid when both ends lie in the lattice)."""
    t = jnp.linspace(0.0, 1.0, cfg.visibility_samples)
    u = ((goal - vol.origin) / vol.voxel)[None, :] + t[:, None] * ((target - goal) / vol.voxel)[None, :]
    if cfg.visibility_lookup == "trilinear":
        return jnp.all(jax.vmap(lambda q: trilinear(vol.sdf, q))(u) > 0.0)
    # nearest voxel: one gather per sample from a flat "SDF > 0" grid
    dims = jnp.array(vol.sdf.shape, jnp.int32)
    idx = jnp.round(u).astype(jnp.int32)
    if clip:
        idx = jnp.clip(idx, 0, dims[None, :] - 1)
    flat = (idx[:, 0] * dims[1] + idx[:, 1]) * dims[2] + idx[:, 2]
    return jnp.all((vol.sdf > 0.0).reshape(-1)[flat])


def line_of_sight(vol: Volumes, position, points, cfg: PlanningConfig):
    """Whether the map shows a clear line from ``position`` (3,) to within one voxel of each point
    (L, 3): ``segment_visible`` to the point pulled back one voxel toward ``position`` (a look-at
    point sits on or in a surface, so its own voxel may read SDF <= 0). -> (L,) bool."""

    def one(point):
        delta = point - position
        dist = jnp.linalg.norm(delta)
        end = point - delta * (vol.voxel / jnp.maximum(dist, 1e-6))
        return (dist <= vol.voxel) | segment_visible(vol, position, end, cfg)

    return jax.vmap(one)(points)


def pair_counts(vol: Volumes, goal, goal_ok, target, target_valid, cfg: PlanningConfig):
    """Whether one goal-target pair counts (goal_ok: the goal is free and allowed). -> () bool."""
    dist = jnp.linalg.norm(target - goal)
    in_range = (dist > cfg.min_goal_dist) & (dist < cfg.max_goal_dist)
    return goal_ok & target_valid & in_range & segment_visible(vol, goal, target, cfg)


def view_cover(goal, targets, counted, value, cfg: PlanningConfig, n_views: int):
    """The targets that at most ``n_views`` views from ``goal`` see (``views.cover_views``; the
    efficient planner's look-at selection, ours). goal: (3,), targets: (K, 3), counted: (K,) bool,
    value: (K,) -> (K,) bool covered and counted."""
    return cover_views(goal, targets, counted, value, cfg, n_views)[0]


def visible_value_scores(vol: Volumes, goals, goal_ok, targets, target_unc, target_valid, cfg: PlanningConfig, region_size: float = 0.0):
    """Each goal's summed value of the targets it sees (paper Eq. 10 before travel and weights), in
    batches of ``cfg.goal_batch`` goals. goals: (G, 3), goal_ok: (G,) bool (False: scores 0);
    targets: (K, 3), target_unc: (K,) their values, target_valid: (K,) bool; region_size as in
    ``goal_search`` (0: the plain sum). Visibility (``segment_visible``) is cast only for the pairs
    that pass the cheap tests (range, validity) while they fit ``cfg.pair_capacity`` of a batch's
    pairs; a batch with more casts them all. -> (G,) float32."""
    n_goals = goals.shape[0]
    batch = min(cfg.goal_batch, n_goals)
    n_batches = -(-n_goals // batch)
    pad = n_batches * batch - n_goals
    goals_p = jnp.concatenate([goals, jnp.broadcast_to(goals[:1], (pad, 3))], axis=0).reshape(n_batches, batch, 3)
    ok_p = jnp.concatenate([goal_ok, jnp.zeros((pad,), bool)]).reshape(n_batches, batch)
    capacity = max(1, int(cfg.pair_capacity * batch * targets.shape[0]))
    n_targets = targets.shape[0]
    if region_size > 0:
        # region of a target: the first target in the same region_size cell of the voxel lattice (its index)
        per_cell = max(1, int(round(region_size / vol.voxel)))
        cell = jnp.round((targets - vol.origin[None, :]) / vol.voxel).astype(jnp.int32) // per_cell
        same = jnp.all(cell[:, None, :] == cell[None, :, :], axis=-1) & target_valid[:, None] & target_valid[None, :]
        region = jnp.where(target_valid, jnp.argmax(same, axis=1), jnp.arange(n_targets)).astype(jnp.int32)
        membership = (region[:, None] == jnp.arange(n_targets)[None, :]).astype(jnp.float32)  # (K, K) target -> region

    def batch_scores(xs):
        goals_b, ok_b = xs
        dist = jnp.linalg.norm(goals_b[:, None, :] - targets[None, :, :], axis=-1)
        cheap = ok_b[:, None] & target_valid[None, :] & (dist > cfg.min_goal_dist) & (dist < cfg.max_goal_dist)

        def compact(_):  # visibility only for the pairs that pass the cheap tests
            gi, ti = jnp.nonzero(cheap, size=capacity, fill_value=0)
            slot = jnp.arange(capacity) < jnp.sum(cheap)
            vis = jax.vmap(lambda a, b: segment_visible(vol, a, b, cfg, clip=False))(goals_b[gi], targets[ti])
            gained = jnp.where(slot & vis, target_unc[ti], 0.0)
            if region_size > 0:  # diminishing returns: sqrt of each region's sum
                return jnp.sum(jnp.sqrt(jnp.zeros((batch, n_targets), jnp.float32).at[gi, region[ti]].add(gained)), axis=1)
            return jnp.zeros((batch,), jnp.float32).at[gi].add(gained)

        def dense(_):
            vis = jax.vmap(lambda a: jax.vmap(lambda b: segment_visible(vol, a, b, cfg, clip=False))(targets))(goals_b)
            gained = jnp.where(cheap & vis, target_unc[None, :], 0.0)
            if region_size > 0:
                return jnp.sum(jnp.sqrt(gained @ membership), axis=1)
            return jnp.sum(gained, axis=1)

        return jax.lax.cond(jnp.sum(cheap) <= capacity, compact, dense, None)

    return jax.lax.map(batch_scores, (goals_p, ok_p)).reshape(-1)[:n_goals]


@functools.partial(jax.jit, static_argnames=("cfg", "travel_scale", "region_size", "lookat_views", "min_travel", "target_cell", "turn_goals"))
def goal_search(
    vol: Volumes, goals, reachable, goal_allowed, cfg: PlanningConfig, agent=None, values=None,
    travel_scale: float = 0.0, region_size: float = 0.0, lookat_views: int = 0, min_travel: float = 0.0, travel=None,
    goal_weight=None, target_cell: float = 0.0, spread_mask=None, heading=None, turn_goals: int = 0,
) -> GoalSearchResult:
    """One goal search (fixed shapes, jitted).

    vol: Volumes; goals: (G, 3) from ``goal_space``; reachable: (X, Y, Z) bool; goal_allowed:
    (G,) bool (False: e.g. marked unreachable); agent: (3,) agent position for the target
    tie-break (see ``select_targets``) or None; values: (X, Y, Z) target values instead of the
    surface band's sigma^2 (the efficient planner), or None; travel_scale: metres (0: none), the
    score is divided by 1 + travel / travel_scale (information per step of travel; needs agent); travel:
    (G,) metres from the agent to each goal (inf: unreachable, the goal scores 0), or None: |g - agent|;
    goal_weight: (G,) factors the scores are multiplied by (the efficient planner's revisit discount), or None;
    region_size: metres (0: the paper's plain sum), the score sums sqrt(sum of the counted values) per
    region (the targets' region_size cells), so one large cluster does not outweigh several rooms;
    lookat_views: 0 (the paper): the look-at points are the goal's n_lookat most uncertain counted
    targets; > 0: they are chosen among the targets that this many views from the goal see (``view_cover``).
    target_cell: metres, the targets' spread, spread_mask: (X, Y, Z) bool the voxels it caps or None
    (all) (``select_targets``; target_cell 0: the paper's plain top-k).
    heading: (3, 3) the agent's rotation, turn_goals: with both (and lookat_views > 0, travel_scale
    > 0), the best turn_goals goals are re-weighted by ``views.turn_factors`` (the steps of turning
    to their look-at views, the share of their value those views cover) and the goal is the best
    of them after that.
    -> GoalSearchResult.
    """
    targets, target_unc, target_valid = select_targets(vol, reachable, cfg, agent, values, target_cell, spread_mask)
    free = jax.vmap(lambda g: goal_is_free(vol, g, cfg))(goals)
    goal_ok = free & goal_allowed

    n_goals = goals.shape[0]
    scores = visible_value_scores(vol, goals, goal_ok, targets, target_unc, target_valid, cfg, region_size)
    if travel is not None:
        scores = jnp.where(jnp.isfinite(travel), scores, 0.0)
    if travel_scale > 0 and agent is not None:
        if travel is None:
            travel = jnp.linalg.norm(goals - jnp.asarray(agent, jnp.float32)[None, :], axis=-1)
        scores = scores / (1.0 + jnp.where(jnp.isfinite(travel), travel, 0.0) / travel_scale)
    if goal_weight is not None:
        scores = scores * goal_weight
    scores = jnp.where(goal_allowed, scores, -1.0)

    pool = scores
    if min_travel > 0 and agent is not None:
        away = jnp.linalg.norm(goals - jnp.asarray(agent, jnp.float32)[None, :], axis=-1) >= min_travel
        far_scores = jnp.where(away, scores, -1.0)
        pool = jnp.where(jnp.max(far_scores) > 0.0, far_scores, scores)
    best = jnp.argmax(pool).astype(jnp.int32)
    if turn_goals > 0 and heading is not None and lookat_views > 0 and travel_scale > 0 and agent is not None:
        top, index = jax.lax.top_k(pool, min(turn_goals, n_goals))
        pair = lambda g, ok: jax.vmap(lambda t, v: pair_counts(vol, g, ok, t, v, cfg))(targets, target_valid)
        counted_top = jax.vmap(pair)(goals[index], goal_ok[index])
        to_top = travel[index] if travel is not None else jnp.linalg.norm(goals[index] - jnp.asarray(agent, jnp.float32)[None, :], axis=-1)
        factors = turn_factors(jnp.asarray(heading, jnp.float32), goals[index], counted_top, targets, target_unc, jnp.where(jnp.isfinite(to_top), to_top, 0.0), cfg, lookat_views, travel_scale)
        best = index[jnp.argmax(jnp.where(top > 0.0, top * factors, top))].astype(jnp.int32)
    goal = goals[best]
    counted = jax.vmap(lambda t, v: pair_counts(vol, goal, goal_ok[best], t, v, cfg))(targets, target_valid)
    if lookat_views > 0:
        counted = view_cover(goal, targets, counted, target_unc, cfg, lookat_views)
    n_lookat = min(cfg.n_lookat, targets.shape[0])
    values, index = jax.lax.top_k(jnp.where(counted, target_unc, -jnp.inf), n_lookat)
    lookat_valid = values > -jnp.inf
    return GoalSearchResult(
        goal=goal,
        goal_index=best,
        score=scores[best],
        found=scores[best] > 0.0,
        lookat=targets[index],
        lookat_uncertainty=jnp.where(lookat_valid, values, 0.0),
        lookat_valid=lookat_valid,
        scores=scores,
        goal_free=free,
        targets=targets,
        target_uncertainty=target_unc,
        target_valid=target_valid,
    )
