"""The efficient planner's pieces (planning.exploration) against slow references, and its behaviour:
a never-resolvable target retires, a frontier behind a door becomes the goal."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from narutojax.geometry import look_at
from narutojax.ground_truth.distance import gt_sdf_grid
from narutojax.planning import exploration as ex
from narutojax.planning.box_scenes import box_room
from narutojax.planning.goal_search import line_of_sight
from narutojax.planning.motion import in_view
from narutojax.planning.planner import MOVE, make_planner
from narutojax.planning.volumes import volumes_from_arrays
from tests.planning_worlds import CFG, small_world


def reference_ray_voxels(vol, origin, direction, far, n):
    """Python loop: march the samples, stop after the first sample at or inside a map surface."""
    d = np.asarray(direction, np.float64) / np.linalg.norm(direction)
    out = []
    sdf, org, dims = np.asarray(vol.sdf), np.asarray(vol.origin, np.float64), np.array(vol.shape)
    for i in range(n):
        p = np.asarray(origin, np.float64) + (i + 0.5) * far / n * d
        idx = np.round((p - org) / vol.voxel).astype(int)
        if np.any(idx < 0) or np.any(idx >= dims):
            break
        out.append((idx[0] * dims[1] + idx[1]) * dims[2] + idx[2])
        if sdf[tuple(idx)] <= 0:
            break
    return out


@pytest.mark.slow
def test_ray_voxels_match_a_python_march():
    vol, _ = small_world()
    rng = np.random.default_rng(0)
    for _ in range(20):
        origin = rng.uniform([0.3, 0.3, 0.3], [1.5, 1.7, 1.7]).astype(np.float32)
        direction = rng.normal(size=3).astype(np.float32)
        flat, valid = jax.jit(lambda o, d: ex.ray_voxels(vol, o, d, 5.0, 100), )(jnp.asarray(origin), jnp.asarray(direction))
        got = np.asarray(flat)[np.asarray(valid)].tolist()
        assert got == reference_ray_voxels(vol, origin, direction, 5.0, 100)


@pytest.mark.slow
def test_one_frame_of_the_default_ray_grid_observes_the_free_space_it_sees():
    # a voxel the camera sees but no count ray crosses stays "unknown" and becomes a frontier target
    # the agent goes back for (an office run: two thirds of its frontier voxels lay in some frame's view)
    vol, _ = small_world()
    pose = look_at(jnp.array([0.3, 1.0, 1.2]), jnp.array([2.9, 1.0, 0.8]))
    cfg = dataclasses.replace(CFG, lookat_view_share=0.9)
    centres = np.asarray(vol.origin) + 0.1 * np.stack(np.meshgrid(*[np.arange(n) for n in vol.shape], indexing="ij"), -1).reshape(-1, 3)
    inner = np.asarray(jax.jit(in_view, static_argnums=2)(pose, jnp.asarray(centres, jnp.float32), cfg))
    sight = np.asarray(jax.jit(line_of_sight, static_argnums=3)(vol, pose[:3, 3], jnp.asarray(centres, jnp.float32), cfg))
    near = np.linalg.norm(centres - np.asarray(pose[:3, 3]), axis=1) < 3.0
    seen_free = inner & sight & near & (np.asarray(vol.sdf).reshape(-1) > 0.1)

    def missed(n_u, n_v):
        dirs = ex.count_ray_directions(cfg.view_hfov_deg, cfg.view_vfov_deg, n_u, n_v)
        counts, _ = jax.jit(ex.observe_counts, static_argnums=(5, 6))(jnp.zeros(vol.shape, jnp.int32), jnp.zeros(vol.shape), vol, pose, dirs, cfg.view_range, 100)
        return np.mean(np.asarray(counts).reshape(-1)[seen_free] == 0)

    assert seen_free.sum() > 3000
    assert missed(*CFG.view_rays) < 0.01  # the default grid: 1.9 deg between rays, about a voxel at 3 m
    assert missed(24, 14) > 0.3  # the old 24 x 14 grid left a third of it unknown


@pytest.mark.slow
def test_counts_frontier_and_retirement_by_hand():
    vol, _ = small_world()
    counts = jnp.zeros(vol.shape, jnp.int32)
    first = jnp.zeros(vol.shape, jnp.float32)
    pose = look_at(jnp.array([0.6, 1.0, 1.0]), jnp.array([2.0, 1.0, 1.0]))
    dirs = ex.view_directions((12 / (2 * np.tan(np.pi / 4)), 7 / (2 * np.tan(np.radians(29.5))), 5.5, 3.0), 12, 7, 12, 7)
    counts, first = ex.observe_counts(counts, first, vol, pose, dirs, 5.0, 100)
    c = np.asarray(counts)
    assert c.max() == 1 and c.sum() > 50  # each voxel once per step
    assert np.all(np.asarray(first)[c > 0] == 3.0) and np.all(np.asarray(first)[c == 0] == 0.0)
    behind = np.round((np.array([0.2, 1.0, 1.0]) - np.asarray(vol.origin)) / 0.1).astype(int)
    assert c[tuple(behind)] == 0  # behind the camera
    counts2, first2 = ex.observe_counts(counts, first, vol, pose, dirs, 5.0, 100)
    assert int(np.asarray(counts2).max()) == 2
    # frontier: unknown voxels beside known free ones, by loops
    front = np.asarray(ex.frontier(counts2, vol, 0.08))
    sdf = np.asarray(vol.sdf)
    known_free = (np.asarray(counts2) > 0) & (sdf > 0.08)
    want = np.zeros_like(front)
    for i, j, k in np.ndindex(*front.shape):
        if np.asarray(counts2)[i, j, k] == 0:
            for di, dj, dk in ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)):
                a, b, cc = i + di, j + dj, k + dk
                if 0 <= a < front.shape[0] and 0 <= b < front.shape[1] and 0 <= cc < front.shape[2] and known_free[a, b, cc]:
                    want[i, j, k] = True
    assert np.array_equal(front, want) and front.sum() > 0
    # retirement: seen twice, sigma^2 unchanged -> retired at retire_after=2, not at 3; a dropped one never
    assert np.array_equal(np.asarray(ex.retired(counts2, first2, vol, 2, 0.8)), np.asarray(counts2) >= 2)
    assert not np.any(np.asarray(ex.retired(counts2, first2, vol, 3, 0.8)))
    dropped = vol.replace(uncertainty=jnp.full(vol.shape, 1.0))
    assert not np.any(np.asarray(ex.retired(counts2, first2, dropped, 2, 0.8)))


@pytest.mark.integration
def test_a_never_resolvable_target_retires():
    vol, bound = small_world()
    unc = np.full(vol.shape, 0.02, np.float32)  # everything resolved ...
    sdf = np.asarray(vol.sdf)
    band = (sdf >= 0) & (sdf < 0.05)
    planted = band & (np.arange(vol.shape[0])[:, None, None] >= 25)  # ... but the far wall, which never learns
    unc[planted] = 3.0
    stubborn = vol.replace(uncertainty=jnp.asarray(unc))
    cfg = dataclasses.replace(CFG, retire_after=5)
    planner = make_planner(cfg, bound)
    step = jax.jit(planner.step)
    pose = look_at(jnp.array([1.0, 1.0, 1.0]), jnp.array([2.9, 1.0, 1.0]))
    state = planner.init(pose)
    state, _, _ = step(state, jax.random.PRNGKey(0), stubborn, pose)
    values, _ = ex.target_values(state.seen_count, state.first_sigma2, stubborn, cfg.surface_band, 0.08, cfg.retire_after, cfg.retire_ratio)
    assert float(jnp.sum(jnp.where(jnp.asarray(planted), values, 0.0))) > 0  # seen once: still a target
    for i in range(cfg.retire_after):
        state = state.replace(plan_required=jnp.bool_(False))
        state, _, _ = jax.jit(planner.step)(state, jax.random.PRNGKey(1 + i), stubborn, pose)  # in view, sigma^2 never drops
    seen_planted = jnp.asarray(planted) & (state.seen_count >= cfg.retire_after)
    assert int(jnp.sum(seen_planted)) > 10
    values, _ = ex.target_values(state.seen_count, state.first_sigma2, stubborn, cfg.surface_band, 0.08, cfg.retire_after, cfg.retire_ratio)
    assert float(jnp.max(jnp.where(seen_planted, values, 0.0))) == 0.0  # retired: no target any more


def door_world():
    """Two rooms (4 x 3 x 2 m) split at x = 2 m by a wall with a door at y 1.0-1.9 m, z < 1.9 m.
    -> (GT SDF on the 0.1 m lattice (X, Y, Z), bound (3, 2))."""
    wall = [((1.9, 0.0, 0.0), (2.1, 1.0, 2.0)), ((1.9, 1.9, 0.0), (2.1, 3.0, 2.0)), ((1.9, 1.0, 1.9), (2.1, 1.9, 2.0))]
    vertices, faces, bound = box_room(size=(4.0, 3.0, 2.0), furniture=wall)
    return gt_sdf_grid(vertices + np.float32(0.013), faces, bound), bound


@pytest.mark.integration
def test_a_frontier_behind_a_door_becomes_the_goal():
    """Two rooms joined by a door; the agent has seen only the first (its counts planted), where
    every surface is resolved: the only targets are the frontier voxels in the door, and the goal
    looks through it."""
    sdf, bound = door_world()
    vol = volumes_from_arrays(sdf, np.full(sdf.shape, 0.02, np.float32), bound, 0.1)  # the first room's surfaces: resolved
    x = np.asarray(vol.origin)[0] + 0.1 * np.arange(vol.shape[0])
    unknown_room = x[:, None, None] > 2.0
    # the map fills the unseen room in as solid (as a young network does), sigma^2 there untouched
    vol = vol.replace(sdf=jnp.asarray(np.where(unknown_room, -0.2, sdf).astype(np.float32)), uncertainty=jnp.asarray(np.where(unknown_room, 3.06, 0.02).astype(np.float32)))
    counts = np.where(unknown_room | (sdf <= 0.08), 0, 5).astype(np.int32)  # room one's free space known
    planner = make_planner(CFG, bound)
    pose = look_at(jnp.array([0.8, 1.5, 1.0]), jnp.array([0.8, 0.5, 1.0]))  # looking away from the door
    state = planner.init(pose).replace(seen_count=jnp.asarray(counts), first_sigma2=jnp.full(vol.shape, 3.06))
    state, _, action = jax.jit(planner.step)(state, jax.random.PRNGKey(0), vol, pose)
    assert int(action) == MOVE and int(state.n_no_goal) == 0
    valid = np.asarray(state.lookat.valid)
    lookat, value = np.asarray(state.lookat.points)[valid], np.asarray(state.lookat_sigma2)[valid]
    front = lookat[:, 0] >= 2.0 - 1e-4  # frontier voxels in / beyond the door
    assert front.sum() >= 2 and np.all((lookat[front, 1] > 0.95) & (lookat[front, 1] < 1.95))  # in the door
    # the targets spread (target_cell): the door's cubes give a few frontier voxels each, most
    # uncertain first; the rest of the goal's view is resolved surface (sigma^2 0.02)
    assert front[0] and np.array_equal(front, value > 1.0) and np.allclose(value[~front], 0.02)
    paper = make_planner(dataclasses.replace(CFG, variant="paper"), bound)
    paper_state, _, _ = jax.jit(paper.step)(paper.init(pose), jax.random.PRNGKey(0), vol, pose)
    paper_lookat = np.asarray(paper_state.lookat.points)[np.asarray(paper_state.lookat.valid)]
    assert np.all(paper_lookat[:, 0] < 2.0)  # the paper's surface-band targets: only the resolved first room


@pytest.mark.integration
def test_look_while_moving_keeps_both_limits_and_sees_look_at_points_on_the_way():
    import math

    from narutojax.planning.motion import look_while_moving, observe_queue
    from narutojax.planning.planner import OBSERVE

    furniture = [((0.4, 0.3, 0.0), (1.2, 0.9, 0.75)), ((2.2, 1.5, 0.0), (2.9, 2.4, 1.2))]
    vertices, faces, bound = box_room(size=(3.4, 2.8, 2.2), furniture=furniture)
    sdf = gt_sdf_grid(vertices + np.float32(0.013), faces, bound)
    vol = volumes_from_arrays(sdf, np.random.default_rng(0).uniform(0.01, 3.0, sdf.shape).astype(np.float32), bound, 0.1)
    # the kernel: one step toward a waypoint, the view turns toward the closest pending point
    pose = look_at(jnp.array([1.5, 1.4, 1.2]), jnp.array([2.5, 1.4, 1.2]))
    queue = observe_queue(jnp.array([[2.5, 1.5, 1.2], [1.5, 2.5, 1.2], [0.5, 1.4, 1.2]]), jnp.ones(3, bool))
    new_pose, new_queue = look_while_moving(pose, jnp.array([1.7, 1.4, 1.2]), queue, CFG)
    assert np.linalg.norm(np.asarray(new_pose[:3, 3] - pose[:3, 3])) <= CFG.max_translation + 1e-6
    assert bool(new_queue.visited[0]) and not bool(new_queue.visited[2])  # ahead: seen on the way; behind: not
    # the planner: limits over a run, and fewer points left to Observe than look-at points planned
    planner = make_planner(CFG, bound)
    step = jax.jit(planner.step)
    pose = look_at(jnp.array([1.7, 1.2, 1.0]), jnp.array([1.7, 0.2, 1.0]))
    state = planner.init(pose)
    positions, rotations, left_at_arrival = [np.asarray(pose[:3, 3])], [np.asarray(pose[:3, :3])], []
    for i in range(80):
        before = state
        state, pose, action = step(state, jax.random.PRNGKey(i), vol, pose)
        positions.append(np.asarray(pose[:3, 3]))
        rotations.append(np.asarray(pose[:3, :3]))
        if int(before.mode) == MOVE and int(state.mode) == OBSERVE:
            left_at_arrival.append((int(np.sum(np.asarray(state.lookat.valid & ~state.lookat.visited))), int(np.sum(np.asarray(state.lookat.valid)))))
    steps = np.linalg.norm(np.diff(np.asarray(positions), axis=0), axis=1)
    angles = [math.acos(np.clip((np.trace(a.T @ b) - 1) / 2, -1, 1)) for a, b in zip(rotations[:-1], rotations[1:])]
    assert steps.max() <= CFG.max_translation + 1e-5 and max(angles) <= math.radians(CFG.max_rotation_deg) + 1e-4
    assert left_at_arrival and any(left < planned for left, planned in left_at_arrival), left_at_arrival


@pytest.mark.slow
def test_line_of_sight_on_the_map_and_facing_is_not_seeing():
    from narutojax.planning.goal_search import line_of_sight
    from narutojax.planning.motion import look_while_moving, observe_queue

    vol, _ = small_world()  # a 3 x 2 x 2 m room with a box at x 1.8-2.4, y 0.6-1.2, z 0-1
    eye = jnp.array([0.8, 0.9, 0.5])
    points = jnp.array([[2.8, 0.9, 0.5], [0.8, 0.9, 1.8], [1.8, 0.9, 0.5], [2.4, 0.9, 1.5]])
    sight = np.asarray(jax.jit(lambda e, p: line_of_sight(vol, e, p, CFG))(eye, points))
    # behind the box: hidden; straight up: clear; on the box's front face: seen (one voxel short);
    # above the box's far edge: the line clears the box top (z 1.125 over its near edge, x 1.8)
    np.testing.assert_array_equal(sight, [False, True, True, True])
    # facing a point does not see it: behind the box, or beyond view_range, it stays pending
    pose = look_at(eye, jnp.array([2.8, 0.9, 0.5]))
    queue = observe_queue(jnp.array([[2.8, 0.9, 0.5], [0.8 + CFG.view_range + 1.0, 0.9, 0.5]]), jnp.ones(2, bool))
    ahead = eye + jnp.array([0.05, 0.0, 0.0])
    _, after = jax.jit(lambda q: look_while_moving(pose, ahead, q, CFG, lambda p: line_of_sight(vol, p, q.points, CFG)))(queue)
    assert not np.any(np.asarray(after.visited))
    _, unoccluded = jax.jit(lambda q: look_while_moving(pose, ahead, q, CFG))(queue)
    np.testing.assert_array_equal(np.asarray(unoccluded.visited), [True, False])  # no map: in view counts, range still holds


@pytest.mark.integration
def test_a_goal_whose_look_at_points_were_all_seen_on_the_way_is_replanned():
    vol, bound = small_world()
    planner = make_planner(CFG, bound)
    step = jax.jit(planner.step)
    pose = look_at(jnp.array([0.8, 1.0, 1.0]), jnp.array([2.0, 1.0, 1.0]))
    state, pose, action = step(planner.init(pose), jax.random.PRNGKey(0), vol, pose)
    assert int(action) == MOVE and int(state.n_plans) == 1 and not bool(state.plan_required)
    done = state.replace(lookat=state.lookat.replace(visited=state.lookat.valid))  # as if all seen on the way
    state2, _, _ = step(done, jax.random.PRNGKey(1), vol, pose)
    assert bool(state2.plan_required)
    state3, _, _ = step(state2, jax.random.PRNGKey(2), vol, pose)
    assert int(state3.n_plans) == 2


@pytest.mark.integration
def test_observe_skips_look_at_points_whose_sigma2_halved():
    from narutojax.planning.motion import in_view
    from narutojax.planning.planner import OBSERVE

    vol, bound = small_world()
    planner = make_planner(CFG, bound)
    step = jax.jit(planner.step)
    pose = look_at(jnp.array([0.8, 1.0, 1.0]), jnp.array([2.0, 1.0, 1.0]))
    state, pose, _ = step(planner.init(pose), jax.random.PRNGKey(0), vol, pose)
    planned = np.asarray(state.lookat_sigma2)[np.asarray(state.lookat.valid)]
    assert len(planned) and np.all(planned > 0)
    observing = state.replace(mode=jnp.int32(OBSERVE), path_cursor=state.path_length, lookat=state.lookat.replace(visited=jnp.zeros_like(state.lookat.visited)))
    resolved = vol.replace(uncertainty=vol.uncertainty * 0.3)  # every target's sigma^2 dropped below half
    after, _, action = step(observing, jax.random.PRNGKey(1), resolved, pose)
    assert int(after.n_plans) == int(observing.n_plans) + 1  # nothing left to turn to: replanned in the same step
    behind = observing.lookat.valid & ~np.asarray(in_view(pose, observing.lookat.points, CFG))
    assert np.any(np.asarray(behind))  # some look-at points need a turn ...
    kept, _, action = step(observing, jax.random.PRNGKey(1), vol, pose)
    assert int(kept.n_plans) == int(observing.n_plans) and int(action) == OBSERVE  # ... so, unresolved, the agent turns


@pytest.mark.integration
def test_at_a_goal_with_every_look_at_point_in_view_the_planner_moves_on_in_the_same_step():
    from narutojax.planning.motion import observe_queue
    from narutojax.planning.planner import OBSERVE

    vol, bound = small_world()
    planner = make_planner(CFG, bound)
    step = jax.jit(planner.step)
    pose = look_at(jnp.array([0.8, 1.0, 1.0]), jnp.array([2.0, 1.0, 1.0]))
    state = planner.init(pose)
    ahead = jnp.array([[1.8, 1.0, 1.0], [1.8, 1.1, 0.9]])  # straight ahead: in view from the start
    queue = observe_queue(jnp.zeros((CFG.n_lookat, 3)).at[:2].set(ahead), jnp.zeros((CFG.n_lookat,), bool).at[:2].set(True))
    observing = state.replace(mode=jnp.int32(OBSERVE), plan_required=jnp.bool_(False), lookat=queue, n_plans=jnp.int32(1))
    after, new_pose, action = step(observing, jax.random.PRNGKey(1), vol, pose)
    assert int(after.n_plans) == 2 and int(action) == MOVE  # planned and moved, no idle Observe step
    assert np.linalg.norm(np.asarray(new_pose[:3, 3] - pose[:3, 3])) > 0.0
    behind = observe_queue(jnp.zeros((CFG.n_lookat, 3)).at[0].set(jnp.array([0.2, 1.0, 1.0])), jnp.zeros((CFG.n_lookat,), bool).at[0].set(True))
    turning, _, action = step(observing.replace(lookat=behind), jax.random.PRNGKey(1), vol, pose)
    assert int(turning.n_plans) == 1 and int(action) == OBSERVE  # a point behind the agent: it turns first


@pytest.mark.integration
def test_a_target_just_observed_is_pending_until_the_map_could_learn_from_it():
    vol, bound = small_world()
    unc = np.full(vol.shape, 0.02, np.float32)
    sdf = np.asarray(vol.sdf)
    planted = (sdf >= 0) & (sdf < 0.05) & (np.arange(vol.shape[0])[:, None, None] >= 25)  # the far wall: the only target
    unc[planted] = 3.0
    vol = vol.replace(uncertainty=jnp.asarray(unc))
    known = dict(seen_count=jnp.ones(vol.shape, jnp.int32), first_sigma2=jnp.full(vol.shape, 3.0))  # all observed once: no frontier
    facing = look_at(jnp.array([1.0, 1.0, 1.0]), jnp.array([2.9, 1.0, 1.0]))
    cfg = dataclasses.replace(CFG, revisit_factor=1.0)  # this test is about the targets, not the goals
    planner = make_planner(cfg, bound)
    step = jax.jit(planner.step)
    state, _, _ = step(planner.init(facing).replace(**known), jax.random.PRNGKey(0), vol, facing)
    seen_now = np.asarray(state.last_seen) == int(state.n_steps)
    assert int(state.n_steps) == 1 and np.sum(seen_now & planted) > 10
    origin = np.asarray(vol.origin)

    def lookat_voxels(s):
        points = np.asarray(s.lookat.points)[np.asarray(s.lookat.valid)]
        return [tuple(i) for i in np.round((points - origin) / 0.1).astype(int)]

    # the wall's voxels it sees now are pending: none of them is a look-at point of the plan
    assert int(state.n_goals) == 1 and lookat_voxels(state) and not any(seen_now[v] for v in lookat_voxels(state))
    assert all(planted[v] for v in lookat_voxels(state))
    eager = make_planner(dataclasses.replace(cfg, pending_steps=0), bound)
    eager_state, _, action = jax.jit(eager.step)(eager.init(facing).replace(**known), jax.random.PRNGKey(0), vol, facing)
    assert int(eager_state.n_goals) == 1 and int(action) == MOVE and any(seen_now[v] for v in lookat_voxels(eager_state))
    # pending_steps later (the agent looked away meanwhile) the wall is a target again
    away = look_at(jnp.array([1.0, 1.0, 1.0]), jnp.array([0.0, 1.0, 1.0]))
    later = state.replace(n_steps=state.n_steps + CFG.pending_steps, plan_required=jnp.bool_(True), stay_countdown=jnp.int32(0))
    later, _, action = step(later, jax.random.PRNGKey(1), vol, away)
    assert int(later.n_goals) == 2 and int(action) == MOVE
    assert any(seen_now[v] for v in lookat_voxels(later)) and all(planted[v] for v in lookat_voxels(later))


@pytest.mark.integration
def test_goals_near_a_goal_planned_before_are_discounted():
    vol, bound = small_world()
    known = dict(seen_count=jnp.ones(vol.shape, jnp.int32), first_sigma2=jnp.full(vol.shape, 3.0))
    pose = look_at(jnp.array([0.6, 1.0, 1.0]), jnp.array([2.9, 1.0, 1.0]))
    planner = make_planner(dataclasses.replace(CFG, pending_steps=0), bound)
    state, _, _ = jax.jit(planner.step)(planner.init(pose).replace(**known), jax.random.PRNGKey(0), vol, pose)
    goal = np.asarray(state.goal)
    want = np.linalg.norm(planner.goals - goal[None, :], axis=1) <= 0.5
    np.testing.assert_array_equal(np.asarray(state.near_planned), want)
    assert 1 < want.sum() < len(want)
    # the next search: those goals' scores times revisit_factor, the others unchanged
    position = pose[:3, 3]
    reachable, dist = planner.distances(jax.random.PRNGKey(0), vol, position)
    allowed = planner.allowed_goals(state)
    weighted = np.asarray(planner.search(vol, state, reachable, dist, position, allowed).scores)
    plain = np.asarray(planner.search(vol, state.replace(near_planned=jnp.zeros_like(state.near_planned)), reachable, dist, position, allowed).scores)
    np.testing.assert_allclose(weighted, np.where(want, CFG.revisit_factor * plain, plain), rtol=1e-6)
    assert np.any(want & (plain > 0))


def test_seen_halving_discounts_observed_surface_by_its_count_and_leaves_frontiers_and_unseen_whole():
    vol, _ = small_world()
    sdf = np.asarray(vol.sdf)
    unc = np.full(vol.shape, 2.0, np.float32)
    vol = vol.replace(uncertainty=jnp.asarray(unc))
    band = (sdf >= 0) & (sdf < 0.05)
    counts = np.zeros(vol.shape, np.int32)
    counts[sdf > 0.3] = 1  # the open inside is known free: band voxels beside it that are unknown are frontiers
    ii = np.argwhere(band)
    seen = ii[::2]  # half the band observed, 0..9 times
    counts[tuple(seen.T)] = np.arange(len(seen)) % 10
    first = np.where(counts > 0, 2.0, 0.0).astype(np.float32)
    whole, front_w = ex.target_values(jnp.asarray(counts), jnp.asarray(first), vol, 0.05, 0.08, 30, 0.8)
    halved, front_h = ex.target_values(jnp.asarray(counts), jnp.asarray(first), vol, 0.05, 0.08, 30, 0.8, None, 5.0)
    whole, halved, front = np.asarray(whole), np.asarray(halved), np.asarray(front_h)
    assert np.array_equal(front, np.asarray(front_w))
    for i, j, k in ii[:200]:
        n, f = counts[i, j, k], front[i, j, k]
        want = 2.0 if (f or n == 0) else 2.0 / (1.0 + n / 5.0)
        assert abs(halved[i, j, k] - want) < 1e-6 and abs(whole[i, j, k] - 2.0) < 1e-6
    assert np.array_equal(halved == 0, whole == 0)  # the same voxels are targets


@pytest.mark.integration
def test_the_planner_scores_observed_surface_at_its_discounted_value_and_frontiers_whole():
    """The door world of the frontier test, room one's surfaces observed 20 times with sigma^2 still
    2.0 (fewer than retire_after observations: not retired). The goal looks through the door either
    way; its look-at values are what the search scored: 2.0 for room one at sigma^2, 2.0 / (1 + 20 / 5)
    with seen_halving=5, and the door's frontier voxels at the initial 3.06 first in both."""
    sdf, bound = door_world()
    x = np.asarray(bound)[0, 0] + 0.1 * np.arange(sdf.shape[0])
    unknown_room = x[:, None, None] > 2.0
    vol = volumes_from_arrays(np.where(unknown_room, -0.2, sdf).astype(np.float32), np.broadcast_to(np.where(unknown_room, 3.06, 2.0), sdf.shape).astype(np.float32), bound, 0.1)
    counts = np.broadcast_to(np.where(unknown_room, 0, 20), sdf.shape)  # room one: free space and surfaces observed 20 times
    pose = look_at(jnp.array([0.8, 1.5, 1.0]), jnp.array([0.8, 0.5, 1.0]))

    def lookat(halving):
        planner = make_planner(dataclasses.replace(CFG, seen_halving=halving), bound)
        state = planner.init(pose).replace(seen_count=jnp.asarray(counts), first_sigma2=jnp.full(vol.shape, 3.06))
        state, _, action = jax.jit(planner.step)(state, jax.random.PRNGKey(0), vol, pose)
        assert int(action) == MOVE
        valid = np.asarray(state.lookat.valid)
        return np.asarray(state.lookat.points)[valid], np.asarray(state.lookat_sigma2)[valid]

    for halving, surface_value in ((0.0, 2.0), (5.0, 2.0 / (1.0 + 20.0 / 5.0))):
        points, value = lookat(halving)
        door = points[:, 0] >= 2.0 - 1e-4
        assert door[0] and np.all((points[door, 1] > 0.95) & (points[door, 1] < 1.95))
        assert np.allclose(value[door], 3.06) and (~door).any() and np.allclose(value[~door], surface_value)


def test_a_negative_seen_halving_is_refused_by_name():
    _, bound = small_world()
    with pytest.raises(ValueError, match="seen_halving"):
        make_planner(dataclasses.replace(CFG, seen_halving=-1.0), bound)
