"""E-RRT, nearest neighbour, path validity and reachability."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from narutojax.config import PlanningConfig
from narutojax.ground_truth.distance import gt_sdf_grid
from narutojax.planning import reachability, rrt
from narutojax.planning.box_scenes import box_room
from narutojax.planning.volumes import sdf_at, volumes_from_arrays
from tests.path_checks import path_ends_and_steps

CFG = dataclasses.replace(
    PlanningConfig(), rrt_max_nodes=2048, rrt_max_iters=600, max_path_len=256, reach_max_nodes=4096, reach_max_iters=2048
)
CHAMBER = ((1.8, 1.2, 0.3), (2.6, 2.2, 1.3), 0.1)  # hollow box: its inside is free but walled off


@pytest.fixture(scope="module")
def scene():
    furniture = [((0.5, 0.3, 0.0), (1.2, 0.9, 0.8)), ((0.3, 1.4, 0.0), (1.0, 2.5, 1.6))]
    vertices, faces, bound = box_room(size=(3.0, 2.5, 2.0), furniture=furniture, chambers=[CHAMBER])
    sdf = gt_sdf_grid(vertices + np.float32(0.013), faces, bound)
    return volumes_from_arrays(sdf, np.ones_like(sdf), bound, 0.1)


def _free_points(vol, n, seed, clearance=0.12):
    """Points in the room's free space (outside the chamber), at least ``clearance`` from surfaces."""
    rng = np.random.default_rng(seed)
    lookup = jax.jit(jax.vmap(lambda p: sdf_at(vol, p)))
    out = []
    while len(out) < n:
        cand = rng.uniform([0.1, 0.1, 0.1], [2.9, 2.4, 1.9], size=(256, 3)).astype(np.float32)
        lo, hi = np.array(CHAMBER[0]), np.array(CHAMBER[1])
        outside = ~np.all((cand > lo - 0.05) & (cand < hi + 0.05), axis=1)
        out += list(cand[(np.asarray(lookup(jnp.asarray(cand))) > clearance) & outside])
    return np.array(out[:n])


@jax.jit
def _min_sdf(vol, points):
    return jnp.min(jax.vmap(lambda p: sdf_at(vol, p))(points))


def _check_path(vol, res, start, goal, cfg):
    path = path_ends_and_steps(res, start, goal, cfg)
    # every segment at 1 cm against the SDF it was planned on
    samples = []
    for a, b in zip(path[:-1], path[1:]):
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / 0.01)) + 1)
        samples.append(a[None] + np.linspace(0.0, 1.0, n)[:, None] * (b - a)[None])
    samples = np.concatenate(samples).astype(np.float32)
    padded = np.concatenate([samples, np.repeat(samples[:1], -len(samples) % 4096, axis=0)])
    assert float(_min_sdf(vol, jnp.asarray(padded))) > cfg.agent_radius
    return path


def test_nearest_node_equals_brute_force():
    rng = np.random.default_rng(0)
    tree = rrt.init_tree(jnp.zeros(3), 500)
    nodes = rng.uniform(-2, 2, size=(500, 3)).astype(np.float32)
    tree = tree.replace(nodes=jnp.asarray(nodes), count=jnp.int32(321))
    queries = rng.uniform(-3, 3, size=(64, 3)).astype(np.float32)
    got = jax.jit(jax.vmap(lambda q: rrt.nearest_node(tree, q)))(jnp.asarray(queries))
    want = [int(np.argmin(np.linalg.norm(nodes[:321] - q, axis=1))) for q in queries]
    np.testing.assert_array_equal(got, want)


