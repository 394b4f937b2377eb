"""The pieces both planners share (``paper_planner``, ``efficient_planner``): the fixed goal space and
lattice (``PlannerSetup``), the initial state, goal bans, reachability and lattice distances, the
plan (goal search -> path, or a look-around, or a ban and Stay), the escape line, the Move checks,
Stay, the simulator's refusal and the step's dispatch (Algorithm 1: plan when required, then act).

Every function is pure and jit-able; ``setup`` holds only static values and constant arrays.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from narutojax.config import PlanningConfig

from .escape import escape_path, nearest_free_point
from .geodesic import lattice_plan
from .goal_search import goal_space
from .motion import observe_queue
from .planner_state import GOAL_LOG, REVISIT_RADIUS, Planner, PlannerState
from .protocol import MOVE, OBSERVE, STAY
from .reachability import UNREACHED, lattice_distance, reach_from_distance, reachability_mask
from .rrt import clearance, failed_plan, plan_with_retry
from .volumes import Volumes, grid_shape, nearest_index, point_free, segment_free, segment_samples


@dataclass(frozen=True)
class PlannerSetup:
    """What a planner fixes when it is built: cfg; bound (3, 2) float32; goals (G, 3) float32 the goal
    space and goal_ijk (G, 3) int32 their lattice indices; vol_shape the planning lattice's shape;
    n_move_check: collision samples of one Move; lattice_paths: paths on the free lattice (else
    E-RRT); geodesic_travel: goals are scored by their lattice path length (the distance field is
    computed)."""

    cfg: PlanningConfig
    bound: np.ndarray
    goals: np.ndarray
    goal_ijk: jax.Array
    vol_shape: tuple
    n_move_check: int
    lattice_paths: bool
    geodesic_travel: bool

    @property
    def n_goals(self) -> int:
        return int(self.goals.shape[0])


def resolved_path_planner(cfg: PlanningConfig) -> str:
    """The path planner a config uses: ``cfg.path_planner``, with "auto" = "errt" for the paper's
    variant and "lattice" for the efficient one. -> "errt" | "lattice"."""
    if cfg.path_planner == "auto":
        return "lattice" if cfg.variant == "efficient" else "errt"
    return cfg.path_planner


def planner_setup(cfg: PlanningConfig, bound, geodesic_travel: bool) -> PlannerSetup:
    """The static setup of a planner over ``bound`` (3, 2) (concrete)."""
    goals = goal_space(bound, cfg)
    bound_np = np.asarray(bound, np.float32)
    return PlannerSetup(
        cfg=cfg,
        bound=bound_np,
        goals=goals,
        goal_ijk=jnp.asarray(np.round((goals - bound_np[:, 0]) / cfg.voxel).astype(np.int32)),
        vol_shape=grid_shape(bound, cfg.voxel),
        n_move_check=segment_samples(cfg.max_translation, cfg.collision_step),
        lattice_paths=resolved_path_planner(cfg) == "lattice",
        geodesic_travel=geodesic_travel,
    )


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


def initial_state(setup: PlannerSetup, pose) -> PlannerState:
    """The planner state at ``pose`` (4, 4): Stay with a plan required, no goal, nothing seen."""
    cfg, shape, n_goals = setup.cfg, setup.vol_shape, setup.n_goals
    position = jnp.asarray(pose, jnp.float32)[:3, 3]
    zero = jnp.int32(0)
    return PlannerState(
        mode=jnp.int32(STAY), plan_required=jnp.bool_(True), stay_countdown=zero, goal=position, goal_index=jnp.int32(-1),
        path=jnp.broadcast_to(position, (cfg.max_path_len, 3)), path_length=jnp.int32(1), path_cursor=jnp.int32(1),
        lookat=observe_queue(jnp.zeros((cfg.n_lookat, 3)), jnp.zeros((cfg.n_lookat,), bool)),
        unreachable=jnp.zeros((n_goals,), bool), banned_at=jnp.zeros((n_goals,), jnp.int32), map_updates=zero, map_sum=jnp.float32(jnp.nan),
        escaping=jnp.bool_(False), n_escapes=zero, n_look_arounds=zero,
        seen_count=jnp.zeros(shape, jnp.int32), first_sigma2=jnp.zeros(shape, jnp.float32), lookat_sigma2=jnp.zeros((cfg.n_lookat,), jnp.float32),
        n_plans=zero, n_failed_plans=zero, n_no_goal=zero, n_collisions=zero, last_nodes=zero, last_iterations=zero,
        goal_log=jnp.zeros((GOAL_LOG, 3), jnp.float32), n_goals=zero, blocked=jnp.zeros(shape, bool),
        last_seen=jnp.full(shape, -(2**30), jnp.int32), n_steps=zero, near_planned=jnp.zeros((n_goals,), bool),
    )


def allowed_goals(setup: PlannerSetup, state: PlannerState):
    """(G,) bool: the goals not banned (a ban expires after ``ban_map_updates`` map updates)."""
    cfg = setup.cfg
    expired = (cfg.ban_map_updates > 0) & (state.map_updates - state.banned_at >= cfg.ban_map_updates)
    return ~state.unreachable | expired


def distances(setup: PlannerSetup, key, vol: Volumes, position, exclude=None):
    """The reachability mask (X, Y, Z) bool and, where used, the lattice distance field from the
    agent (X, Y, Z) int32 (None otherwise); exclude: (X, Y, Z) bool lattice points the fill leaves
    out (the efficient planner's ``open_to_outside``), or None."""
    cfg = setup.cfg
    if not (setup.lattice_paths or setup.geodesic_travel):
        return reachability_mask(key, vol, position, cfg), None
    dist = lattice_distance(vol, position, cfg, exclude=exclude)
    reachable = reach_from_distance(vol, dist, position, cfg) if cfg.reachability == "lattice" else reachability_mask(key, vol, position, cfg)
    return reachable, dist


def goal_travel(setup: PlannerSetup, dist):
    """Metres of lattice path from the agent to each goal, inf where the fill never got. -> (G,)."""
    ijk = setup.goal_ijk
    steps = dist[ijk[:, 0], ijk[:, 1], ijk[:, 2]]
    return jnp.where(steps < UNREACHED, (steps + 1).astype(jnp.float32) * setup.cfg.voxel, jnp.inf)


def goal_reachable(setup: PlannerSetup, reachable):
    """(G,) bool: the reachability mask at each goal (all True with goals_reachable off)."""
    if not setup.cfg.goals_reachable:
        return jnp.ones((setup.n_goals,), bool)
    ijk = setup.goal_ijk
    return reachable[ijk[:, 0], ijk[:, 1], ijk[:, 2]]


def path_to(setup: PlannerSetup, key, vol: Volumes, dist, position, goal):
    """The path to ``goal`` (3,): the shortest free lattice path, or E-RRT. -> ``rrt.PlanResult``."""
    if setup.lattice_paths:
        return lattice_plan(vol, dist, position, goal, setup.cfg)
    return plan_with_retry(key, vol, position, goal, setup.cfg)


def plan_now(setup: PlannerSetup, search: Callable, state: PlannerState, key, vol: Volumes, pose, exclude=None) -> PlannerState:
    """Plan from ``pose``: reachability, the goal ``search(vol, state, reachable, dist, position,
    allowed, heading) -> GoalSearchResult``, a path to the goal. Success -> Move; a goal without a path
    is banned -> Stay; no goal -> look around (``no_goal_look_around``) or Stay."""
    cfg = setup.cfg
    position = pose[:3, 3]
    k_reach, k_rrt = jax.random.split(key)
    reachable, dist = distances(setup, k_reach, vol, position, exclude)
    allowed = allowed_goals(setup, state)
    found = search(vol, state, reachable, dist, position, allowed & goal_reachable(setup, reachable), pose[:3, :3])
    res = jax.lax.cond(found.found, lambda: path_to(setup, k_rrt, vol, dist, position, found.goal), lambda: failed_plan(position, cfg.max_path_len))
    ok = found.found & res.success
    blocked = found.found & ~res.success
    look = ~found.found & cfg.no_goal_look_around
    queue = observe_queue(found.lookat, found.lookat_valid)
    around = observe_queue(look_around_points(position, cfg.n_lookat), jnp.ones((cfg.n_lookat,), bool))
    queue = jax.tree_util.tree_map(lambda a, b: jnp.where(look, a, b), around, queue)
    pick = lambda new, old: jax.tree_util.tree_map(lambda a, b: jnp.where(ok | look, a, b), new, old)
    log_row = jnp.minimum(state.n_goals, GOAL_LOG - 1)
    g = found.goal_index
    return state.replace(
        mode=jnp.where(ok, MOVE, jnp.where(look, OBSERVE, STAY)).astype(jnp.int32),
        plan_required=~(ok | look),
        stay_countdown=jnp.where(ok | look, 0, cfg.stay_steps).astype(jnp.int32),
        goal=jnp.where(found.found, found.goal, state.goal),
        goal_index=jnp.where(found.found, g, state.goal_index).astype(jnp.int32),
        path=pick(res.path, state.path),
        path_length=pick(res.path_length, state.path_length),
        path_cursor=jnp.where(ok, 1, state.path_cursor).astype(jnp.int32),
        lookat=pick(queue, state.lookat),
        lookat_sigma2=jnp.where(ok, found.lookat_uncertainty, state.lookat_sigma2),
        n_look_arounds=state.n_look_arounds + look.astype(jnp.int32),
        unreachable=(state.unreachable & ~allowed).at[g].set(blocked | (state.unreachable[g] & ~allowed[g])),
        banned_at=state.banned_at.at[g].set(jnp.where(blocked, state.map_updates, state.banned_at[g])),
        escaping=jnp.bool_(False),
        n_plans=state.n_plans + 1,
        n_failed_plans=state.n_failed_plans + blocked.astype(jnp.int32),
        n_no_goal=state.n_no_goal + (~found.found).astype(jnp.int32),
        last_nodes=res.n_nodes,
        last_iterations=res.iterations,
        goal_log=state.goal_log.at[log_row].set(jnp.where(ok, found.goal, state.goal_log[log_row])),
        n_goals=state.n_goals + ok.astype(jnp.int32),
        near_planned=state.near_planned | (ok & (jnp.linalg.norm(jnp.asarray(setup.goals) - found.goal[None, :], axis=1) <= REVISIT_RADIUS)),
    )


def escape_now(setup: PlannerSetup, state: PlannerState, vol: Volumes, pose) -> PlannerState:
    """The map puts the agent in its own collision zone: an escape line to the nearest free lattice
    point (ours, docs/DEVIATIONS.md), looking where the camera looks; none within reach -> Stay."""
    cfg = setup.cfg
    position = pose[:3, 3]
    target, found = nearest_free_point(vol, position, clearance(cfg), cfg.escape_max_dist)
    path, length = escape_path(position, target, cfg, cfg.max_path_len)
    ahead = position + pose[:3, 2]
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


def plan_or_escape(setup: PlannerSetup, plan: Callable, state: PlannerState, key, vol: Volumes, pose) -> PlannerState:
    """``plan(state, key, vol, pose)`` from a free start, else (with ``escape``) the escape line."""
    if not setup.cfg.escape:
        return plan(state, key, vol, pose)
    start_free = point_free(vol, pose[:3, 3], clearance(setup.cfg))
    return jax.lax.cond(start_free, lambda s: plan(s, key, vol, pose), lambda s: escape_now(setup, s, vol, pose), state)


def next_waypoint(setup: PlannerSetup, state: PlannerState, vol: Volumes, pose):
    """The path point a Move heads for and whether that segment collides on the current map (an
    escape line is never checked). -> (waypoint (3,), collision () bool)."""
    cfg = setup.cfg
    waypoint = state.path[jnp.minimum(state.path_cursor, cfg.max_path_len - 1)]
    collision = ~segment_free(vol, pose[:3, 3], waypoint, clearance(cfg), setup.n_move_check) & ~state.escaping
    return waypoint, collision


def moved_state(state: PlannerState, lookat, collision, replan):
    """The state after a Move step: on a collision Stay (and replan), else advance the cursor (Observe
    after the last path point); replan: () bool a replan is wanted anyway."""
    cursor = state.path_cursor + 1
    arrived = cursor >= state.path_length
    return state.replace(
        lookat=lookat,
        path_cursor=jnp.where(collision, state.path_cursor, cursor),
        mode=jnp.where(collision, STAY, jnp.where(arrived, OBSERVE, MOVE)).astype(jnp.int32),
        plan_required=state.plan_required | collision | replan,
        stay_countdown=jnp.int32(0),
        n_collisions=state.n_collisions + collision.astype(jnp.int32),
    )


def do_stay(state: PlannerState, vol: Volumes, pose):
    """Stay: the pose does not change; the countdown runs. -> (state, pose, STAY)."""
    return state.replace(stay_countdown=jnp.maximum(state.stay_countdown - 1, 0).astype(jnp.int32)), pose, jnp.int32(STAY)


def count_map_update(state: PlannerState, vol: Volumes) -> PlannerState:
    """A step's bookkeeping: a changed SDF volume counts as a map update (bans expire by them); steps."""
    map_sum = jnp.sum(vol.sdf)
    return state.replace(map_updates=state.map_updates + (map_sum != state.map_sum).astype(jnp.int32), map_sum=map_sum, n_steps=state.n_steps + 1)


def act(plan: Callable, do_move: Callable, do_observe: Callable, state: PlannerState, key, vol: Volumes, pose):
    """Algorithm 1's act: plan when required and no Stay countdown runs, then Move / Observe / Stay
    (a Move past its last path point observes). -> (state, next pose (4, 4), action () int32)."""
    should_plan = state.plan_required & (state.stay_countdown <= 0)
    state = jax.lax.cond(should_plan, lambda s: plan(s, key, vol, pose), lambda s: s, state)
    mode = jnp.where((state.mode == MOVE) & (state.path_cursor >= state.path_length), OBSERVE, state.mode)
    return jax.lax.switch(mode, (do_move, do_observe, do_stay), state, vol, pose)


def refused(setup: PlannerSetup, state: PlannerState) -> PlannerState:
    """The simulator refused the move: Stay until the map has changed, then replan; the refused
    waypoint (the Move advanced the cursor past it) is remembered as solid (``remember_refusals``)."""
    cfg = setup.cfg
    waypoint = state.path[jnp.clip(state.path_cursor - 1, 0, cfg.max_path_len - 1)]
    ijk = nearest_index((waypoint - jnp.asarray(setup.bound[:, 0])) / cfg.voxel, setup.vol_shape)
    blocked = state.blocked.at[ijk[0], ijk[1], ijk[2]].set(True) if cfg.remember_refusals else state.blocked
    return state.replace(mode=jnp.int32(STAY), plan_required=jnp.bool_(True), stay_countdown=jnp.int32(cfg.stay_steps), escaping=jnp.bool_(False), blocked=blocked)


def planner_handle(setup: PlannerSetup, step: Callable, search: Callable, sensed_pixels=None) -> Planner:
    """The ``planner_state.Planner`` of a setup, its ``step`` and goal ``search``."""
    return Planner(
        goals=setup.goals,
        init=lambda pose: initial_state(setup, pose),
        step=step,
        refused=lambda state: refused(setup, state),
        allowed_goals=lambda state: allowed_goals(setup, state),
        cfg=setup.cfg,
        distances=lambda key, vol, position, exclude=None: distances(setup, key, vol, position, exclude),
        search=search,
        path_to=lambda key, vol, dist, position, goal: path_to(setup, key, vol, dist, position, goal),
        sensed_pixels=sensed_pixels,
    )
