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
from narutojax.ground_truth.distance import gt_sdf_grid
from narutojax.planning.box_scenes import box_room
from narutojax.planning.planner import MOVE, OBSERVE, STAY, make_planner, with_blocked
from narutojax.planning.volumes import sdf_at, volumes_from_arrays

pytestmark = pytest.mark.xdist_group("planner")  # the module fixture is built once, on one worker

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


@pytest.mark.slow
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
        planned_goals = []
        for _ in range(110):
            key, sub = jax.random.split(key)
            new_state, new_pose, action = step(state, sub, vol, pose)
            if int(new_state.n_plans) > int(state.n_plans) and int(new_state.n_failed_plans) == int(state.n_failed_plans) and int(new_state.n_no_goal) == int(state.n_no_goal):
                planned_goals.append(np.asarray(new_state.goal))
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
        # the goal log holds every successful plan's goal in order, and the summary counts revisits
        assert int(state.n_goals) == len(planned_goals) >= 2
        np.testing.assert_array_equal(np.asarray(state.goal_log)[: len(planned_goals)], np.stack(planned_goals))
        summary = planner.summary(state)
        brute = sum(any(np.linalg.norm(planned_goals[j] - planned_goals[i]) <= 0.5 for j in range(i)) for i in range(len(planned_goals)))
        assert summary["goals"] == len(planned_goals) and summary["goals_revisited_share"] == pytest.approx(brute / len(planned_goals))


@pytest.mark.slow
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
    # it replans, or (when the new obstacle's band reaches the agent) escapes first
    assert int(state3.n_plans) + int(state3.n_escapes) == plans + int(state2.n_escapes) + 1


def _plant_dip(vol, pose, half: int = 2, value: float = 0.03):
    """The map claims geometry (SDF = value) in a (2 half + 1)^3 voxel block around the agent."""
    idx = np.round((np.asarray(pose[:3, 3]) - np.asarray(vol.origin)) / 0.1).astype(int)
    sdf = np.array(vol.sdf)
    sdf[idx[0] - half : idx[0] + half + 1, idx[1] - half : idx[1] + half + 1, idx[2] - half : idx[2] + half + 1] = value
    return vol.replace(sdf=jnp.asarray(sdf))


@pytest.mark.slow
def test_planted_dip_at_the_agent_is_escaped_and_the_next_plan_succeeds(world):
    vol, planner, step = world
    pose = _free_pose(vol, np.random.default_rng(3))
    stuck = _plant_dip(vol, pose)
    free_at = jax.jit(lambda p: sdf_at(stuck, p))
    assert float(free_at(pose[:3, 3])) <= CFG.agent_radius + CFG.collision_margin
    state = planner.init(pose)
    state, pose2, action = step(state, jax.random.PRNGKey(0), stuck, pose)
    assert int(action) == MOVE and int(state.n_escapes) == 1 and bool(state.escaping)
    assert int(state.n_plans) == 0 and int(state.n_failed_plans) == 0 and not np.any(np.asarray(state.unreachable))
    poses = [pose, pose2]
    for i in range(20):
        if int(state.n_plans) >= 1:
            break
        state, pose2, action = step(state, jax.random.PRNGKey(1 + i), stuck, pose2)
        poses.append(pose2)
    assert int(state.n_plans) == 1 and int(state.n_failed_plans) == 0 and int(state.n_escapes) == 1
    assert int(state.mode) == MOVE and not bool(state.escaping)  # the plan from the free point succeeded
    positions = np.asarray([np.asarray(p[:3, 3]) for p in poses])
    assert np.all(np.linalg.norm(np.diff(positions, axis=0), axis=1) <= CFG.max_translation + 1e-5)
    assert float(free_at(jnp.asarray(positions[-1]))) > CFG.agent_radius + CFG.collision_margin


@pytest.mark.integration
def test_escape_off_plans_from_the_dip_and_bans_the_goal(world):
    vol, _, _ = world
    cfg = dataclasses.replace(CFG, escape=False, goals_reachable=False)  # the paper's planner
    planner = make_planner(cfg, np.asarray(vol.bound))
    step = jax.jit(planner.step)
    pose = _free_pose(vol, np.random.default_rng(3))
    stuck = _plant_dip(vol, pose)
    state, _, action = step(planner.init(pose), jax.random.PRNGKey(0), stuck, pose)
    assert int(action) == STAY and int(state.n_failed_plans) == 1 and int(np.sum(state.unreachable)) == 1
    # goals only where the reachability mask holds: from the dip none is, so no plan fails and nothing is banned
    reach_only = make_planner(dataclasses.replace(cfg, goals_reachable=True), np.asarray(vol.bound))
    state, _, action = jax.jit(reach_only.step)(reach_only.init(pose), jax.random.PRNGKey(0), stuck, pose)
    assert int(state.n_failed_plans) == 0 and int(state.n_no_goal) == 1 and not np.any(np.asarray(state.unreachable))