def test_extend_line_adds_free_steps_toward_target(scene):
    cfg = CFG
    tree = rrt.init_tree(jnp.array([1.5, 1.0, 1.0]), 64)
    extend = jax.jit(lambda t, g: rrt.extend_line(t, scene, 0, g, 10, cfg))
    # open space: 0.35 m needs 4 nodes, the last exactly at the target
    tree1, n, reached = extend(tree, jnp.array([1.85, 1.0, 1.0]))
    assert int(n) == 4 and bool(reached) and int(tree1.count) == 5
    np.testing.assert_allclose(tree1.nodes[1:5, 0], [1.6, 1.7, 1.8, 1.85], atol=1e-5)
    np.testing.assert_array_equal(tree1.parents[1:5], [0, 1, 2, 3])
    # toward the floor: stops while the agent sphere is still free
    tree2, n, reached = extend(tree, jnp.array([1.5, 1.0, 0.0]))
    assert not bool(reached) and 7 <= int(n) <= 9
    last = tree2.nodes[int(tree2.count) - 1]
    assert float(sdf_at(scene, last)) > cfg.agent_radius
    assert float(sdf_at(scene, last - jnp.array([0.0, 0.0, 0.1]))) <= cfg.agent_radius + 0.03


def test_plan_does_not_recompile_for_new_start_goal(scene):
    pts = _free_points(scene, 4, seed=5)
    first = rrt.plan(jax.random.PRNGKey(0), scene, pts[0], pts[1], CFG)
    size = rrt.plan._cache_size()
    assert size >= 1
    second = rrt.plan(jax.random.PRNGKey(1), scene, pts[2], pts[3], CFG)
    assert bool(first.success) and bool(second.success)
    assert rrt.plan._cache_size() == size


@pytest.mark.parametrize(
    "overrides, n_pairs, min_success",
    [
        (dict(), 20, 19),
        (dict(rrt_direct_line=False, rrt_max_iters=3000, rrt_max_nodes=8192, max_path_len=1024), 10, 3),
        (dict(rrt_fast_tree=False), 10, 8),
    ],
)
@pytest.mark.slow
def test_paths_are_collision_free(scene, overrides, n_pairs, min_success):
    cfg = dataclasses.replace(CFG, **overrides)
    pts = _free_points(scene, 2 * n_pairs, seed=1)
    successes = 0
    for i in range(n_pairs):
        res = rrt.plan(jax.random.PRNGKey(i), scene, pts[2 * i], pts[2 * i + 1], cfg)
        if bool(res.success):
            successes += 1
            _check_path(scene, res, pts[2 * i], pts[2 * i + 1], cfg)
        assert int(res.n_nodes) <= cfg.rrt_max_nodes and int(res.iterations) <= cfg.rrt_max_iters
    assert successes >= min_success


def test_direct_line_in_open_space_takes_one_iteration(scene):
    start, goal = jnp.array([1.3, 0.5, 1.5]), jnp.array([2.7, 0.6, 1.6])
    res = rrt.plan(jax.random.PRNGKey(0), scene, start, goal, CFG)
    assert bool(res.success) and int(res.iterations) == 1
    path = _check_path(scene, res, np.asarray(start), np.asarray(goal), CFG)
    assert len(path) == int(np.ceil(np.linalg.norm(goal - start) / 0.1)) + 1


@pytest.mark.slow
def test_walled_off_goal_is_unreachable(scene):
    start = jnp.array([1.5, 0.6, 1.0])
    goal = jnp.array([2.2, 1.7, 0.8])  # inside the hollow chamber: free, but sealed
    assert float(sdf_at(scene, goal)) > 0.2
    res = rrt.plan_with_retry(jax.random.PRNGKey(0), scene, start, goal, CFG)
    assert not bool(res.success) and int(res.attempts) == 2 and int(res.path_length) == 1
    np.testing.assert_allclose(res.path[0], start, atol=1e-6)
    for mode in ("lattice", "rrt"):
        mask = np.asarray(
            reachability.reachability_mask(jax.random.PRNGKey(1), scene, start, dataclasses.replace(CFG, reachability=mode))
        )
        inner = tuple(np.round((np.array([[2.2, 1.7, 0.8], [2.0, 1.4, 0.5], [2.4, 2.0, 1.1]]) + 0.1) / 0.1).astype(int).T)
        assert not np.any(mask[inner]), mode
        assert mask[tuple(np.round((np.asarray(start) + 0.1) / 0.1).astype(int))], mode


