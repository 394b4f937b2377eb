"""The planner state machine (Algorithm 1) on a static GT map: plans, Move along the path,
Observe every look-at point, per-step limits, collisions on the map, failed plans."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from narutojax.config import PlanningConfig
from narutojax.geometry import look_at
from narutojax.planning.box_scenes import box_room
from narutojax.planning.gt_sdf import gt_sdf_grid
from narutojax.planning.planner import MOVE, OBSERVE, STAY, make_planner
from narutojax.planning.volumes import sdf_at, volumes_from_arrays

CFG = dataclasses.replace(PlanningConfig(), top_k=64, rrt_max_nodes=1024, rrt_max_iters=400, max_path_len=256)


def rotation_angle64(r0, r1):
    r = np.asarray(r0, np.float64).T @ np.asarray(r1, np.float64)
    s = 0.5 * np.linalg.norm([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    return math.atan2(s, 0.5 * (np.trace(r) - 1.0))


@pytest.fixture(scope="module")
def world():
    furniture = [((0.4, 0.3, 0.0), (1.2, 0.9, 0.75)), ((2.2, 1.5, 0.0), (2.9, 2.4, 1.2))]
    vertices, faces, bound = box_room(size=(3.4, 2.8, 2.2), furniture=furniture)
    sdf = gt_sdf_grid(vertices + np.float32(0.013), faces, bound)
    unc = np.random.default_rng(0).uniform(0.01, 3.0, sdf.shape).astype(np.float32)
    vol = volumes_from_arrays(sdf, unc, bound, 0.1)
    planner = make_planner(CFG, bound)
    return vol, planner, jax.jit(planner.step)


def _free_pose(vol, rng):
    lookup = jax.jit(jax.vmap(lambda p: sdf_at(vol, p)))
    while True:
        cand = rng.uniform([0.2, 0.2, 0.3], [3.2, 2.6, 1.9], size=(64, 3)).astype(np.float32)
        ok = cand[np.asarray(lookup(jnp.asarray(cand))) > 0.3]
        if len(ok):
            return look_at(jnp.asarray(ok[0]), jnp.asarray(ok[0] + rng.normal(size=3).astype(np.float32)))


def test_planner_cycle_and_step_limits_over_random_plans(world):
    vol, planner, step = world
    min_sdf = jax.jit(lambda a, b: jnp.min(jax.vmap(lambda t: sdf_at(vol, a + t * (b - a)))(jnp.linspace(0.0, 1.0, 11))))
    for seed in range(2):
        rng = np.random.default_rng(seed)
        pose = _free_pose(vol, rng)
        state = planner.init(pose)
        key = jax.random.PRNGKey(seed)
        counts = np.zeros(3, int)
        observed_all = 0
        for _ in range(110):
            key, sub = jax.random.split(key)
            new_state, new_pose, action = step(state, sub, vol, pose)
            action = int(action)
            counts[action] += 1
            p0, p1 = np.asarray(pose[:3, 3], np.float64), np.asarray(new_pose[:3, 3], np.float64)
            assert np.linalg.norm(p1 - p0) <= CFG.max_translation + 1e-6
            assert rotation_angle64(pose[:3, :3], new_pose[:3, :3]) <= math.radians(CFG.max_rotation_deg) + 1e-6
            if action == MOVE:  # exactly the next path point, on a segment free on the map (1 cm)
                np.testing.assert_allclose(p1, new_state.path[int(new_state.path_cursor) - 1], atol=1e-6)
                assert float(min_sdf(pose[:3, 3], new_pose[:3, 3])) > CFG.agent_radius
            else:
                np.testing.assert_allclose(p1, p0, atol=0)
            if int(state.mode) == OBSERVE and bool(new_state.plan_required):  # an Observe phase ended
                np.testing.assert_array_equal(new_state.lookat.visited, new_state.lookat.valid)
                assert int(np.sum(new_state.lookat.valid)) >= 1
                observed_all += 1
            state, pose = new_state, new_pose
        assert counts[MOVE] > 0 and counts[OBSERVE] > 0
        assert observed_all >= 1 and int(state.n_plans) >= 2
        assert int(state.n_collisions) == 0 and int(state.n_failed_plans) == 0


def test_collision_on_the_map_stays_and_replans(world):
    vol, planner, step = world
    pose = _free_pose(vol, np.random.default_rng(7))
    state = planner.init(pose)
    for i in range(30):  # until a Move with at least one path point left
        state, pose, action = step(state, jax.random.PRNGKey(i), vol, pose)
        if int(action) == MOVE and int(state.path_cursor) < int(state.path_length):
            break
    assert int(action) == MOVE
    waypoint = np.asarray(state.path[int(state.path_cursor)])
    i, j, k = np.floor((waypoint - np.asarray(vol.origin)) / 0.1).astype(int)
    sdf = np.array(vol.sdf)
    sdf[i : i + 2, j : j + 2, k : k + 2] = -0.05  # an obstacle appears on the map at the next path point
    blocked = vol.replace(sdf=jnp.asarray(sdf))
    plans = int(state.n_plans)
    state2, pose2, action2 = step(state, jax.random.PRNGKey(100), blocked, pose)
    assert int(action2) == STAY and int(state2.n_collisions) == 1 and bool(state2.plan_required)
    np.testing.assert_array_equal(pose2, pose)
    state3, _, _ = step(state2, jax.random.PRNGKey(101), blocked, pose2)
    assert int(state3.n_plans) == plans + 1


def test_failed_plan_marks_goal_unreachable_and_stays(world):
    vol, planner, step = world
    pose = _free_pose(vol, np.random.default_rng(3))
    idx = np.round((np.asarray(pose[:3, 3]) - np.asarray(vol.origin)) / 0.1).astype(int)
    sdf = np.array(vol.sdf)
    sdf[idx[0] - 2 : idx[0] + 3, idx[1] - 2 : idx[1] + 3, idx[2] - 2 : idx[2] + 3] = 0.03  # the agent sits in "collision"
    stuck = vol.replace(sdf=jnp.asarray(sdf))
    state = planner.init(pose)
    state, pose2, action = step(state, jax.random.PRNGKey(0), stuck, pose)
    assert int(action) == STAY and int(state.n_plans) == 1 and int(state.n_failed_plans) == 1
    first = int(state.goal_index)
    assert bool(state.unreachable[first]) and int(np.sum(state.unreachable)) == 1
    # the failing step is the first of stay_steps Stay steps
    assert int(state.stay_countdown) == CFG.stay_steps - 1 and bool(state.plan_required)
    for i in range(CFG.stay_steps - 1):
        state, pose2, action = step(state, jax.random.PRNGKey(1 + i), stuck, pose2)
        assert int(action) == STAY and int(state.n_plans) == 1
    state, pose2, action = step(state, jax.random.PRNGKey(50), stuck, pose2)
    assert int(state.n_plans) == 2 and int(state.n_failed_plans) == 2
    assert int(state.goal_index) != first and int(np.sum(state.unreachable)) == 2


def test_refused_move_stays_then_replans(world):
    vol, planner, step = world
    pose = _free_pose(vol, np.random.default_rng(11))
    state, pose, action = step(planner.init(pose), jax.random.PRNGKey(0), vol, pose)
    assert int(action) == MOVE
    state = planner.refused(state)
    assert int(state.mode) == STAY and bool(state.plan_required) and int(state.stay_countdown) == CFG.stay_steps
    assert planner.goals.shape == (19 * 16 * 3, 3)
