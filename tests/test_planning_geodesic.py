"""The lattice distance field and the shortest-path planner on it, against plain references."""

import collections
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from narutojax.config import PlanningConfig
from narutojax.ground_truth.distance import gt_sdf_grid
from narutojax.planning import geodesic, reachability
from narutojax.planning.box_scenes import box_room
from narutojax.planning.rrt import clearance
from narutojax.planning.volumes import segment_free, volumes_from_arrays
from tests.path_checks import path_ends_and_steps

pytestmark = pytest.mark.xdist_group("geodesic")  # the module fixture is built once, on one worker

CFG = dataclasses.replace(PlanningConfig(), max_path_len=256)
WALL = ((1.95, 0.0, 0.0), (2.05, 2.2, 2.0))  # splits the room, a door at y in [2.2, 3.0]
CHAMBER = ((0.4, 2.0, 0.3), (1.2, 2.8, 1.3), 0.1)  # hollow box: free inside, walled off


@pytest.fixture(scope="module")
def vol():
    vertices, faces, bound = box_room(size=(4.0, 3.0, 2.0), furniture=[WALL], chambers=[CHAMBER])
    sdf = gt_sdf_grid(vertices + np.float32(0.013), faces, bound)
    return volumes_from_arrays(sdf, np.ones_like(sdf), bound, 0.1)


def bfs_reference(vol, start, cfg):
    """Breadth-first search over the free lattice (6-neighbours) from the seeds, in Python."""
    free = np.zeros(vol.shape, bool)
    free[1:-1, 1:-1, 1:-1] = (np.asarray(vol.sdf) > clearance(cfg))[1:-1, 1:-1, 1:-1]  # the outermost layer: the bound's margin
    seeds = np.asarray(reachability.lattice_seeds(vol, jnp.asarray(start, jnp.float32), cfg))
    dist = np.full(free.shape, reachability.UNREACHED, np.int64)
    queue = collections.deque()
    for ijk in zip(*np.nonzero(seeds)):
        dist[ijk] = 0
        queue.append(ijk)
    while queue:
        i, j, k = queue.popleft()
        for di, dj, dk in ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)):
            n = (i + di, j + dj, k + dk)
            if all(0 <= n[a] < free.shape[a] for a in range(3)) and free[n] and dist[n] == reachability.UNREACHED:
                dist[n] = dist[i, j, k] + 1
                queue.append(n)
    return dist


@pytest.mark.slow
def test_lattice_distance_equals_breadth_first_search(vol):
    start = np.array([1.0, 0.5, 1.0], np.float32)
    got = np.asarray(jax.jit(lambda s: reachability.lattice_distance(vol, s, CFG))(jnp.asarray(start)))
    want = bfs_reference(vol, start, CFG)
    np.testing.assert_array_equal(got, want)
    assert (want < reachability.UNREACHED).sum() > 1000
    border = np.ones(got.shape, bool)
    border[1:-1, 1:-1, 1:-1] = False
    assert np.all(got[border] == reachability.UNREACHED)  # the bound's margin layer is never navigable
    # the chamber's free inside is never reached
    inside = np.asarray(reachability.lattice_distance(vol, jnp.asarray([0.8, 2.4, 0.8]), CFG)) < reachability.UNREACHED
    assert not np.any(inside & (want < reachability.UNREACHED))


def _check_path(vol, res, start, goal, cfg):
    path = path_ends_and_steps(res, start, goal, cfg, start_atol=1e-6)  # a lattice path starts exactly at the agent
    assert bool(_all_segments_free(vol, res.path, clearance(cfg)))  # the whole padded buffer: one shape, one compile
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


@jax.jit
def _all_segments_free(vol, path, radius):
    return jnp.all(jax.vmap(lambda a, b: segment_free(vol, a, b, radius, 8))(path[:-1], path[1:]))


@pytest.mark.slow
def test_path_through_the_door_is_near_the_shortest(vol):
    start, goal = np.array([1.0, 0.5, 1.0], np.float32), np.array([3.0, 0.5, 1.0], np.float32)
    res = geodesic.plan_on_lattice(vol, jnp.asarray(start), jnp.asarray(goal), CFG)
    assert bool(res.success) and not bool(res.overflow)
    length = _check_path(vol, res, start, goal, CFG)
    # any free path crosses the wall's slab at y >= 2.2 + clearance: at least two straight legs that long
    lower = 2 * np.hypot(0.95 - clearance(CFG), 2.2 + clearance(CFG) - 0.5)
    assert lower <= length <= 1.12 * lower  # corners sit on lattice points: 8 % over this bound here
    path = np.asarray(res.path)[: int(res.path_length)]
    crossing = path[np.abs(path[:, 0] - 2.0) < 0.05]
    assert crossing.size and crossing[:, 1].min() >= 2.2 + clearance(CFG) - 1e-3
    # string pulling leaves a handful of corners, not the lattice staircase
    assert int(res.iterations) <= 6 < int(res.n_nodes)


