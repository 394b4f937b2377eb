"""The NARUTO planner's state (``PlannerState``) and its handle (``Planner``: the pure functions
``make_planner`` builds, plus the host-side summary, ``targets_left`` and timing hooks)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from narutojax.config import PlanningConfig
from narutojax.mapping.frame import MISS_DEPTH
from narutojax.timing import median_ms
from narutojax.trajectories import revisited_share

from .exploration import target_values
from .motion import ObserveQueue
from .rrt import clearance
from .volumes import Volumes, target_uncertainty

GOAL_LOG = 2048  # goals kept in PlannerState.goal_log for the summary's revisit share
REVISIT_RADIUS = 0.5  # metres: a goal this close to an earlier one counts as a revisit (the exploration issue)


@struct.dataclass
class PlannerState:
    """mode: () int32 MOVE/OBSERVE/STAY; plan_required: () bool; stay_countdown: () int32;
    goal: (3,), goal_index: () int32 the last goal searched (-1: none yet; its plan may have failed); path: (P, 3); path_length: () int32;
    path_cursor: () int32 next path point; lookat: ObserveQueue (L points, most uncertain
    first); unreachable: (G,) bool goals banned (their plans failed from a free start); banned_at: (G,)
    int32 map-update count of each ban; map_updates: () int32 map updates seen; map_sum: () float32
    checksum of the last SDF volume (a change = a map update); escaping: () bool the current path is
    an escape line (not checked on the map); seen_count: (X, Y, Z) int32 observations per voxel on the
    map and first_sigma2: (X, Y, Z) sigma^2 at the first one (variant "efficient"; zeros otherwise); counters n_plans, n_failed_plans, n_no_goal,
    n_collisions, n_escapes, n_look_arounds: () int32; last_nodes, last_iterations: () int32 of the last E-RRT;
    goal_log: (GOAL_LOG, 3) the goals of the successful plans in order (a fuller log keeps overwriting
    its last row), n_goals: () int32 how many there were; blocked: (X, Y, Z) bool voxels of waypoints
    the simulator refused (solid on the planner's map with ``remember_refusals``); last_seen: (X, Y, Z)
    int32 the step of each voxel's last observation (variant "efficient"; -2^30 before), n_steps: ()
    int32 steps taken; near_planned: (G,) bool goals within ``REVISIT_RADIUS`` of a goal planned to."""

    mode: jax.Array
    plan_required: jax.Array
    stay_countdown: jax.Array
    goal: jax.Array
    goal_index: jax.Array
    path: jax.Array
    path_length: jax.Array
    path_cursor: jax.Array
    lookat: ObserveQueue
    unreachable: jax.Array
    banned_at: jax.Array
    map_updates: jax.Array
    map_sum: jax.Array
    escaping: jax.Array
    n_escapes: jax.Array
    n_look_arounds: jax.Array
    seen_count: jax.Array
    first_sigma2: jax.Array
    lookat_sigma2: jax.Array
    n_plans: jax.Array
    n_failed_plans: jax.Array
    n_no_goal: jax.Array
    n_collisions: jax.Array
    last_nodes: jax.Array
    last_iterations: jax.Array
    goal_log: jax.Array
    n_goals: jax.Array
    blocked: jax.Array
    last_seen: jax.Array
    n_steps: jax.Array
    near_planned: jax.Array


@dataclass(frozen=True)
class Planner:
    """The NARUTO planner; implements ``planning.protocol.Planner`` with its ``timing`` hook.
    With ``variant="efficient"`` (ours, ``planning.exploration``): observation counts, retiring and
    frontier targets, diminishing returns and travel cost in the goal score, a goal away from the
    agent preferred (``min_goal_travel``), look-at points from at most ``lookat_views`` views
    (``goal_search.view_cover``), looked at while moving and in Observe until each is in view
    (``motion.in_view``, in a short tour), skipping those whose sigma^2 has halved since the plan,
    and replanning in the same step as soon as none is left.

    goals: (G, 3) goal space; init(pose (4, 4)) -> PlannerState;
    step(state, key, volumes, pose (4, 4), sensed=None) -> (state, next_pose (4, 4), action () int32),
    sensed: (R,) the depths the simulator measured at ``sensed_pixels`` from ``pose`` (with
    ``counts_from="sensor"``; else None); sensed_pixels: (R,) int32 camera pixels, or None;
    refused(state) -> state: the simulator refused the last move (ground-truth collision);
    allowed_goals(state) -> (G,) bool goals not under a ban; cfg: the PlanningConfig it was built with;
    the parts of a plan: distances(key, volumes, position) -> (reachable (X, Y, Z) bool, lattice
    distance field (X, Y, Z) int32 or None), search(volumes, state, reachable, dist, position, allowed)
    -> GoalSearchResult, path_to(key, volumes, dist, position, goal) -> PlanResult (E-RRT or lattice,
    ``resolved_path_planner``); timing(state, volumes, pose) -> dict and summary(state) -> dict (the
    methods below)."""

    goals: np.ndarray
    init: Callable
    step: Callable
    refused: Callable
    allowed_goals: Callable
    cfg: PlanningConfig
    distances: Callable | None = None
    search: Callable | None = None
    path_to: Callable | None = None
    sensed_pixels: np.ndarray | None = None

    def summary(self, state: PlannerState) -> dict:
        """What the planner did, for metrics.json and the progress bar (host; the optional protocol
        hook ``summary``): plans, failed plans, plans that found no goal, escapes, look-arounds, map
        collisions, goals banned now, goals planned to, and the share of those within
        ``REVISIT_RADIUS`` of an earlier goal (the first ``GOAL_LOG`` goals)."""
        return {
            "plans": int(state.n_plans),
            "failed_plans": int(state.n_failed_plans),
            "no_goal_plans": int(state.n_no_goal),
            "escapes": int(state.n_escapes),
            "look_arounds": int(state.n_look_arounds),
            "map_collisions": int(state.n_collisions),
            "banned_goals": int(np.sum(~np.asarray(self.allowed_goals(state)))),
            "goals": int(state.n_goals),
            "goals_revisited_share": revisited_share(np.asarray(state.goal_log)[: min(int(state.n_goals), GOAL_LOG)], REVISIT_RADIUS),
            "blocked_voxels": int(np.sum(np.asarray(state.blocked))),
        }

    def goal_sample(self, state: PlannerState) -> dict:
        """The current goal and look-at targets (host; the optional protocol hook behind goals.npz and
        the live viewer): the module's ``goal_sample``."""
        return goal_sample(state)

    def targets_left(self, state: PlannerState, volumes: Volumes) -> float:
        """The largest target value left (host; the optional protocol hook behind ``loop.stop_when_done``):
        sigma^2 on the surface band (paper) or the efficient planner's targets (retired ones out,
        frontiers in)."""
        cfg = self.cfg
        if cfg.variant == "efficient":
            values, _ = target_values(state.seen_count, state.first_sigma2, volumes, cfg.surface_band, clearance(cfg), cfg.retire_after, cfg.retire_ratio)
        else:
            values = target_uncertainty(volumes, cfg.surface_band)
        return float(jnp.max(values))

    def timing(self, state: PlannerState, volumes: Volumes, pose) -> dict:
        """Median ms (3 calls after a warm-up) of the planner's modules on a map and pose (the runner
        calls it on the run's final ones): ``planning_step_ms``, one ``step`` that must replan
        (reachability + goal search + path, then the first move; ``self.step``, so a wrapped step is
        what is timed), and ``reachability_ms`` (with the lattice distance field where the planner
        uses one), ``goal_search_ms`` and, when a goal is found, ``rrt_ms``: the path planner alone
        (E-RRT or lattice, the key kept for the E-RRT). Host code, not jit-able."""
        pose = jnp.asarray(pose, jnp.float32)
        position = pose[:3, 3]
        key = jax.random.PRNGKey(2)
        allowed = self.allowed_goals(state)
        replanning = state.replace(plan_required=jnp.bool_(True), stay_countdown=jnp.int32(0))
        step = self.step
        if self.sensed_pixels is not None:  # every sensed ray a miss: the counts' longest rays
            sensed = jnp.full((len(self.sensed_pixels),), MISS_DEPTH, jnp.float32)
            step = lambda s, k, v, p: self.step(s, k, v, p, sensed=sensed)
        # traced one after another (each part's output shapes are the next one's inputs), compiled together
        lowered = [jax.jit(step).lower(replanning, key, volumes, pose), jax.jit(self.distances).lower(key, volumes, position)]
        reachable_like, dist_like = lowered[1].out_info
        lowered.append(jax.jit(self.search).lower(volumes, state, reachable_like, dist_like, position, allowed))
        lowered.append(jax.jit(self.path_to).lower(key, volumes, dist_like, position, lowered[2].out_info.goal))
        step, distances, search, path_to = compiled_together(lowered)
        out = {"planning_step_ms": median_ms(lambda: jax.block_until_ready(step(replanning, key, volumes, pose)[1]), repeats=3)}
        reachable, dist = distances(key, volumes, position)
        found = search(volumes, state, reachable, dist, position, allowed)
        out["reachability_ms"] = median_ms(lambda: jax.block_until_ready(distances(key, volumes, position)[0]), repeats=3)
        out["goal_search_ms"] = median_ms(lambda: jax.block_until_ready(search(volumes, state, reachable, dist, position, allowed).goal), repeats=3)
        if bool(found.found):
            out["rrt_ms"] = median_ms(lambda: jax.block_until_ready(path_to(key, volumes, dist, position, found.goal).path), repeats=3)
        return out


def compiled_together(lowered: list) -> list:
    """[``jax.stages.Lowered``] compiled two at a time: XLA compiles a program on one core (and lets
    go of the GIL), so a 2-core host compiles the timing hook's four programs in about half the wall
    time. -> [compiled executables], in order."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=2) as pool:
        return list(pool.map(lambda program: program.compile(), lowered))


def goal_sample(state: PlannerState) -> dict:
    """The planner's current goal and look-at targets. state: with ``goal`` (3,), ``goal_index`` () and
    ``lookat`` (an ``ObserveQueue``: points (L, 3), valid (L,)). -> {"goal": (3,) float32, NaN before
    the first goal, "targets": (L, 3) float32, "target_valid": (L,) bool}."""
    goal = np.asarray(state.goal, np.float32).reshape(3)
    if int(np.asarray(state.goal_index)) < 0:
        goal = np.full(3, np.nan, np.float32)
    return {"goal": goal, "targets": np.asarray(state.lookat.points, np.float32).reshape(-1, 3), "target_valid": np.asarray(state.lookat.valid, bool).reshape(-1)}
