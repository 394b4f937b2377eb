"""Our efficient planner (``planning.variant="efficient"``, docs/DEVIATIONS.md): Algorithm 1 with
observation counts (every step's view is counted on the map, or from the measured depth with
``counts_from="sensor"``), targets that retire once seen, frontiers, a travel cost (geodesic by
default), paths on the free lattice, look-at points visited on the way and resolved ones skipped,
and a replan as soon as a goal's targets are done. The shared pieces are ``planner_parts``."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from narutojax.config import PlanningConfig

from . import planner_parts as parts
from .exploration import count_ray_directions, observe_counts, observe_counts_sensed, open_to_outside, target_values, view_pixels
from .goal_search import goal_search, line_of_sight, search_config
from .motion import ObserveQueue, in_view, look_while_moving, move_step, observe_step
from .planner_state import Planner, PlannerState
from .protocol import MOVE, OBSERVE, STAY
from .rrt import clearance
from .volumes import Volumes, uncertainty_at


def make_efficient_planner(cfg: PlanningConfig, bound, camera=None) -> Planner:
    """The efficient planner over ``bound`` (3, 2) (concrete; fixes the goal space G). camera: the
    ``CameraConfig`` the frames come from; needed with ``counts_from="sensor"`` (the sensed pixels)."""
    sensed_counts = cfg.counts_from == "sensor"
    if sensed_counts and camera is None:
        raise ValueError("make_planner: planning.counts_from='sensor' needs the camera (make_planner(cfg, bound, camera=config.camera))")
    setup = parts.planner_setup(cfg, bound, geodesic_travel=cfg.travel_metric == "geodesic")
    goals = jnp.asarray(setup.goals)
    n_u, n_v = (int(v) for v in cfg.view_rays)
    view_dirs = count_ray_directions(cfg.view_hfov_deg, cfg.view_vfov_deg, n_u, n_v)
    sensed_pixels = None
    if sensed_counts:
        sensed_pixels, sensed_dirs = view_pixels(camera.intrinsics, camera.image_width, camera.image_height, n_u, n_v)
        view_dirs = jnp.asarray(sensed_dirs)
    n_view_samples = int(np.ceil(cfg.view_range / (cfg.voxel / 2)))

    def search(vol: Volumes, state: PlannerState, reachable, dist, position, allowed, heading=None):
        pending = (state.n_steps - state.last_seen < cfg.pending_steps) if cfg.pending_steps > 0 else None
        values, front = target_values(state.seen_count, state.first_sigma2, vol, cfg.surface_band, clearance(cfg), cfg.retire_after, cfg.retire_ratio, pending, cfg.seen_halving)
        # a frontier target sits in unknown space: its own voxel does not block the view of it
        search_vol = vol.replace(sdf=jnp.where(front, jnp.maximum(vol.sdf, 1e-3), vol.sdf))
        travel = parts.goal_travel(setup, dist) if setup.geodesic_travel else None
        weight = jnp.where(state.near_planned, cfg.revisit_factor, 1.0) if cfg.revisit_factor < 1.0 else None
        return goal_search(
            search_vol, goals, reachable, allowed, search_config(cfg), position, values, cfg.travel_scale, cfg.region_size, cfg.lookat_views, cfg.min_goal_travel,
            travel, weight, cfg.target_cell, front if cfg.spread_targets == "frontier" else None, heading, cfg.turn_goals,
        )

    def plan(state: PlannerState, key, vol: Volumes, pose) -> PlannerState:
        return parts.plan_now(setup, search, state, key, vol, pose, exclude=open_to_outside(state.seen_count, vol, cfg.egress_open_dirs))

    def do_move(state: PlannerState, vol: Volumes, pose):
        waypoint, collision = parts.next_waypoint(setup, state, vol, pose)
        # look at the look-at points on the way (escape lines keep their view)
        looked, queue = look_while_moving(pose, waypoint, state.lookat, cfg, lambda p: line_of_sight(vol, p, state.lookat.points, cfg))
        moved = jnp.where(state.escaping, move_step(pose, waypoint, state.lookat.points[0], cfg), looked)
        lookat = jax.tree_util.tree_map(lambda a, b: jnp.where(state.escaping | collision, a, b), state.lookat, queue)
        # every look-at point already seen on the way -> the goal's targets are done, replan now
        seen_all = ~state.escaping & jnp.any(lookat.valid) & jnp.all(lookat.visited | ~lookat.valid)
        return parts.moved_state(state, lookat, collision, seen_all), jnp.where(collision, pose, moved), jnp.where(collision, STAY, MOVE).astype(jnp.int32)

    def mark_seen(state: PlannerState, vol: Volumes, pose) -> ObserveQueue:
        # a look-at point in view now (with a line of sight on the map), or whose sigma^2 has halved since the plan, needs no turn
        lookat = state.lookat
        now = jax.vmap(lambda q: uncertainty_at(vol, q))(lookat.points)
        resolved = lookat.valid & (state.lookat_sigma2 > 0) & (now < 0.5 * state.lookat_sigma2)
        seen = lookat.valid & in_view(pose, lookat.points, cfg) & line_of_sight(vol, pose[:3, 3], lookat.points, cfg)
        return lookat.replace(visited=lookat.visited | resolved | seen)

    def do_observe(state: PlannerState, vol: Volumes, pose):
        sight = line_of_sight(vol, pose[:3, 3], state.lookat.points, cfg)
        new_pose, queue, done = observe_step(pose, state.lookat, cfg, in_view_counts=True, sight=sight)
        return state.replace(lookat=queue, plan_required=state.plan_required | done, mode=jnp.where(done, STAY, OBSERVE).astype(jnp.int32)), new_pose, jnp.int32(OBSERVE)

    def count_view(state: PlannerState, vol: Volumes, pose, sensed) -> PlannerState:
        """This step's view counted on the map (or along the sensed depths); at the goal with nothing
        left to turn to, plan (and move) in this step instead of idling one."""
        if sensed_counts:
            counts, first = observe_counts_sensed(state.seen_count, state.first_sigma2, vol, pose, view_dirs, sensed, cfg.view_range, n_view_samples)
        else:
            counts, first = observe_counts(state.seen_count, state.first_sigma2, vol, pose, view_dirs, cfg.view_range, n_view_samples)
        state = state.replace(seen_count=counts, first_sigma2=first, last_seen=jnp.where(counts > state.seen_count, state.n_steps, state.last_seen))
        lookat = mark_seen(state, vol, pose)
        at_goal = (state.mode == OBSERVE) | ((state.mode == MOVE) & (state.path_cursor >= state.path_length))
        idle = at_goal & ~jnp.any(lookat.valid & ~lookat.visited)
        return state.replace(lookat=lookat, plan_required=state.plan_required | idle)

    def step(state: PlannerState, key, vol: Volumes, pose, sensed=None):
        pose = jnp.asarray(pose, jnp.float32)
        if sensed_counts and sensed is None:
            raise ValueError("planner.step: planning.counts_from='sensor' needs the sensed depths at planner.sensed_pixels (sensed=...)")
        state = parts.count_map_update(state, vol)
        if cfg.remember_refusals:
            vol = parts.with_blocked(vol, state.blocked)
        state = count_view(state, vol, pose, sensed)
        return parts.act(lambda s, k, v, p: parts.plan_or_escape(setup, plan, s, k, v, p), do_move, do_observe, state, key, vol, pose)

    return parts.planner_handle(setup, step, search, sensed_pixels)