@pytest.mark.slow
def test_random_pairs_give_free_paths_no_longer_than_the_lattice_path(vol):
    rng = np.random.default_rng(0)
    dist_fn = jax.jit(lambda s: reachability.lattice_distance(vol, s, CFG))
    plans = 0
    for _ in range(8):
        start, goal = rng.uniform([0.2, 0.2, 0.2], [3.8, 1.9, 1.8], size=(2, 3)).astype(np.float32)
        dist = dist_fn(jnp.asarray(start))
        if int(geodesic.distance_at(dist, vol, jnp.asarray(goal))) >= reachability.UNREACHED:
            continue
        res = geodesic.lattice_plan(vol, dist, jnp.asarray(start), jnp.asarray(goal), CFG)
        assert bool(res.success)
        length = _check_path(vol, res, start, goal, CFG)
        assert np.linalg.norm(goal - start) - 1e-4 <= length
        assert length <= (int(geodesic.distance_at(dist, vol, jnp.asarray(goal))) + 2) * vol.voxel + 1e-4
        plans += 1
    assert plans >= 4


def test_goal_the_fill_never_reached_fails(vol):
    start, goal = jnp.asarray([1.0, 0.5, 1.0]), jnp.asarray([0.8, 2.4, 0.8])  # inside the sealed chamber
    res = geodesic.plan_on_lattice(vol, start, goal, CFG)
    assert not bool(res.success) and int(res.path_length) == 1 and not bool(res.overflow)
    np.testing.assert_allclose(np.asarray(res.path), np.broadcast_to(np.asarray(start), res.path.shape))


def test_a_path_longer_than_the_buffer_is_an_overflow(vol):
    small = dataclasses.replace(CFG, max_path_len=20)
    res = geodesic.plan_on_lattice(vol, jnp.asarray([1.0, 0.5, 1.0]), jnp.asarray([3.0, 0.5, 1.0]), small)
    assert not bool(res.success) and bool(res.overflow)


@pytest.mark.slow
def test_resample_against_hand_computed_points():
    corners = jnp.array([[0.0, 0.0, 0.0], [0.25, 0.0, 0.0], [0.25, 0.1, 0.0], [9.0, 9.0, 9.0]])
    path, length, fits = geodesic.resample(corners, jnp.int32(3), 0.1, 8)
    want = [[0, 0, 0], [0.25 / 3, 0, 0], [0.5 / 3, 0, 0], [0.25, 0, 0], [0.25, 0.1, 0]]
    assert int(length) == 5 and bool(fits)
    np.testing.assert_allclose(np.asarray(path)[:5], want, atol=1e-6)
    np.testing.assert_allclose(np.asarray(path)[5:], np.broadcast_to([0.25, 0.1, 0.0], (3, 3)), atol=1e-6)
    _, length, fits = geodesic.resample(corners, jnp.int32(3), 0.1, 4)
    assert not bool(fits) and int(length) == 4


@pytest.mark.integration
def test_efficient_planner_plans_the_lattice_path_and_scores_by_geodesic_travel():
    """Two rooms and a door; the agent in the first sees every surface resolved, the second is
    unknown. Its plan is the lattice plan to the goal it chose, and every goal's travel is the
    flood fill's lattice length (a goal in the sealed chamber: unreachable)."""
    from narutojax.geometry import look_at
    from narutojax.planning.planner import make_planner, resolved_path_planner
    from narutojax.planning.protocol import MOVE

    wall = [((1.9, 0.0, 0.0), (2.1, 1.0, 2.0)), ((1.9, 1.9, 0.0), (2.1, 3.0, 2.0)), ((1.9, 1.0, 1.9), (2.1, 1.9, 2.0))]
    vertices, faces, bound = box_room(size=(4.0, 3.0, 2.0), furniture=wall, chambers=[((0.3, 1.8, 0.3), (1.3, 2.8, 1.6), 0.1)])
    sdf = gt_sdf_grid(vertices + np.float32(0.013), faces, bound)
    x = np.asarray(bound)[0, 0] + 0.1 * np.arange(sdf.shape[0])
    unknown_room = x[:, None, None] > 2.0
    vol = volumes_from_arrays(np.where(unknown_room, -0.2, sdf), np.where(unknown_room & (sdf > -1e9), 3.06, 0.02), bound, 0.1)
    cfg = dataclasses.replace(PlanningConfig(), variant="efficient", efficient_goal_z_offsets=(1.0,), max_path_len=256)
    assert resolved_path_planner(cfg) == "lattice" and resolved_path_planner(dataclasses.replace(cfg, variant="paper")) == "errt"
    planner = make_planner(cfg, bound)
    pose = look_at(jnp.array([0.8, 0.4, 1.0]), jnp.array([0.8, 0.0, 1.0]))
    counts = np.where(unknown_room | (sdf <= 0.08), 0, 5).astype(np.int32)
    state = planner.init(pose).replace(seen_count=jnp.asarray(counts), first_sigma2=jnp.full(vol.shape, 3.06))
    state, _, action = jax.jit(planner.step)(state, jax.random.PRNGKey(0), vol, pose)
    assert int(action) == MOVE and int(state.n_failed_plans) == 0
    position = pose[:3, 3]
    want = geodesic.plan_on_lattice(vol, position, state.goal, cfg)
    assert int(state.path_length) == int(want.path_length) > 2
    np.testing.assert_allclose(np.asarray(state.path), np.asarray(want.path), atol=1e-6)
    # the goal search's travel: (layers + 1) voxels, inf where the fill never got
    reachable, dist = planner.distances(jax.random.PRNGKey(0), vol, position)
    travel_res = planner.search(vol, state, reachable, dist, position, planner.allowed_goals(state))
    d = np.asarray(dist)
    idx = np.round((planner.goals - np.asarray(bound)[:, 0]) / 0.1).astype(int)
    layers = d[idx[:, 0], idx[:, 1], idx[:, 2]]
    scores = np.asarray(travel_res.scores)
    assert np.all(scores[layers >= reachability.UNREACHED] <= 0.0)
    assert np.any((layers >= reachability.UNREACHED) & np.asarray(travel_res.goal_free))  # inside the sealed chamber: free, never reached


