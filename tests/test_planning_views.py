"""The efficient planner's turning cost (planning.views) against plain Python."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from narutojax.config import PlanningConfig
from narutojax.ground_truth.distance import gt_sdf_grid
from narutojax.planning.box_scenes import box_room
from narutojax.planning.goal_search import goal_is_free, goal_search, goal_space, pair_counts, select_targets
from narutojax.planning.views import turn_factors, view_turn
from narutojax.planning.volumes import volumes_from_arrays

CFG = dataclasses.replace(PlanningConfig(), view_hfov_deg=90.0, view_vfov_deg=59.0, lookat_view_share=0.7, view_range=5.0, lookat_view_gain=0.25)


def _facing(eye, target):  # camera looking from eye at target, z-up world, OpenCV axes (columns right, down, forward)
    forward = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    return np.stack([right, np.cross(forward, right), forward], axis=1)


def _angle(r0, r1):
    return math.acos(np.clip((np.trace(r0.T @ r1) - 1.0) / 2.0, -1.0, 1.0))


def _sees(goal, centre, point):
    r = _facing(goal, centre)
    x, y, z = (point - goal) @ r
    tan_x, tan_y = math.tan(math.radians(45.0)) * 0.7, math.tan(math.radians(29.5)) * 0.7
    return z > 1e-6 and abs(x) <= tan_x * z and abs(y) <= tan_y * z and np.linalg.norm(point - goal) <= 5.0


def _reference_factor(rotation, goal, counted, targets, value, travel, n_views, travel_scale):
    covered, first, turn, last = np.zeros(len(targets), bool), 0.0, 0.0, rotation
    for v in range(n_views):
        gains = [sum(value[t] for t in range(len(targets)) if counted[c] and counted[t] and not covered[t] and _sees(goal, targets[c], targets[t])) for c in range(len(targets))]
        best = int(np.argmax(gains))
        if gains[best] > 0 and (v == 0 or gains[best] >= 0.25 * first):
            covered |= np.array([counted[best] and counted[t] and _sees(goal, targets[best], targets[t]) for t in range(len(targets))])
            face = _facing(goal, targets[best])
            turn += _angle(last, face)
            last = face
        first = gains[best] if v == 0 else first
    share = value[covered].sum() / value[counted].sum()
    steps = max(travel / 0.1, turn / math.radians(10.0))
    scale = travel_scale / 0.1
    return share * (1 + travel / 0.1 / scale) / (1 + steps / scale)


@pytest.mark.slow
def test_turn_factors_against_a_python_cover_and_turn():
    rng = np.random.default_rng(7)
    goals = np.array([[1.0, 1.0, 1.2], [2.0, 0.5, 1.0], [0.5, 2.0, 1.5]], np.float32)
    targets = rng.uniform(-1.0, 3.5, size=(36, 3)).astype(np.float32)
    counted = rng.random((3, 36)) < 0.7
    value = rng.uniform(0.1, 3.0, 36).astype(np.float32)
    travel = np.array([0.4, 2.5, 6.0], np.float32)
    rotation = _facing(np.zeros(3), np.array([1.0, 0.2, -0.1])).astype(np.float32)
    factors = jax.jit(turn_factors, static_argnums=(6, 7, 8))
    for n_views in (1, 2):
        got = np.asarray(factors(jnp.asarray(rotation), jnp.asarray(goals), jnp.asarray(counted), jnp.asarray(targets), jnp.asarray(value), jnp.asarray(travel), CFG, n_views, 3.0))
        want = [_reference_factor(rotation, goals[g], counted[g], targets, value, float(travel[g]), n_views, 3.0) for g in range(3)]
        np.testing.assert_allclose(got, want, rtol=2e-3, atol=1e-4)
        assert np.all((got > 0) & (got <= 1 + 1e-6))
    assert not np.allclose(got, 1.0)  # the case is not trivial


@pytest.mark.integration
def test_a_turn_that_fits_in_the_travel_costs_nothing_and_a_turn_behind_does():
    goal = np.array([1.0, 0.0, 1.0], np.float32)
    ahead = np.array([[3.0, 0.0, 1.0], [0.0, 0.0, 0.0]], np.float32)
    rotation = jnp.asarray(_facing(np.zeros(3), np.array([1.0, 0.0, 0.0])), jnp.float32)
    taken = jnp.array([True, False])
    assert float(view_turn(rotation, jnp.asarray(goal), jnp.asarray(ahead), taken)) < 1e-3
    behind = np.array([[-2.0, 0.0, 1.0], [0.0, 0.0, 0.0]], np.float32)
    np.testing.assert_allclose(float(view_turn(rotation, jnp.asarray(goal), jnp.asarray(behind), taken)), math.pi, atol=2e-3)
    targets = jnp.asarray(np.stack([ahead[0], behind[0]]))
    counted_ahead, counted_behind = jnp.array([[True, False]]), jnp.array([[False, True]])
    value = jnp.ones((2,))
    travel = jnp.array([1.0])  # 10 steps: 100 deg of turning fit in them
    f_ahead = float(turn_factors(rotation, jnp.asarray(goal[None]), counted_ahead, targets, value, travel, CFG, 1, 3.0)[0])
    f_behind = float(turn_factors(rotation, jnp.asarray(goal[None]), counted_behind, targets, value, travel, CFG, 1, 3.0)[0])
    assert abs(f_ahead - 1.0) < 1e-5
    np.testing.assert_allclose(f_behind, (1 + 10 / 30) / (1 + 18 / 30), rtol=2e-3)  # 180 deg: 18 steps


@pytest.mark.integration
def test_the_search_takes_the_best_reweighted_goal_among_its_candidates():
    furniture = [((0.4, 0.3, 0.0), (1.1, 0.9, 0.7)), ((1.9, 1.4, 0.0), (2.4, 2.1, 1.5))]
    vertices, faces, bound = box_room(size=(3.0, 2.5, 2.0), furniture=furniture)
    sdf = gt_sdf_grid(vertices + np.float32(0.013), faces, bound)
    unc = np.random.default_rng(0).uniform(0.01, 3.0, sdf.shape).astype(np.float32)
    cfg = dataclasses.replace(CFG, goal_xy_step=0.4, top_k=30, goal_batch=16)
    vol = volumes_from_arrays(sdf, unc, bound, 0.1)
    goals = jnp.asarray(goal_space(bound, cfg))
    reachable, allowed = jnp.ones(sdf.shape, bool), jnp.ones((goals.shape[0],), bool)
    agent = jnp.asarray(np.asarray(goals)[3])
    heading = jnp.asarray(_facing(np.asarray(agent, np.float64), np.asarray(agent, np.float64) + [0.0, 1.0, 0.0]), jnp.float32)
    kw = dict(travel_scale=3.0, region_size=1.0, lookat_views=2)
    plain = goal_search(vol, goals, reachable, allowed, cfg, agent, **kw)
    turned = goal_search(vol, goals, reachable, allowed, cfg, agent, heading=heading, turn_goals=8, **kw)
    np.testing.assert_allclose(np.asarray(turned.scores), np.asarray(plain.scores))
    scores = np.asarray(plain.scores)
    top = np.argsort(-scores, kind="stable")[:8]
    assert int(turned.goal_index) in top.tolist()
    # the chosen goal's re-weighted score is the best of the 8, recomputed here from turn_factors
    targets, tunc, tvalid = select_targets(vol, reachable, cfg, agent)
    free = np.asarray(jax.vmap(lambda g: goal_is_free(vol, g, cfg))(goals))
    counted = jnp.stack([jax.vmap(lambda t, v, i=i: pair_counts(vol, goals[i], jnp.bool_(free[i]), t, v, cfg))(targets, tvalid) for i in top])
    travel = jnp.linalg.norm(goals[top] - agent[None], axis=1)
    factors = np.asarray(turn_factors(heading, goals[top], counted, targets, tunc, travel, cfg, 2, 3.0))
    assert int(turned.goal_index) == int(top[np.argmax(scores[top] * factors)])