@pytest.mark.slow
def test_lattice_reachability_matches_flood_fill_reference(scene):
    start = np.array([1.5, 0.6, 1.0], np.float32)
    got = np.asarray(reachability.reachability_mask(jax.random.PRNGKey(0), scene, jnp.asarray(start), CFG))
    sdf = np.asarray(scene.sdf)
    free = sdf > rrt.clearance(CFG)
    origin = np.asarray(scene.origin)
    seeds = []
    for idx in np.argwhere(free):
        c = origin + idx * 0.1
        if np.linalg.norm(c - start) <= 0.1 + 1e-6 and bool(
            rrt.segment_free(scene, jnp.asarray(start), jnp.asarray(c, jnp.float32), rrt.clearance(CFG), 6)
        ):
            seeds.append(tuple(idx))
    reached, frontier = set(seeds), list(seeds)
    while frontier:  # breadth-first search over free lattice points, one-voxel axis steps
        i, j, k = frontier.pop()
        for d in ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)):
            n = (i + d[0], j + d[1], k + d[2])
            if all(0 <= n[a] < sdf.shape[a] for a in range(3)) and free[n] and n not in reached:
                reached.add(n)
                frontier.append(n)
    want = np.zeros_like(free)
    for i, j, k in reached:
        for d in ((0, 0, 0), (1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)):
            n = (i + d[0], j + d[1], k + d[2])
            if all(0 <= n[a] < sdf.shape[a] for a in range(3)):
                want[n] = True
    for idx in np.argwhere(np.ones_like(free)):
        if np.linalg.norm(origin + idx * 0.1 - start) <= 0.1 + 1e-6:
            want[tuple(idx)] = True
    assert want.sum() > 0.5 * free.sum()
    np.testing.assert_array_equal(got, want)


@pytest.mark.integration
def test_procedural_room_paths_are_free_on_the_gt_sdf_and_the_mesh():
    """20 seeded pairs (the experiment script runs 100 per preset): every segment free at 1 cm on
    the GT SDF volume, and free of the mesh for the whole agent sphere by the simulator's exact
    check (the planning margin covers the trilinear overestimate of a 0.1 m SDF lattice near
    convex edges and thin legs)."""
    from narutojax import scenes
    from narutojax.ground_truth.distance import gt_volumes
    from narutojax.scenes.layout_space import sample_free_points
    from narutojax.sim import Sensor

    scene = scenes.load("procedural:room")
    vol = gt_volumes(scene)
    pts = sample_free_points(scene, 40, seed=3, clearance=0.3)
    sensor = Sensor(scene, threads=1)
    cfg = PlanningConfig()
    successes = 0
    for i in range(20):
        res = rrt.plan(jax.random.PRNGKey(i), vol, pts[i], pts[20 + i], cfg)
        if not bool(res.success):
            continue
        successes += 1
        path = _check_path(vol, res, pts[i], pts[20 + i], cfg)
        for a, b in zip(path[:-1], path[1:]):
            assert sensor.segment_free(a, b, radius=cfg.agent_radius, spacing=0.01)
    sensor.close()
    assert successes == 20


def test_full_volume_tree_stops_at_capacity(scene):
    start = jnp.array([1.5, 0.6, 1.0])
    tree = rrt.grow_tree(jax.random.PRNGKey(0), scene, start, CFG, 64, 500)
    count = int(tree.count)
    assert bool(tree.overflow) and 64 - CFG.rrt_extend_steps < count <= 64
    nodes, parents = np.asarray(tree.nodes)[:count], np.asarray(tree.parents)[:count]
    assert parents[0] == -1 and np.all((parents[1:] >= 0) & (parents[1:] < np.arange(1, count)))
    steps = np.linalg.norm(nodes[1:] - nodes[parents[1:]], axis=1)
    assert np.all(steps <= CFG.rrt_step + 1e-5)
    values = jax.jit(jax.vmap(lambda p: sdf_at(scene, p)))(jnp.asarray(nodes))
    assert float(jnp.min(values)) > CFG.agent_radius