def test_open_to_outside_by_hand():
    from narutojax.planning.exploration import open_to_outside

    sdf = np.ones((5, 4, 2), np.float32)
    sdf[2, 1, :] = -0.1  # one solid column
    counts = np.ones((5, 4, 2), np.int32)
    counts[0, 3, :] = 0  # one unobserved column
    vol = volumes_from_arrays(sdf, np.ones_like(sdf), [[0, 0.4], [0, 0.3], [0, 0.1]], 0.1)

    def reference(i, j):  # horizontal axis directions known free to the border, the point included
        known = (counts[:, :, 0] > 0) & (sdf[:, :, 0] > 0)
        rays = [known[i:, j], known[: i + 1, j], known[i, j:], known[i, : j + 1]]
        return sum(bool(np.all(r)) for r in rays)

    for k in (1, 2, 3, 4):
        got = np.asarray(open_to_outside(jnp.asarray(counts), vol, k))[:, :, 0]
        want = np.array([[reference(i, j) >= k for j in range(4)] for i in range(5)])
        np.testing.assert_array_equal(got, want)
    assert not np.any(np.asarray(open_to_outside(jnp.asarray(counts), vol, 0)))


@pytest.mark.slow
def test_no_ceiling_the_fill_does_not_fly_over_the_walls():
    """Two rooms, a door, walls 2 m high and no ceiling under a 2.5 m bound: over the wall is
    shorter than through the door, but up there the map is free out to the bound's sides (the
    simulator's egress guard would refuse those moves), so with the map-egress exclusion the
    shortest path goes through the door."""
    from narutojax.planning.box_scenes import box, merge
    from narutojax.planning.exploration import open_to_outside

    parts = [box((0, 0, -0.1), (4, 3, 0))]  # floor
    parts += [box((-0.1, -0.1, 0), (4.1, 0, 2)), box((-0.1, 3, 0), (4.1, 3.1, 2)), box((-0.1, 0, 0), (0, 3, 2)), box((4, 0, 0), (4.1, 3, 2))]
    parts += [box((1.95, 0, 0), (2.05, 2.2, 2))]  # the inner wall, a door at y 2.2-3.0
    vertices, faces = merge(parts)
    bound = np.array([[-0.2, 4.2], [-0.2, 3.2], [-0.1, 2.5]], np.float32)
    sdf = -gt_sdf_grid(vertices + np.float32(0.013), faces, bound)  # no shell around the free space: inside the boxes is solid
    vol = volumes_from_arrays(sdf, np.ones_like(sdf), bound, 0.1)
    start, goal = jnp.asarray([1.0, 0.5, 1.0]), jnp.asarray([3.0, 0.5, 1.0])
    over = geodesic.lattice_plan(vol, reachability.lattice_distance(vol, start, CFG), start, goal, CFG)
    assert bool(over.success) and float(np.max(np.asarray(over.path)[: int(over.path_length), 2])) > 2.0
    outside = open_to_outside(jnp.ones(sdf.shape, jnp.int32), vol, 3)  # everything observed
    res = geodesic.lattice_plan(vol, reachability.lattice_distance(vol, start, CFG, exclude=outside), start, goal, CFG)
    path = np.asarray(res.path)[: int(res.path_length)]
    assert bool(res.success) and path[:, 2].max() < 2.0
    assert _check_path(vol, res, np.asarray(start), np.asarray(goal), CFG) > 2 * np.hypot(0.95 - clearance(CFG), 2.2 + clearance(CFG) - 0.5)
    # unobserved space is never "open": with no counts the fill may go over the wall again
    none = open_to_outside(jnp.zeros(sdf.shape, jnp.int32), vol, 3)
    assert not np.any(np.asarray(none))
