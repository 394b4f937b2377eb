"""Planning speed figures for ``narutojax bench --json``: goal search and E-RRT, medians after compile.

- ``bench_goal_search``: one goal search on an office0-size volume (49 x 56 x 35 voxels, 2100
  goals, 300 targets): the GT SDF of a furnished box room, seeded random uncertainty, the
  lattice reachability mask of the room.
- ``bench_rrt``: E-RRT plans between seeded start/goal pairs in the free space (>= 0.3 m from
  surfaces) of the GT SDF volume of ``procedural:room`` (a furnished box room if the scene
  generator is unavailable).
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from narutojax.config import PlanningConfig
from narutojax.ground_truth.distance import gt_sdf_grid, gt_volumes
from narutojax.timing import median_ms

from .box_scenes import office_like_room
from .goal_search import goal_search, goal_space
from .reachability import reachability_mask
from .rrt import plan
from .volumes import volumes_from_arrays


def _median_ms(fn, repeats: int) -> float:
    """``narutojax.timing.median_ms`` of a JAX computation, waited for on each call."""
    return median_ms(lambda: jax.block_until_ready(fn()), repeats)


def office_volumes(seed: int = 0):
    """Volumes of the office0-size furnished box room (surfaces off the lattice) with seeded
    uniform uncertainty in [0.01, 3]."""
    vertices, faces, bound = office_like_room()
    sdf = gt_sdf_grid(vertices + np.float32(0.013), faces, bound)
    unc = np.random.default_rng(seed).uniform(0.01, 3.0, sdf.shape).astype(np.float32)
    return volumes_from_arrays(sdf, unc, bound, 0.1)


def bench_goal_search(repeats: int = 7, cfg: PlanningConfig | None = None) -> dict:
    """Median ms of one jitted goal search on the office0-size volume. -> {"goal_search_ms", ...}."""
    cfg = cfg or PlanningConfig()
    vol = office_volumes()
    bound = np.asarray(vol.bound)
    goals = jnp.asarray(goal_space(bound, cfg))
    reachable = reachability_mask(jax.random.PRNGKey(0), vol, jnp.array([2.3, 2.6, 1.5]), cfg)
    allowed = jnp.ones((goals.shape[0],), bool)
    ms = _median_ms(lambda: goal_search(vol, goals, reachable, allowed, cfg), repeats)
    reach_ms = _median_ms(lambda: reachability_mask(jax.random.PRNGKey(0), vol, jnp.array([2.3, 2.6, 1.5]), cfg), repeats)
    return {
        "goal_search_ms": round(ms, 2),
        "goal_search_volume": "x".join(str(n) for n in vol.shape),
        "goal_search_goals": int(goals.shape[0]),
        "reachability_ms": round(reach_ms, 2),
    }


def rrt_volumes():
    """(Volumes, name): GT SDF of procedural:room, or the office-size box room without the generator."""
    try:
        from narutojax import scenes

        scene = scenes.load("procedural:room")
        return gt_volumes(scene), "procedural:room"
    except ImportError:
        return office_volumes(), "box-room"


def free_pairs(vol, n: int, seed: int, clearance: float = 0.3) -> np.ndarray:
    """n seeded (start, goal) pairs of lattice points with SDF >= clearance, jittered by up to
    3 cm. -> (n, 2, 3) float32."""
    rng = np.random.default_rng(seed)
    free = np.argwhere(np.asarray(vol.sdf) >= clearance)
    pick = free[rng.integers(0, len(free), size=(n, 2))]
    return (np.asarray(vol.origin) + pick * vol.voxel + rng.uniform(-0.03, 0.03, (n, 2, 3))).astype(np.float32)


def bench_rrt(n_pairs: int = 30, cfg: PlanningConfig | None = None) -> dict:
    """Median ms per E-RRT plan over seeded free-space pairs, after compile. -> {"rrt_plan_ms", ...}."""
    cfg = cfg or PlanningConfig()
    vol, name = rrt_volumes()
    pairs = free_pairs(vol, n_pairs, seed=0)
    jax.block_until_ready(plan(jax.random.PRNGKey(0), vol, pairs[0, 0], pairs[0, 1], cfg))
    times, success, nodes = [], [], []
    for i, (start, goal) in enumerate(pairs):
        t0 = time.perf_counter()
        res = jax.block_until_ready(plan(jax.random.PRNGKey(i), vol, start, goal, cfg))
        times.append((time.perf_counter() - t0) * 1e3)
        success.append(bool(res.success))
        nodes.append(int(res.n_nodes))
    return {
        "rrt_plan_ms": round(float(np.median(times)), 3),
        "rrt_success_rate": round(float(np.mean(success)), 3),
        "rrt_mean_nodes": round(float(np.mean(nodes)), 1),
        "rrt_scene": name,
    }