@pytest.mark.integration
def test_failed_plan_bans_its_goal_until_the_map_changed_often_enough(world):
    vol, _, _ = world
    cfg = dataclasses.replace(CFG, rrt_max_iters=1, rrt_direct_line=False, plan_retries=0, ban_map_updates=3)  # plans fail from a free start
    planner = make_planner(cfg, np.asarray(vol.bound))
    step = jax.jit(planner.step)
    pose = _free_pose(vol, np.random.default_rng(5))
    state, pose, action = step(planner.init(pose), jax.random.PRNGKey(0), vol, pose)
    assert int(action) == STAY and int(state.n_failed_plans) == 1
    first = int(state.goal_index)
    assert bool(state.unreachable[first]) and not bool(planner.allowed_goals(state)[first])
    # the failing step is the first of stay_steps Stay steps; the same map is no map update
    assert int(state.stay_countdown) == cfg.stay_steps - 1 and bool(state.plan_required)
    for i in range(cfg.stay_steps - 1):
        state, pose, action = step(state, jax.random.PRNGKey(1 + i), vol, pose)
        assert int(action) == STAY and int(state.n_plans) == 1 and int(state.map_updates) == 1
    # map updates (a changed SDF volume) count toward the ban's expiry
    allowed = []
    for i in range(1, 4):
        updated = vol.replace(sdf=vol.sdf + 1e-4 * i)
        state, pose, _ = step(state.replace(plan_required=jnp.bool_(False)), jax.random.PRNGKey(20 + i), updated, pose)
        allowed.append(bool(planner.allowed_goals(state)[first]))
    assert int(state.map_updates) == 4 and allowed == [False, False, True]
    forever = make_planner(dataclasses.replace(cfg, ban_map_updates=0), np.asarray(vol.bound))
    assert not bool(forever.allowed_goals(state.replace(map_updates=jnp.int32(10**6)))[first])


@pytest.mark.slow
def test_refused_move_stays_then_replans(world):
    vol, planner, step = world
    pose = _free_pose(vol, np.random.default_rng(11))
    state, pose, action = step(planner.init(pose), jax.random.PRNGKey(0), vol, pose)
    assert int(action) == MOVE
    waypoint = np.asarray(state.path[int(state.path_cursor) - 1])
    state = planner.refused(state)
    assert int(state.mode) == STAY and bool(state.plan_required) and int(state.stay_countdown) == CFG.stay_steps
    # the refused waypoint's voxel is remembered, and solid on the planner's map from now on
    blocked = np.argwhere(np.asarray(state.blocked))
    np.testing.assert_array_equal(blocked, np.round((waypoint - np.asarray(vol.origin)) / 0.1).astype(int)[None, :])
    solid = with_blocked(vol, state.blocked)
    assert float(sdf_at(solid, jnp.asarray(vol.origin + blocked[0] * 0.1))) < 0 and planner.summary(state)["blocked_voxels"] == 1
    forget = make_planner(dataclasses.replace(CFG, remember_refusals=False), np.asarray(vol.bound))
    assert not np.any(np.asarray(forget.refused(state.replace(blocked=jnp.zeros_like(state.blocked))).blocked))
    assert planner.goals.shape == (19 * 16 * 3, 3)


@pytest.mark.integration
def test_no_goal_looks_around_in_place_within_the_limits(world):
    vol, planner, step = world
    nothing = vol.replace(uncertainty=jnp.zeros_like(vol.uncertainty))  # no target anywhere: no goal scores
    pose = _free_pose(vol, np.random.default_rng(4))
    state = planner.init(pose)
    poses = [pose]
    for i in range(60):
        state, pose, action = step(state, jax.random.PRNGKey(i), nothing, pose)
        poses.append(pose)
        if i == 0:
            assert int(action) == OBSERVE and int(state.n_no_goal) == 1 and int(state.n_look_arounds) == 1
        if int(state.n_look_arounds) == 2:
            break
    assert int(state.n_look_arounds) == 2  # one look-around done, the next plan found nothing again
    rot = [np.asarray(p[:3, :3]) for p in poses]
    angles = [rotation_angle64(a, b) for a, b in zip(rot[:-1], rot[1:])]
    assert max(angles) <= math.radians(CFG.max_rotation_deg) + 1e-6
    assert np.allclose([np.asarray(p[:3, 3]) for p in poses], np.asarray(poses[0][:3, 3]), atol=1e-6)  # in place
    yaws = np.unwrap([math.atan2(r[1, 2], r[0, 2]) for r in rot])
    assert np.ptp(yaws) > math.radians(300)  # it turned most of the way around
    staying = make_planner(dataclasses.replace(CFG, no_goal_look_around=False), np.asarray(vol.bound))
    _, _, action = jax.jit(staying.step)(staying.init(poses[0]), jax.random.PRNGKey(0), nothing, poses[0])
    assert int(action) == STAY
