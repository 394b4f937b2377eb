"""Agent motion (paper section 3.3 "Action Execution", supplementary "Rotation Planning").

The agent is a sphere of ``agent_radius``; a step translates by at most ``max_translation`` and
rotates by at most ``max_rotation_deg``. Poses are camera-to-world (4, 4), OpenCV camera axes,
z-up world (narutojax.geometry).
- Move: to the next path point, turning toward the pose that looks at the most uncertain
  look-at point.
- Observe: at the goal, visit the look-at points in greedy least-rotation order (the next one is
  the unvisited point whose look-at rotation is closest to the current rotation), SLERPing
  toward it by at most the rotation limit per step; a point is visited on the step that reaches
  its look-at rotation.
- Stay: the pose does not change.
Limits are applied with a relative safety factor of 1e-4 so that float32 rounding never
exceeds them.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

from narutojax.config import PlanningConfig
from narutojax.geometry import look_at, pose_from, quat_angle, rotate_toward, rotmat_to_quat

_SAFETY = 1.0 - 1e-4


@struct.dataclass
class ObserveQueue:
    """points: (L, 3) look-at points; valid: (L,) bool; visited: (L,) bool; current: () int32
    index being turned to (-1: pick the next one)."""

    points: jax.Array
    valid: jax.Array
    visited: jax.Array
    current: jax.Array


def observe_queue(points, valid) -> ObserveQueue:
    """A fresh queue. points: (L, 3), valid: (L,) bool -> ObserveQueue."""
    valid = jnp.asarray(valid, bool)
    return ObserveQueue(
        points=jnp.asarray(points, jnp.float32), valid=valid, visited=jnp.zeros_like(valid), current=jnp.int32(-1)
    )


def max_rotation(cfg: PlanningConfig) -> float:
    """The per-step rotation limit in radians, with the safety factor."""
    return math.radians(cfg.max_rotation_deg) * _SAFETY


def limit_translation(p_from, p_to, max_translation):
    """Move from p_from toward p_to by at most max_translation (p_to itself when it is within
    max_translation + 1e-7, float32 rounding of path steps). (3,), (3,), () -> (3,)."""
    delta = p_to - p_from
    dist = jnp.linalg.norm(delta)
    clamped = p_from + delta * (max_translation * (1.0 - 1e-6) / jnp.maximum(dist, 1e-12))
    return jnp.where(dist > max_translation + 1e-7, clamped, p_to)


def facing(rotation, position, target):
    """The rotation at ``position`` that looks at ``target`` (keeps ``rotation`` when they
    coincide). rotation: (3, 3), position, target: (3,) -> (3, 3)."""
    degenerate = jnp.linalg.norm(target - position) < 1e-6
    return jnp.where(degenerate, rotation, look_at(position, target)[:3, :3])


def move_step(pose, waypoint, lookat_point, cfg: PlanningConfig):
    """One Move step. pose: (4, 4), waypoint: (3,) next path point, lookat_point: (3,) -> (4, 4)."""
    position = limit_translation(pose[:3, 3], waypoint, cfg.max_translation)
    goal_rot = facing(pose[:3, :3], position, lookat_point)
    return pose_from(rotate_toward(pose[:3, :3], goal_rot, max_rotation(cfg)), position)


def stay_step(pose):
    """One Stay step: the same pose. (4, 4) -> (4, 4)."""
    return pose


def in_view(pose, points, cfg: PlanningConfig):
    """Which points lie in the inner ``lookat_view_share`` of the planner camera's half fields of
    view (``view_hfov_deg`` x ``view_vfov_deg``, OpenCV axes) and within ``view_range``.
    pose: (4, 4), points: (L, 3) -> (L,) bool."""
    cam = (points - pose[:3, 3][None, :]) @ pose[:3, :3]  # R^T (q - p), row-wise
    depth = cam[:, 2]
    tan_x = math.tan(math.radians(cfg.view_hfov_deg) / 2) * cfg.lookat_view_share
    tan_y = math.tan(math.radians(cfg.view_vfov_deg) / 2) * cfg.lookat_view_share
    inside = (jnp.abs(cam[:, 0]) <= tan_x * depth) & (jnp.abs(cam[:, 1]) <= tan_y * depth)
    return (depth > 1e-6) & inside & (jnp.linalg.norm(cam, axis=-1) <= cfg.view_range)


def tour_order(start_cost, pair_cost, pending, passes: int = 3):
    """An open tour from the current view through the pending points (the efficient planner's
    Observe order; ours): greedy nearest neighbour, then ``passes`` sweeps of 2-opt segment
    reversals. start_cost: (L,) rotation from the current view to each point; pair_cost: (L, L)
    between points (symmetric); pending: (L,) bool -> (order (L,) int32: the pending points in tour
    order, then -1; n () int32 pending points)."""
    n_points = pending.shape[0]
    n = jnp.sum(pending).astype(jnp.int32)
    # node 0 is the current view, node k + 1 the point k
    cost = jnp.zeros((n_points + 1, n_points + 1), jnp.float32).at[0, 1:].set(start_cost).at[1:, 0].set(start_cost).at[1:, 1:].set(pair_cost)

    def nearest(k, carry):
        tour, used = carry
        last = tour[k]
        cand = jnp.where(pending & ~used, cost[last, 1:], jnp.inf)
        nxt = jnp.argmin(cand)
        ok = k < n
        return tour.at[k + 1].set(jnp.where(ok, nxt + 1, 0)), used.at[nxt].set(used[nxt] | ok)

    tour, _ = jax.lax.fori_loop(0, n_points, nearest, (jnp.zeros((n_points + 1,), jnp.int32), jnp.zeros((n_points,), bool)))
    pairs = [(i, j) for i in range(1, n_points + 1) for j in range(i + 1, n_points + 1)]
    first = jnp.array([i for i, _ in pairs], jnp.int32)
    second = jnp.array([j for _, j in pairs], jnp.int32)
    slots = jnp.arange(n_points + 1)

    def reverse_if_shorter(p, tour):
        i, j = first[p % len(pairs)], second[p % len(pairs)]
        after = jnp.where(j < n, cost[tour[j], tour[jnp.minimum(j + 1, n_points)]], 0.0)
        after_new = jnp.where(j < n, cost[tour[i], tour[jnp.minimum(j + 1, n_points)]], 0.0)
        delta = cost[tour[i - 1], tour[j]] + after_new - cost[tour[i - 1], tour[i]] - after
        better = (j <= n) & (delta < -1e-6)
        reversed_tour = jnp.where((slots >= i) & (slots <= j), tour[jnp.clip(i + j - slots, 0, n_points)], tour)
        return jnp.where(better, reversed_tour, tour)

    if pairs:
        tour = jax.lax.fori_loop(0, passes * len(pairs), reverse_if_shorter, tour)
    order = jnp.where(slots[1:] <= n, tour[1:] - 1, -1)
    return order.astype(jnp.int32), n


def observe_step(pose, queue: ObserveQueue, cfg: PlanningConfig, in_view_counts: bool = False, sight=None):
    """One Observe step. pose: (4, 4), queue -> (pose (4, 4), queue, done () bool: every valid
    point visited). in_view_counts (the efficient planner; ours): a point is also visited once it
    lies in the camera's inner view (``in_view``) with a line of sight to it (``sight``: (L,) bool
    from the agent's position, e.g. ``goal_search.line_of_sight`` on the map; None: every point),
    before and after the turn, so the agent turns only until the next point is in view instead of
    until it faces it; and the next point is the first of a short tour through all pending points
    (``tour_order``), not the greedy closest one, which zig-zags between ceiling and floor targets."""
    rot, position = pose[:3, :3], pose[:3, 3]
    seeable = queue.valid if sight is None else queue.valid & sight
    if in_view_counts:
        queue = queue.replace(visited=queue.visited | (seeable & in_view(pose, queue.points, cfg)))
    targets = jax.vmap(lambda q: facing(rot, position, q))(queue.points)  # (L, 3, 3)
    q_now = rotmat_to_quat(rot)
    angles = jax.vmap(lambda r: quat_angle(q_now, rotmat_to_quat(r)))(targets)
    pending = queue.valid & ~queue.visited
    any_pending = jnp.any(pending)
    keep = (queue.current >= 0) & pending[jnp.maximum(queue.current, 0)]
    nearest = jnp.argmin(jnp.where(pending, angles, jnp.inf))
    if in_view_counts:
        quats = jax.vmap(rotmat_to_quat)(targets)
        pair = 2.0 * jnp.arccos(jnp.clip(jnp.abs(quats @ quats.T), 0.0, 1.0))
        nearest = jnp.maximum(tour_order(angles, pair, pending)[0][0], 0)
        keep = jnp.bool_(False)  # the tour is replanned from each new view
    current = jnp.where(keep, queue.current, nearest).astype(jnp.int32)
    limit = max_rotation(cfg)
    arrive = angles[current] <= limit
    new_rot = jnp.where(arrive, targets[current], rotate_toward(rot, targets[current], limit))
    new_rot = jnp.where(any_pending, new_rot, rot)
    visited = queue.visited.at[current].set(queue.visited[current] | (arrive & any_pending))
    new_pose = pose_from(new_rot, position)
    if in_view_counts:
        visited = visited | (seeable & in_view(new_pose, queue.points, cfg))
    current = jnp.where(arrive | ~any_pending | visited[current], -1, current)
    queue = queue.replace(visited=visited, current=current.astype(jnp.int32))
    done = ~jnp.any(queue.valid & ~visited)
    return new_pose, queue, done


def look_while_moving(pose, waypoint, queue: ObserveQueue, cfg: PlanningConfig, sight_from=None):
    """One Move step that looks at the look-at points on the way (the efficient planner; ours).

    The agent translates toward ``waypoint`` as ``move_step`` does and turns (within the rotation
    limit) toward the pending look-at point closest in rotation; every pending point in the new
    view (``in_view``: the inner view, within ``view_range``) with a line of sight from the new
    position (``sight_from``: position (3,) -> (L,) bool, e.g. ``goal_search.line_of_sight`` on the
    map; None: every point) is marked visited, so Observe at the goal has fewer points left. Facing a
    point is not seeing it: one beyond range or behind a wall stays pending.
    pose: (4, 4), waypoint: (3,) -> (pose (4, 4), queue)."""
    position = limit_translation(pose[:3, 3], waypoint, cfg.max_translation)
    rot = pose[:3, :3]
    q_now = rotmat_to_quat(rot)
    targets = jax.vmap(lambda q: facing(rot, position, q))(queue.points)
    angles = jax.vmap(lambda r: quat_angle(q_now, rotmat_to_quat(r)))(targets)
    pending = queue.valid & ~queue.visited
    current = jnp.argmin(jnp.where(pending, angles, jnp.inf))
    limit = max_rotation(cfg)
    new_rot = jnp.where(jnp.any(pending), rotate_toward(rot, targets[current], limit), rot)
    new_pose = pose_from(new_rot, position)
    seen = in_view(new_pose, queue.points, cfg)
    if sight_from is not None:
        seen = seen & sight_from(position)
    visited = queue.visited | (pending & seen)
    return new_pose, queue.replace(visited=visited, current=jnp.int32(-1))
