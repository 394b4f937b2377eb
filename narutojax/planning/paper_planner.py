"""The paper's planner (``planning.variant="paper"``): Algorithm 1 with the paper's goal search
(surface-band targets, summed sigma^2; ``goal_search``) and E-RRT, our fallbacks (escape line, ban
expiry, look-around; docs/DEVIATIONS.md) as in ``planner_parts``. A Move faces the most uncertain
look-at point; Observe visits the look-at points by least rotation."""

from __future__ import annotations

import jax.numpy as jnp

from narutojax.config import PlanningConfig

from . import planner_parts as parts
from .goal_search import goal_search
from .motion import move_step, observe_step
from .planner_state import Planner, PlannerState
from .protocol import MOVE, OBSERVE, STAY
from .volumes import Volumes


def make_paper_planner(cfg: PlanningConfig, bound) -> Planner:
    """The paper's planner over ``bound`` (3, 2) (concrete; fixes the goal space G)."""
    setup = parts.planner_setup(cfg, bound, geodesic_travel=False)
    goals = jnp.asarray(setup.goals)

    def search(vol: Volumes, state: PlannerState, reachable, dist, position, allowed, heading=None):
        return goal_search(vol, goals, reachable, allowed, cfg, position if cfg.target_ties == "nearest" else None)

    def plan(state: PlannerState, key, vol: Volumes, pose) -> PlannerState:
        return parts.plan_now(setup, search, state, key, vol, pose)

    def do_move(state: PlannerState, vol: Volumes, pose):
        waypoint, collision = parts.next_waypoint(setup, state, vol, pose)
        moved = move_step(pose, waypoint, state.lookat.points[0], cfg)
        return parts.moved_state(state, state.lookat, collision, False), jnp.where(collision, pose, moved), jnp.where(collision, STAY, MOVE).astype(jnp.int32)

    def do_observe(state: PlannerState, vol: Volumes, pose):
        new_pose, queue, done = observe_step(pose, state.lookat, cfg, in_view_counts=False, sight=None)
        return state.replace(lookat=queue, plan_required=state.plan_required | done, mode=jnp.where(done, STAY, OBSERVE).astype(jnp.int32)), new_pose, jnp.int32(OBSERVE)

    def step(state: PlannerState, key, vol: Volumes, pose, sensed=None):
        pose = jnp.asarray(pose, jnp.float32)
        state = parts.count_map_update(state, vol)
        if cfg.remember_refusals:
            vol = parts.with_blocked(vol, state.blocked)
        return parts.act(lambda s, k, v, p: parts.plan_or_escape(setup, plan, s, k, v, p), do_move, do_observe, state, key, vol, pose)

    return parts.planner_handle(setup, step, search)
