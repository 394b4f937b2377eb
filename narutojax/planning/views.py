"""Look-at views of a goal and the steps a visit takes (the efficient planner; ours).

A goal's score sums what it sees all around it, but the agent looks at no more than the
``lookat_views`` views of its look-at cover, and turns at most ``max_rotation_deg`` a step while it
moves ``max_translation``. A goal behind the agent with targets on two sides therefore costs far
more steps than its travel says: on the demo room (seed 0, 300 steps) every goal took 60-110 deg of
turning on the way and another 80-140 deg at the goal, and half the steps were Observe.
``turn_factors`` re-weights the best few goals of a search by that cost (the exploration issue's
"information per step": a cost of getting there and turning).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from narutojax.config import PlanningConfig
from narutojax.geometry import look_at, quat_angle, rotmat_to_quat

from .motion import facing, in_view


def cover_views(goal, targets, counted, value, cfg: PlanningConfig, n_views: int):
    """The greedy view cover of one goal: at most ``n_views`` views, each facing one counted
    target and seeing the points ``motion.in_view`` accepts, chosen by the counted value they add;
    a later view counts only if it adds at least ``lookat_view_gain`` of the first view's value.
    goal: (3,), targets: (K, 3), counted: (K,) bool, value: (K,)
    -> (covered (K,) bool (covered and counted), centres (n_views,) int32 target each view faces,
    taken (n_views,) bool)."""
    sees = jax.vmap(lambda c: in_view(look_at(goal, c), targets, cfg))(targets) & counted[:, None] & counted[None, :]  # (centre, target)
    value = jnp.where(counted, value, 0.0)
    covered = jnp.zeros_like(counted)
    first = jnp.float32(0.0)
    centres, taken = [], []
    for v in range(n_views):
        gains = jnp.sum(jnp.where(sees & ~covered[None, :], value[None, :], 0.0), axis=1)
        best = jnp.argmax(gains).astype(jnp.int32)
        take = (gains[best] > 0.0) & ((v == 0) | (gains[best] >= cfg.lookat_view_gain * first))
        first = jnp.where(v == 0, gains[best], first)
        covered = covered | (take & sees[best])
        centres.append(best)
        taken.append(take)
    return covered, jnp.stack(centres), jnp.stack(taken)


def view_turn(rotation, goal, view_points, taken):
    """Radians the agent turns from ``rotation`` (3, 3) to face each taken view in turn from the
    goal (3,): the first view from the current rotation, each later one from the view before.
    view_points: (V, 3) the points the views face, taken: (V,) bool -> ()."""
    faces = jax.vmap(lambda p: rotmat_to_quat(facing(rotation, goal, p)))(view_points)  # (V, 4)
    angles = []
    last = rotmat_to_quat(rotation)  # a view not taken leaves the facing before it in place
    for v in range(view_points.shape[0]):
        angle = quat_angle(last, faces[v])
        angles.append(jnp.where(taken[v], angle, 0.0))
        last = jnp.where(taken[v], faces[v], last)
    return jnp.sum(jnp.stack(angles))


def turn_factors(rotation, goals, counted, targets, value, travel, cfg: PlanningConfig, n_views: int, travel_scale: float):
    """Score factors of candidate goals for the turns their visits take (ours).

    A visit takes max(travel steps, turning steps) (the agent turns while it moves), the turning
    being ``view_turn`` to the goal's cover views at ``max_rotation_deg`` a step. The travel cost
    of the search, 1 + travel / travel_scale, is replaced by 1 + steps / (travel_scale /
    max_translation), the same exchange rate of steps, and the score is scaled by the share of the
    goal's counted value its views cover (the rest it does not look at).
    rotation: (3, 3) the agent's; goals: (M, 3); counted: (M, K) bool goal-target pairs that count;
    targets: (K, 3); value: (K,); travel: (M,) metres to each goal (finite) -> (M,) factors in
    [0, 1]: 1 when the views cover all the value and the turning fits in the travel."""
    max_rot = math.radians(cfg.max_rotation_deg)
    scale_steps = travel_scale / cfg.max_translation

    def one(goal, counted_g, travel_g):
        covered, centres, taken = cover_views(goal, targets, counted_g, value, cfg, n_views)
        total = jnp.sum(jnp.where(counted_g, value, 0.0))
        share = jnp.where(total > 0.0, jnp.sum(jnp.where(covered, value, 0.0)) / jnp.maximum(total, 1e-12), 0.0)
        travel_steps = travel_g / cfg.max_translation
        steps = jnp.maximum(travel_steps, view_turn(rotation, goal, targets[centres], taken) / max_rot)
        return share * (1.0 + travel_steps / scale_steps) / (1.0 + steps / scale_steps)

    return jax.vmap(one)(goals, counted, travel)
