"""Goal search against a nested-loop Python reference on a small volume."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

from narutojax.config import PlanningConfig
from narutojax.ground_truth.distance import gt_sdf_grid
from narutojax.planning.box_scenes import box_room
from narutojax.planning.goal_search import goal_search, goal_space, select_targets, spread_capacity
from narutojax.planning.volumes import volumes_from_arrays


def test_goal_space_office0():
    cfg = PlanningConfig()
    goals = goal_space([[-2.2, 2.6], [-3.4, 2.1], [-1.4, 2.0]], cfg)
    assert goals.shape == (25 * 28 * 3, 3)
    np.testing.assert_allclose(np.unique(goals[:, 2]), [-0.4, 0.6, 1.6], atol=1e-6)
    np.testing.assert_allclose(goals[:, 0].min(), -2.2, atol=1e-6)
    np.testing.assert_allclose(goals[:, 1].max(), 2.0, atol=1e-6)


BASE = dataclasses.replace(PlanningConfig(), goal_xy_step=0.4, top_k=30, goal_batch=16)


@pytest.fixture(scope="module")
def small_volume():
    furniture = [((0.4, 0.3, 0.0), (1.1, 0.9, 0.7)), ((1.9, 1.4, 0.0), (2.4, 2.1, 1.5))]
    vertices, faces, bound = box_room(size=(3.0, 2.5, 2.0), furniture=furniture)
    sdf = gt_sdf_grid(vertices + np.float32(0.013), faces, bound)
    rng = np.random.default_rng(0)
    unc = rng.uniform(0.01, 3.0, sdf.shape).astype(np.float32)
    reachable = rng.random(sdf.shape) < 0.9
    return sdf, unc, reachable, bound


def _lookup(grid, u, mode):
    if mode == "nearest":
        idx = np.clip(np.round(u).astype(int), 0, np.array(grid.shape) - 1)
        return grid[tuple(idx)]
    u = np.clip(u, 0, np.array(grid.shape) - 1)
    i0 = np.minimum(np.floor(u).astype(int), np.array(grid.shape) - 2)
    f = u - i0
    total = 0.0
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                w = (f[0] if dx else 1 - f[0]) * (f[1] if dy else 1 - f[1]) * (f[2] if dz else 1 - f[2])
                total += w * grid[i0[0] + dx, i0[1] + dy, i0[2] + dz]
    return total


def _reference(sdf, unc, reachable, bound, goals, allowed, cfg, region_size=0.0):
    origin, voxel = bound[:, 0].astype(np.float64), 0.1
    counts = (sdf >= 0) & (sdf < cfg.surface_band) & reachable
    values = np.where(counts, unc, -np.inf).reshape(-1)
    order = np.argsort(-values, kind="stable")[: cfg.top_k]
    targets = origin + np.stack(np.unravel_index(order, sdf.shape), axis=1) * voxel
    valid = values[order] > -np.inf
    target_unc = np.where(valid, values[order], 0.0)
    scores, counted_rows = [], []
    for g, ok_goal in zip(goals.astype(np.float64), allowed):
        u = (g - origin) / voxel
        interior = np.all(u >= 1 - 1e-3) and np.all(u <= np.array(sdf.shape) - 2 + 1e-3)
        free = interior and all(
            _lookup(sdf, u + o, "nearest") >= cfg.goal_free_sdf for o in np.concatenate([np.zeros((1, 3)), np.eye(3), -np.eye(3)])
        )
        row = []
        for t, v in zip(targets, valid):
            d = np.linalg.norm(t - g)
            ok = bool(ok_goal and free and v and cfg.min_goal_dist < d < cfg.max_goal_dist)
            if ok:
                ut = (t - origin) / voxel
                ok = all(
                    _lookup(sdf, u + s * (ut - u), cfg.visibility_lookup) > 0
                    for s in np.linspace(0.0, 1.0, cfg.visibility_samples)
                )
            row.append(ok)
        counted_rows.append(row)
        if not ok_goal:
            scores.append(-1.0)
        elif region_size > 0:  # diminishing returns: sqrt of each region's sum, regions = region_size cells
            regions = {}
            for t, uu, c in zip(targets, target_unc, row):
                if c:
                    key = tuple(np.round((t - origin) / voxel).astype(int) // int(round(region_size / voxel)))
                    regions[key] = regions.get(key, 0.0) + uu
            scores.append(sum(np.sqrt(v) for v in regions.values()))
        else:
            scores.append(sum(uu for uu, c in zip(target_unc, row) if c))
    scores = np.array(scores)
    best = int(np.argmax(scores))
    row = np.array(counted_rows[best])
    look = sorted(np.flatnonzero(row), key=lambda i: -target_unc[i])[: cfg.n_lookat]
    return scores, best, targets[look], target_unc[look]


@pytest.mark.parametrize(
    "overrides",
    [
        dict(pair_capacity=0.25),  # compacted visibility batches
        dict(pair_capacity=0.02),  # some batches overflow: dense fallback
        dict(visibility_lookup="trilinear", goal_z_offsets=(1.0,), top_k=15),
    ],
)
@pytest.mark.slow
def test_goal_search_matches_nested_loops(small_volume, overrides):
    sdf, unc, reachable, bound = small_volume
    cfg = dataclasses.replace(BASE, **overrides)
    goals = goal_space(bound, cfg)
    allowed = np.random.default_rng(1).random(len(goals)) < 0.95
    vol = volumes_from_arrays(sdf, unc, bound, 0.1)
    res = goal_search(vol, jnp.asarray(goals), jnp.asarray(reachable), jnp.asarray(allowed), cfg)
    scores, best, look, look_unc = _reference(sdf, unc, reachable, bound, goals, allowed, cfg)
    assert np.sum(scores > 0) > 5
    np.testing.assert_allclose(res.scores, scores, rtol=1e-5, atol=1e-5)
    assert int(res.goal_index) == best and bool(res.found)
    np.testing.assert_allclose(res.goal, goals[best], atol=1e-6)
    n = len(look)
    assert int(np.sum(res.lookat_valid)) == n and np.all(res.lookat_valid[:n])
    np.testing.assert_allclose(res.lookat[:n], look, atol=1e-5)
    np.testing.assert_allclose(res.lookat_uncertainty[:n], look_unc, rtol=1e-6)


def test_targets_are_true_top_k_of_reachable_surface(small_volume):
    sdf, unc, reachable, bound = small_volume
    cfg = dataclasses.replace(PlanningConfig(), top_k=25)
    vol = volumes_from_arrays(sdf, unc, bound, 0.1)
    targets, values, valid = select_targets(vol, jnp.asarray(reachable), cfg)
    eligible = np.sort(unc[(sdf >= 0) & (sdf < 0.05) & reachable])[::-1][:25]
    np.testing.assert_allclose(values, eligible)
    assert bool(np.all(valid))
    idx = np.round((np.asarray(targets) - bound[:, 0]) / 0.1).astype(int)
    assert np.all(reachable[tuple(idx.T)]) and np.all((sdf[tuple(idx.T)] >= 0) & (sdf[tuple(idx.T)] < 0.05))


@pytest.mark.parametrize("per_cell_k", [1, 3])
@pytest.mark.slow
def test_spread_targets_are_top_k_with_a_cap_per_cell(small_volume, per_cell_k):
    """target_cell: the k best eligible voxels when each 0.5 m cube gives at most per_cell_k (brute force)."""
    sdf, unc, reachable, bound = small_volume
    cfg = dataclasses.replace(PlanningConfig(), top_k=40, targets_per_cell=per_cell_k)
    vol = volumes_from_arrays(sdf, unc, bound, 0.1)
    targets, values, valid = select_targets(vol, jnp.asarray(reachable), cfg, target_cell=0.5)
    eligible = (sdf >= 0) & (sdf < 0.05) & reachable
    by_cell = {}
    for ijk in zip(*np.nonzero(eligible)):
        by_cell.setdefault(tuple(i // 5 for i in ijk), []).append(unc[ijk])
    kept = sorted((v for vals in by_cell.values() for v in sorted(vals, reverse=True)[:per_cell_k]), reverse=True)
    n = min(40, len(kept))
    np.testing.assert_allclose(np.asarray(values)[:n], kept[:n])
    assert int(np.sum(valid)) == n
    idx = np.round((np.asarray(targets)[:n] - bound[:, 0]) / 0.1).astype(int)
    assert np.all(eligible[tuple(idx.T)])
    cells, per = np.unique(idx // 5, axis=0, return_counts=True)
    assert per.max() <= per_cell_k and len(cells) >= n / per_cell_k


def test_spread_targets_scaled_with_the_lattice_keep_a_quota_per_cube(small_volume):
    """efficient_top_k = -1: the spread search keeps targets_per_cell for each cube's worth of the
    lattice's volume (hand count), never fewer than top_k, and they are the brute-force best;
    0 keeps top_k, > 0 that many."""
    sdf, unc, reachable, bound = small_volume
    cfg = dataclasses.replace(PlanningConfig(), top_k=10, targets_per_cell=2, efficient_top_k=-1)
    assert spread_capacity(sdf.shape, 5, dataclasses.replace(cfg, efficient_top_k=0)) == 10
    vol = volumes_from_arrays(sdf, unc, bound, 0.1)
    expected = int(round(2 * np.prod(sdf.shape) / 5**3))
    assert spread_capacity(sdf.shape, 5, cfg) == expected > 10
    assert spread_capacity(sdf.shape, 5, dataclasses.replace(cfg, top_k=10_000)) == 10_000
    assert spread_capacity(sdf.shape, 5, dataclasses.replace(cfg, efficient_top_k=7)) == 7
    targets, values, valid = select_targets(vol, jnp.asarray(reachable), cfg, target_cell=0.5)
    assert values.shape == (expected,)
    eligible = (sdf >= 0) & (sdf < 0.05) & reachable
    by_cell = {}
    for ijk in zip(*np.nonzero(eligible)):
        by_cell.setdefault(tuple(i // 5 for i in ijk), []).append(unc[ijk])
    kept = sorted((v for vals in by_cell.values() for v in sorted(vals, reverse=True)[:2]), reverse=True)
    n = min(expected, len(kept))
    np.testing.assert_allclose(np.asarray(values)[:n], kept[:n])
    assert int(np.sum(valid)) == n
    # the paper's plain top-k (target_cell 0) keeps top_k whatever the lattice
    assert select_targets(vol, jnp.asarray(reachable), cfg)[1].shape == (10,)
    with pytest.raises(ValueError, match="efficient_top_k"):
        goal_search(vol, jnp.asarray(goal_space(bound, cfg)), jnp.asarray(reachable), jnp.ones(1, bool), dataclasses.replace(cfg, efficient_top_k=-2))


def test_spread_mask_caps_only_its_voxels(small_volume):
    """spread_mask: masked voxels are capped per cube, the others ranked plainly; the k best of both (brute force)."""
    sdf, unc, reachable, bound = small_volume
    cfg = dataclasses.replace(PlanningConfig(), top_k=40, targets_per_cell=1)
    vol = volumes_from_arrays(sdf, unc, bound, 0.1)
    mask = np.random.default_rng(1).random(sdf.shape) < 0.5
    targets, values, valid = select_targets(vol, jnp.asarray(reachable), cfg, target_cell=0.5, spread_mask=jnp.asarray(mask))
    eligible = (sdf >= 0) & (sdf < 0.05) & reachable
    best_per_cell = {}
    for ijk in zip(*np.nonzero(eligible & mask)):
        cell = tuple(i // 5 for i in ijk)
        best_per_cell[cell] = max(best_per_cell.get(cell, -1.0), unc[ijk])
    kept = sorted([*best_per_cell.values(), *unc[eligible & ~mask]], reverse=True)[:40]
    np.testing.assert_allclose(np.asarray(values), kept)
    assert bool(np.all(valid))


def test_no_target_means_not_found(small_volume):
    sdf, unc, _, bound = small_volume
    cfg = dataclasses.replace(BASE, pair_capacity=0.25)
    goals = goal_space(bound, cfg)
    vol = volumes_from_arrays(sdf, unc, bound, 0.1)
    res = goal_search(vol, jnp.asarray(goals), jnp.zeros(sdf.shape, bool), jnp.ones(len(goals), bool), cfg)
    assert not bool(res.found) and not bool(np.any(res.target_valid)) and not bool(np.any(res.lookat_valid))


def test_bad_visibility_lookup_is_refused_before_any_goal_search():
    with pytest.raises(ValueError, match="planning.visibility_lookup must be one of 'nearest', 'trilinear', got 'cubic'"):
        dataclasses.replace(PlanningConfig(), visibility_lookup="cubic")


@pytest.mark.parametrize("pair_capacity", [0.25, 0.02])  # compact and dense paths
@pytest.mark.slow
def test_goal_search_with_diminishing_returns_matches_nested_loops(small_volume, pair_capacity):
    sdf, unc, reachable, bound = small_volume
    cfg = dataclasses.replace(BASE, pair_capacity=pair_capacity)
    goals = goal_space(bound, cfg)
    allowed = np.ones(len(goals), bool)
    vol = volumes_from_arrays(sdf, unc, bound, 0.1)
    res = goal_search(vol, jnp.asarray(goals), jnp.asarray(reachable), jnp.asarray(allowed), cfg, region_size=0.5)
    scores, best, _, _ = _reference(sdf, unc, reachable, bound, goals, allowed, cfg, region_size=0.5)
    np.testing.assert_allclose(res.scores, scores, rtol=1e-4, atol=1e-4)
    assert int(res.goal_index) == best
    plain = goal_search(vol, jnp.asarray(goals), jnp.asarray(reachable), jnp.asarray(allowed), cfg)
    assert not np.allclose(np.asarray(res.scores), np.asarray(plain.scores))


@pytest.mark.slow
def test_view_cover_against_a_python_greedy_cover():
    import dataclasses
    import math

    from narutojax.planning.goal_search import view_cover

    cfg = dataclasses.replace(PlanningConfig(), view_hfov_deg=90.0, view_vfov_deg=59.0, lookat_view_share=0.7, view_range=5.0, lookat_view_gain=0.25)
    rng = np.random.default_rng(3)
    goal = np.array([1.0, 1.0, 1.2], np.float32)
    targets = (goal + rng.uniform(-2.0, 2.0, size=(40, 3))).astype(np.float32)
    counted = rng.random(40) < 0.8
    value = rng.uniform(0.1, 3.0, 40).astype(np.float32)
    tan_x, tan_y = math.tan(math.radians(45.0)) * 0.7, math.tan(math.radians(29.5)) * 0.7

    def sees(centre, point):  # camera at the goal facing centre, z-up world, OpenCV axes
        forward = (centre - goal) / np.linalg.norm(centre - goal)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        d = point - goal
        x, y, z = d @ right, d @ down, d @ forward
        return z > 1e-6 and abs(x) <= tan_x * z and abs(y) <= tan_y * z and np.linalg.norm(d) <= 5.0

    def reference(n_views):
        covered, first = np.zeros(40, bool), 0.0
        for v in range(n_views):
            gains = [sum(value[t] for t in range(40) if counted[c] and counted[t] and not covered[t] and sees(targets[c], targets[t])) for c in range(40)]
            best = int(np.argmax(gains))
            if gains[best] > 0 and (v == 0 or gains[best] >= 0.25 * first):
                covered |= np.array([counted[best] and counted[t] and sees(targets[best], targets[t]) for t in range(40)])
            first = gains[best] if v == 0 else first
        return covered

    for n_views in (1, 2, 3):
        got = np.asarray(view_cover(jnp.asarray(goal), jnp.asarray(targets), jnp.asarray(counted), jnp.asarray(value), cfg, n_views))
        want = reference(n_views)
        assert got.tolist() == want.tolist(), n_views
        assert not np.any(got & ~counted)
    assert reference(1).sum() < reference(3).sum() < counted.sum()  # the case is not trivial


def test_min_travel_prefers_a_goal_away_from_the_agent(small_volume):
    sdf, unc, reachable, bound = small_volume
    vol = volumes_from_arrays(sdf, unc, bound, 0.1)
    goals = jnp.asarray(goal_space(bound, BASE))
    allowed = jnp.ones((goals.shape[0],), bool)
    plain = goal_search(vol, goals, jnp.asarray(reachable), allowed, BASE)
    agent = plain.goal  # the agent stands on the best goal
    near = goal_search(vol, goals, jnp.asarray(reachable), allowed, BASE, agent)
    away = goal_search(vol, goals, jnp.asarray(reachable), allowed, BASE, agent, min_travel=0.5)
    assert np.allclose(np.asarray(near.goal), np.asarray(agent))
    scores = np.asarray(away.scores)
    far = np.linalg.norm(np.asarray(goals) - np.asarray(agent), axis=1) >= 0.5
    assert np.linalg.norm(np.asarray(away.goal - agent)) >= 0.5 and int(away.goal_index) == int(np.argmax(np.where(far, scores, -1.0)))
    # only the agent's own goal allowed: nothing scores away from it, so it is kept
    only = jnp.zeros_like(allowed).at[plain.goal_index].set(True)
    kept = goal_search(vol, goals, jnp.asarray(reachable), only, BASE, agent, min_travel=0.5)
    assert int(kept.goal_index) == int(plain.goal_index) and bool(kept.found)


def test_travel_distances_divide_the_scores_and_unreachable_goals_score_zero(small_volume):
    sdf, unc, reachable, bound = small_volume
    vol = volumes_from_arrays(sdf, unc, bound, 0.1)
    goals = jnp.asarray(goal_space(bound, BASE))
    allowed = jnp.ones((goals.shape[0],), bool)
    agent = jnp.asarray(np.asarray(goals)[0])
    plain = goal_search(vol, goals, jnp.asarray(reachable), allowed, BASE, agent)
    rng = np.random.default_rng(5)
    travel = rng.uniform(0.5, 8.0, goals.shape[0]).astype(np.float32)
    travel[int(plain.goal_index)] = np.inf  # the plain best goal: not reachable
    res = goal_search(vol, goals, jnp.asarray(reachable), allowed, BASE, agent, travel_scale=3.0, travel=jnp.asarray(travel))
    want = np.where(np.isfinite(travel), np.asarray(plain.scores) / (1.0 + np.where(np.isfinite(travel), travel, 0.0) / 3.0), 0.0)
    np.testing.assert_allclose(np.asarray(res.scores), want, rtol=1e-5, atol=1e-6)
    assert int(res.goal_index) == int(np.argmax(want)) != int(plain.goal_index)
    # travel without a scale only drops the unreachable goals
    res = goal_search(vol, goals, jnp.asarray(reachable), allowed, BASE, agent, travel=jnp.asarray(travel))
    np.testing.assert_allclose(np.asarray(res.scores), np.where(np.isfinite(travel), np.asarray(plain.scores), 0.0), rtol=1e-6)


def test_the_efficient_planner_takes_its_own_goal_layers():
    bound = [[0.0, 2.0], [0.0, 2.0], [-0.1, 3.0]]
    paper = PlanningConfig(goal_z_offsets=(1.0, 2.0, 3.0), efficient_goal_z_offsets=(1.0, 1.5, 2.0))
    efficient = dataclasses.replace(paper, variant="efficient")
    assert sorted(set(np.round(goal_space(bound, paper)[:, 2], 3))) == [0.9, 1.9, 2.9]
    assert sorted(set(np.round(goal_space(bound, efficient)[:, 2], 3))) == [0.9, 1.4, 1.9]
    same = dataclasses.replace(efficient, efficient_goal_z_offsets=())  # (): the shared layers
    assert sorted(set(np.round(goal_space(bound, same)[:, 2], 3))) == [0.9, 1.9, 2.9]


@pytest.mark.slow
def test_the_efficient_goal_range_replaces_max_goal_dist_for_the_efficient_planner_only(small_volume):
    from narutojax.planning.goal_search import search_config

    sdf, unc, reachable, bound = small_volume
    paper = dataclasses.replace(BASE, efficient_max_goal_dist=3.0)
    assert search_config(paper) is paper
    efficient = search_config(dataclasses.replace(paper, variant="efficient"))
    assert efficient.max_goal_dist == 3.0
    vol = volumes_from_arrays(sdf, unc, bound, 0.1)
    goals = goal_space(bound, efficient)
    allowed = np.ones(len(goals), bool)
    res = goal_search(vol, jnp.asarray(goals), jnp.asarray(reachable), jnp.asarray(allowed), efficient)
    scores, best, _, _ = _reference(sdf, unc, reachable, bound, goals, allowed, efficient)
    np.testing.assert_allclose(res.scores, scores, rtol=1e-4, atol=1e-4)
    near = goal_search(vol, jnp.asarray(goals), jnp.asarray(reachable), jnp.asarray(allowed), paper)
    assert np.all(np.asarray(res.scores) >= np.asarray(near.scores) - 1e-4) and np.sum(np.asarray(res.scores)) > np.sum(np.asarray(near.scores)) + 1.0
