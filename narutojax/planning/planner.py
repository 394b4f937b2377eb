"""The planner state machine of the paper's Algorithm 1, one pure jit-able step.

Each step: if a plan is required (and no Stay countdown runs), plan: reachability mask from the
agent, goal search over the allowed goals, E-RRT to the goal (retried ``plan_retries`` times);
success -> Move, failure -> the goal is banned and the agent Stays ``stay_steps`` steps before
planning again; no goal scoring > 0 -> Stay likewise. Ours (docs/DEVIATIONS.md): when the map puts
the agent itself in its collision zone, the plan is an escape line to the nearest free lattice point
instead (``escape``; no goal is banned for a plan that could not start); a ban expires after
``ban_map_updates`` map updates (a map update is seen as a change of the SDF volume); when no goal
scores (a young map with little known free space) the agent looks around in place
(``no_goal_look_around``: ``n_lookat`` views around the vertical, level and 35 deg down) instead of
staying, so the map grows. Then act:
- Move: to the next path point facing the most uncertain look-at point, unless the segment
  collides on the CURRENT map (SDF check every ``collision_step``): then Stay and replan;
  after the last path point the mode becomes Observe.
- Observe: greedy least-rotation visits of the look-at points; when all are visited, replan.
- Stay: the pose does not change.
``refused`` reacts to a move the simulator refused (it entered ground-truth geometry although
the map said free): Stay ``stay_steps`` steps (a map update comes meanwhile), then replan.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from narutojax.config import PlanningConfig

from .escape import escape_path, nearest_free_point
from .exploration import count_ray_directions, observe_counts, observe_counts_sensed, open_to_outside, target_values, view_pixels
from .geodesic import lattice_plan
from .goal_search import goal_search, goal_space, line_of_sight, search_config
from .motion import ObserveQueue, in_view, look_while_moving, move_step, observe_queue, observe_step
from .planner_state import GOAL_LOG, REVISIT_RADIUS, Planner, PlannerState
from .protocol import MOVE, OBSERVE, STAY
from .reachability import UNREACHED, lattice_distance, reach_from_distance, reachability_mask
from .rrt import clearance, failed_plan, plan_with_retry
from .volumes import Volumes, grid_shape, nearest_index, point_free, segment_free, segment_samples, uncertainty_at


def with_blocked(vol: Volumes, blocked):
    """The map with the voxels in ``blocked`` (X, Y, Z) bool made solid (SDF <= -voxel). -> Volumes."""
    return vol.replace(sdf=jnp.where(blocked, jnp.minimum(vol.sdf, -vol.voxel), vol.sdf))


def look_around_points(position, n: int):
    """n look-at points around ``position`` (3,): yaws 360 / n deg apart, alternately level and
    35 deg down, 1 m away. -> (n, 3)."""
    yaw = jnp.arange(n, dtype=jnp.float32) * (2.0 * np.pi / n)
    pitch = jnp.where(jnp.arange(n) % 2 == 0, 0.0, -np.radians(35.0)).astype(jnp.float32)
    dirs = jnp.stack([jnp.cos(pitch) * jnp.cos(yaw), jnp.cos(pitch) * jnp.sin(yaw), jnp.sin(pitch)], axis=-1)
    return position[None, :] + dirs


def resolved_path_planner(cfg: PlanningConfig) -> str:
    """The path planner a config uses: ``cfg.path_planner``, with "auto" = "errt" for the paper's
    variant and "lattice" for the efficient one. -> "errt" | "lattice"."""
    if cfg.path_planner == "auto":
        return "lattice" if cfg.variant == "efficient" else "errt"
    return cfg.path_planner


def make_planner(cfg: PlanningConfig, bound, camera=None) -> Planner:
    """Build the planner for a bound (3, 2) (concrete; fixes the goal space G). camera: the
    ``CameraConfig`` the frames come from; needed with ``counts_from="sensor"`` (the sensed pixels)."""
    if cfg.target_ties not in ("nearest", "index"):
        raise ValueError(f"PlanningConfig.target_ties must be 'nearest' or 'index', got {cfg.target_ties!r}")
    if cfg.variant not in ("paper", "efficient"):
        raise ValueError(f"PlanningConfig.variant must be 'paper' or 'efficient', got {cfg.variant!r}")
    if cfg.path_planner not in ("auto", "errt", "lattice"):
        raise ValueError(f"PlanningConfig.path_planner must be 'auto', 'errt' or 'lattice', got {cfg.path_planner!r}")
    if cfg.travel_metric not in ("geodesic", "euclidean"):
        raise ValueError(f"PlanningConfig.travel_metric must be 'geodesic' or 'euclidean', got {cfg.travel_metric!r}")
    if cfg.spread_targets not in ("all", "frontier"):
        raise ValueError(f"PlanningConfig.spread_targets must be 'all' or 'frontier', got {cfg.spread_targets!r}")
    if cfg.counts_from not in ("map", "sensor"):
        raise ValueError(f"PlanningConfig.counts_from must be 'map' or 'sensor', got {cfg.counts_from!r}")
    if not cfg.seen_halving >= 0.0:
        raise ValueError(f"PlanningConfig.seen_halving must be >= 0 (0: no discount), got {cfg.seen_halving!r}")
    efficient = cfg.variant == "efficient"
    sensed_counts = efficient and cfg.counts_from == "sensor"
    if sensed_counts and camera is None:
        raise ValueError("make_planner: planning.counts_from='sensor' needs the camera (make_planner(cfg, bound, camera=config.camera))")
    lattice_paths = resolved_path_planner(cfg) == "lattice"
    geodesic_travel = efficient and cfg.travel_metric == "geodesic"
    goals_np = goal_space(bound, cfg)
    vol_shape = grid_shape(bound, cfg.voxel)
    n_u, n_v = (int(v) for v in cfg.view_rays)
    view_dirs = count_ray_directions(cfg.view_hfov_deg, cfg.view_vfov_deg, n_u, n_v)
    sensed_pixels = None
    if sensed_counts:
        sensed_pixels, sensed_dirs = view_pixels(camera.intrinsics, camera.image_width, camera.image_height, n_u, n_v)
        view_dirs = jnp.asarray(sensed_dirs)
    n_view_samples = int(np.ceil(cfg.view_range / (cfg.voxel / 2)))
    n_goals = goals_np.shape[0]
    n_move_check = segment_samples(cfg.max_translation, cfg.collision_step)

    def init(pose) -> PlannerState:
        position = jnp.asarray(pose, jnp.float32)[:3, 3]
        return PlannerState(
            mode=jnp.int32(STAY),
            plan_required=jnp.bool_(True),
            stay_countdown=jnp.int32(0),
            goal=position,
            goal_index=jnp.int32(-1),
            path=jnp.broadcast_to(position, (cfg.max_path_len, 3)),
            path_length=jnp.int32(1),
            path_cursor=jnp.int32(1),
            lookat=observe_queue(jnp.zeros((cfg.n_lookat, 3)), jnp.zeros((cfg.n_lookat,), bool)),
            unreachable=jnp.zeros((n_goals,), bool),
            banned_at=jnp.zeros((n_goals,), jnp.int32),
            map_updates=jnp.int32(0),
            map_sum=jnp.float32(jnp.nan),
            escaping=jnp.bool_(False),
            n_escapes=jnp.int32(0),
            n_look_arounds=jnp.int32(0),
            seen_count=jnp.zeros(vol_shape, jnp.int32),
            first_sigma2=jnp.zeros(vol_shape, jnp.float32),
            lookat_sigma2=jnp.zeros((cfg.n_lookat,), jnp.float32),
            n_plans=jnp.int32(0),
            n_failed_plans=jnp.int32(0),
            n_no_goal=jnp.int32(0),
            n_collisions=jnp.int32(0),
            last_nodes=jnp.int32(0),
            last_iterations=jnp.int32(0),
            goal_log=jnp.zeros((GOAL_LOG, 3), jnp.float32),
            n_goals=jnp.int32(0),
            blocked=jnp.zeros(vol_shape, bool),
            last_seen=jnp.full(vol_shape, -(2**30), jnp.int32),
            n_steps=jnp.int32(0),
            near_planned=jnp.zeros((n_goals,), bool),
        )

    def allowed_goals(state: PlannerState):
        expired = (cfg.ban_map_updates > 0) & (state.map_updates - state.banned_at >= cfg.ban_map_updates)
        return ~state.unreachable | expired

    bound_np = np.asarray(bound, np.float32)
    goal_ijk = jnp.asarray(np.round((goals_np - bound_np[:, 0]) / cfg.voxel).astype(np.int32))

    def distances(key, vol: Volumes, position, exclude=None):
        """The reachability mask (X, Y, Z) bool and, where used, the lattice distance field from the
        agent (X, Y, Z) int32 (None otherwise); exclude: (X, Y, Z) bool lattice points the fill leaves
        out (the efficient planner's ``open_to_outside``), or None."""
        if not (lattice_paths or geodesic_travel):
            return reachability_mask(key, vol, position, cfg), None
        dist = lattice_distance(vol, position, cfg, exclude=exclude)
        reachable = reach_from_distance(vol, dist, position, cfg) if cfg.reachability == "lattice" else reachability_mask(key, vol, position, cfg)
        return reachable, dist

    def goal_travel(dist):
        """Metres of lattice path from the agent to each goal, inf where the fill never got. -> (G,)."""
        steps = dist[goal_ijk[:, 0], goal_ijk[:, 1], goal_ijk[:, 2]]
        return jnp.where(steps < UNREACHED, (steps + 1).astype(jnp.float32) * cfg.voxel, jnp.inf)

    def goal_reachable(reachable):
        """(G,) bool: the reachability mask at each goal (all True with goals_reachable off)."""
        if not cfg.goals_reachable:
            return jnp.ones((n_goals,), bool)
        return reachable[goal_ijk[:, 0], goal_ijk[:, 1], goal_ijk[:, 2]]

    def path_to(key, vol: Volumes, dist, position, goal):
        if lattice_paths:
            return lattice_plan(vol, dist, position, goal, cfg)
        return plan_with_retry(key, vol, position, goal, cfg)

    def search(vol: Volumes, state: PlannerState, reachable, dist, position, allowed, heading=None):
        goals = jnp.asarray(goals_np)
        if efficient:
            pending = (state.n_steps - state.last_seen < cfg.pending_steps) if cfg.pending_steps > 0 else None
            values, front = target_values(state.seen_count, state.first_sigma2, vol, cfg.surface_band, clearance(cfg), cfg.retire_after, cfg.retire_ratio, pending, cfg.seen_halving)
            # a frontier target sits in unknown space: its own voxel does not block the view of it
            search_vol = vol.replace(sdf=jnp.where(front, jnp.maximum(vol.sdf, 1e-3), vol.sdf))
            travel = goal_travel(dist) if geodesic_travel else None
            weight = jnp.where(state.near_planned, cfg.revisit_factor, 1.0) if cfg.revisit_factor < 1.0 else None
            return goal_search(
                search_vol, goals, reachable, allowed, search_config(cfg), position, values, cfg.travel_scale, cfg.region_size, cfg.lookat_views, cfg.min_goal_travel,
                travel, weight, cfg.target_cell, front if cfg.spread_targets == "frontier" else None, heading, cfg.turn_goals,
            )
        return goal_search(vol, goals, reachable, allowed, cfg, position if cfg.target_ties == "nearest" else None)

    def plan_now(state: PlannerState, key, vol: Volumes, pose) -> PlannerState:
        position = pose[:3, 3]
        k_reach, k_rrt = jax.random.split(key)
        exclude = open_to_outside(state.seen_count, vol, cfg.egress_open_dirs) if efficient else None
        reachable, dist = distances(k_reach, vol, position, exclude)
        allowed = allowed_goals(state)
        found = search(vol, state, reachable, dist, position, allowed & goal_reachable(reachable), pose[:3, :3])
        res = jax.lax.cond(
            found.found, lambda: path_to(k_rrt, vol, dist, position, found.goal), lambda: failed_plan(position, cfg.max_path_len)
        )
        ok = found.found & res.success
        blocked = found.found & ~res.success
        look = ~found.found & cfg.no_goal_look_around
        queue = observe_queue(found.lookat, found.lookat_valid)
        around = observe_queue(look_around_points(position, cfg.n_lookat), jnp.ones((cfg.n_lookat,), bool))
        queue = jax.tree_util.tree_map(lambda a, b: jnp.where(look, a, b), around, queue)
        pick = lambda new, old: jax.tree_util.tree_map(lambda a, b: jnp.where(ok | look, a, b), new, old)
        return state.replace(
            mode=jnp.where(ok, MOVE, jnp.where(look, OBSERVE, STAY)).astype(jnp.int32),
            plan_required=~(ok | look),
            stay_countdown=jnp.where(ok | look, 0, cfg.stay_steps).astype(jnp.int32),
            goal=jnp.where(found.found, found.goal, state.goal),
            goal_index=jnp.where(found.found, found.goal_index, state.goal_index).astype(jnp.int32),
            path=pick(res.path, state.path),
            path_length=pick(res.path_length, state.path_length),
            path_cursor=jnp.where(ok, 1, state.path_cursor).astype(jnp.int32),
            lookat=pick(queue, state.lookat),
            lookat_sigma2=jnp.where(ok, found.lookat_uncertainty, state.lookat_sigma2),
            n_look_arounds=state.n_look_arounds + look.astype(jnp.int32),
            unreachable=(state.unreachable & ~allowed).at[found.goal_index].set(blocked | (state.unreachable[found.goal_index] & ~allowed[found.goal_index])),
            banned_at=state.banned_at.at[found.goal_index].set(jnp.where(blocked, state.map_updates, state.banned_at[found.goal_index])),
            escaping=jnp.bool_(False),
            n_plans=state.n_plans + 1,
            n_failed_plans=state.n_failed_plans + blocked.astype(jnp.int32),
            n_no_goal=state.n_no_goal + (~found.found).astype(jnp.int32),
            last_nodes=res.n_nodes,
            last_iterations=res.iterations,
            goal_log=state.goal_log.at[jnp.minimum(state.n_goals, GOAL_LOG - 1)].set(jnp.where(ok, found.goal, state.goal_log[jnp.minimum(state.n_goals, GOAL_LOG - 1)])),
            n_goals=state.n_goals + ok.astype(jnp.int32),
            near_planned=state.near_planned | (ok & (jnp.linalg.norm(jnp.asarray(goals_np) - found.goal[None, :], axis=1) <= REVISIT_RADIUS)),
        )

    def escape_now(state: PlannerState, vol: Volumes, pose) -> PlannerState:
        position = pose[:3, 3]
        target, found = nearest_free_point(vol, position, clearance(cfg), cfg.escape_max_dist)
        path, length = escape_path(position, target, cfg, cfg.max_path_len)
        ahead = position + pose[:3, 2]  # keep looking where the camera looks while escaping
        queue = observe_queue(jnp.zeros((cfg.n_lookat, 3)).at[0].set(ahead), jnp.zeros((cfg.n_lookat,), bool))
        pick = lambda new, old: jax.tree_util.tree_map(lambda a, b: jnp.where(found, a, b), new, old)
        return state.replace(
            mode=jnp.where(found, MOVE, STAY).astype(jnp.int32),
            plan_required=~found,
            stay_countdown=jnp.where(found, 0, cfg.stay_steps).astype(jnp.int32),
            path=pick(path, state.path),
            path_length=pick(length, state.path_length),
            path_cursor=jnp.where(found, 1, state.path_cursor).astype(jnp.int32),
            lookat=pick(queue, state.lookat),
            escaping=found,
            n_escapes=state.n_escapes + found.astype(jnp.int32),
        )

    def plan_or_escape(state: PlannerState, key, vol: Volumes, pose) -> PlannerState:
        position = pose[:3, 3]
        if not cfg.escape:
            return plan_now(state, key, vol, pose)
        start_free = point_free(vol, position, clearance(cfg))
        return jax.lax.cond(start_free, lambda s: plan_now(s, key, vol, pose), lambda s: escape_now(s, vol, pose), state)

    def do_move(state: PlannerState, vol: Volumes, pose):
        position = pose[:3, 3]
        waypoint = state.path[jnp.minimum(state.path_cursor, cfg.max_path_len - 1)]
        collision = ~segment_free(vol, position, waypoint, clearance(cfg), n_move_check) & ~state.escaping
        if efficient:  # look at the look-at points on the way (escape lines keep their view)
            looked, queue = look_while_moving(pose, waypoint, state.lookat, cfg, lambda p: line_of_sight(vol, p, state.lookat.points, cfg))
            moved = jnp.where(state.escaping, move_step(pose, waypoint, state.lookat.points[0], cfg), looked)
            lookat = jax.tree_util.tree_map(lambda a, b: jnp.where(state.escaping | collision, a, b), state.lookat, queue)
        else:
            moved = move_step(pose, waypoint, state.lookat.points[0], cfg)
            lookat = state.lookat
        cursor = state.path_cursor + 1
        arrived = cursor >= state.path_length
        # efficient: every look-at point already seen on the way -> the goal's targets are done, replan now
        seen_all = efficient & ~state.escaping & jnp.any(lookat.valid) & jnp.all(lookat.visited | ~lookat.valid)
        new_state = state.replace(
            lookat=lookat,
            path_cursor=jnp.where(collision, state.path_cursor, cursor),
            mode=jnp.where(collision, STAY, jnp.where(arrived, OBSERVE, MOVE)).astype(jnp.int32),
            plan_required=state.plan_required | collision | seen_all,
            stay_countdown=jnp.int32(0),
            n_collisions=state.n_collisions + collision.astype(jnp.int32),
        )
        return new_state, jnp.where(collision, pose, moved), jnp.where(collision, STAY, MOVE).astype(jnp.int32)

    def mark_seen(state: PlannerState, vol: Volumes, pose) -> ObserveQueue:
        # efficient: a look-at point in view now (with a line of sight on the map), or whose sigma^2 has halved since the plan, needs no turn
        lookat = state.lookat
        now = jax.vmap(lambda q: uncertainty_at(vol, q))(lookat.points)
        resolved = lookat.valid & (state.lookat_sigma2 > 0) & (now < 0.5 * state.lookat_sigma2)
        seen = lookat.valid & in_view(pose, lookat.points, cfg) & line_of_sight(vol, pose[:3, 3], lookat.points, cfg)
        return lookat.replace(visited=lookat.visited | resolved | seen)

    def do_observe(state: PlannerState, vol: Volumes, pose):
        sight = line_of_sight(vol, pose[:3, 3], state.lookat.points, cfg) if efficient else None
        new_pose, queue, done = observe_step(pose, state.lookat, cfg, in_view_counts=efficient, sight=sight)
        new_state = state.replace(
            lookat=queue, plan_required=state.plan_required | done, mode=jnp.where(done, STAY, OBSERVE).astype(jnp.int32)
        )
        return new_state, new_pose, jnp.int32(OBSERVE)

    def do_stay(state: PlannerState, vol: Volumes, pose):
        return state.replace(stay_countdown=jnp.maximum(state.stay_countdown - 1, 0).astype(jnp.int32)), pose, jnp.int32(STAY)

    def step(state: PlannerState, key, vol: Volumes, pose, sensed=None):
        pose = jnp.asarray(pose, jnp.float32)
        if sensed_counts and sensed is None:
            raise ValueError("planner.step: planning.counts_from='sensor' needs the sensed depths at planner.sensed_pixels (sensed=...)")
        map_sum = jnp.sum(vol.sdf)
        state = state.replace(
            map_updates=state.map_updates + (map_sum != state.map_sum).astype(jnp.int32), map_sum=map_sum, n_steps=state.n_steps + 1
        )
        if cfg.remember_refusals:
            vol = with_blocked(vol, state.blocked)
        if efficient:
            if sensed_counts:
                counts, first = observe_counts_sensed(state.seen_count, state.first_sigma2, vol, pose, view_dirs, sensed, cfg.view_range, n_view_samples)
            else:
                counts, first = observe_counts(state.seen_count, state.first_sigma2, vol, pose, view_dirs, cfg.view_range, n_view_samples)
            state = state.replace(seen_count=counts, first_sigma2=first, last_seen=jnp.where(counts > state.seen_count, state.n_steps, state.last_seen))
            # at the goal with nothing left to turn to: plan (and move) in this step instead of idling one
            lookat = mark_seen(state, vol, pose)
            at_goal = (state.mode == OBSERVE) | ((state.mode == MOVE) & (state.path_cursor >= state.path_length))
            idle = at_goal & ~jnp.any(lookat.valid & ~lookat.visited)
            state = state.replace(lookat=lookat, plan_required=state.plan_required | idle)
        should_plan = state.plan_required & (state.stay_countdown <= 0)
        state = jax.lax.cond(should_plan, lambda s: plan_or_escape(s, key, vol, pose), lambda s: s, state)
        mode = jnp.where((state.mode == MOVE) & (state.path_cursor >= state.path_length), OBSERVE, state.mode)
        return jax.lax.switch(mode, (do_move, do_observe, do_stay), state, vol, pose)

    def refused(state: PlannerState) -> PlannerState:
        # the move did not happen: Stay until the map has changed, then replan; the refused waypoint
        # (do_move advanced the cursor past it) is remembered as solid
        waypoint = state.path[jnp.clip(state.path_cursor - 1, 0, cfg.max_path_len - 1)]
        ijk = nearest_index((waypoint - jnp.asarray(bound_np[:, 0])) / cfg.voxel, vol_shape)
        blocked = state.blocked.at[ijk[0], ijk[1], ijk[2]].set(True) if cfg.remember_refusals else state.blocked
        return state.replace(
            mode=jnp.int32(STAY), plan_required=jnp.bool_(True), stay_countdown=jnp.int32(cfg.stay_steps), escaping=jnp.bool_(False), blocked=blocked
        )

    return Planner(
        goals=goals_np, init=init, step=step, refused=refused, allowed_goals=allowed_goals, cfg=cfg, distances=distances, search=search, path_to=path_to,
        sensed_pixels=sensed_pixels,
    )
