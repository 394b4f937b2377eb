"""Motion kernels: per-step limits, facing, greedy least-rotation Observe."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from narutojax.config import PlanningConfig
from narutojax.geometry import look_at
from narutojax.planning.motion import limit_translation, move_step, observe_queue, observe_step

CFG = PlanningConfig()
LIMIT_T = CFG.max_translation + 1e-6
LIMIT_R = math.radians(CFG.max_rotation_deg) + 1e-6


def rotation_angle64(r0, r1):
    """Angle (radians) of r0^T r1 in float64, accurate for small angles."""
    r = np.asarray(r0, np.float64).T @ np.asarray(r1, np.float64)
    s = 0.5 * np.linalg.norm([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    return math.atan2(s, 0.5 * (np.trace(r) - 1.0))


def _random_pose(rng):
    eye = rng.uniform(-1, 1, 3)
    return look_at(jnp.asarray(eye, jnp.float32), jnp.asarray(eye + rng.normal(size=3), jnp.float32))


def test_limit_translation():
    p = jnp.array([1.0, 2.0, 3.0])
    np.testing.assert_allclose(limit_translation(p, p + jnp.array([0.3, 0.4, 0.0]), 0.1), [1.06, 2.08, 3.0], atol=1e-6)
    np.testing.assert_allclose(limit_translation(p, p + jnp.array([0.03, 0.0, 0.04]), 0.1), [1.03, 2.0, 3.04], atol=1e-6)


def test_move_steps_respect_limits_and_turn_toward_lookat():
    rng = np.random.default_rng(0)
    step = jax.jit(lambda pose, w, q: move_step(pose, w, q, CFG))
    facing = jax.jit(lambda p, q: look_at(p, q)[:3, :3])
    for _ in range(15):
        pose = np.asarray(_random_pose(rng))
        lookat = rng.uniform(-3, 3, 3).astype(np.float32)
        for _ in range(20):
            waypoint = (pose[:3, 3] + rng.normal(size=3) * 0.08).astype(np.float32)
            new = np.asarray(step(pose, waypoint, lookat))
            dist = float(np.linalg.norm(new[:3, 3].astype(np.float64) - pose[:3, 3]))
            assert dist <= LIMIT_T
            if np.linalg.norm(waypoint - pose[:3, 3]) <= CFG.max_translation:
                np.testing.assert_allclose(new[:3, 3], waypoint, atol=1e-6)
            before = rotation_angle64(pose[:3, :3], facing(new[:3, 3], lookat))
            turned = rotation_angle64(pose[:3, :3], new[:3, :3])
            assert turned <= LIMIT_R
            # SLERP toward the facing rotation: the full remaining angle, or exactly the limit
            np.testing.assert_allclose(turned, min(before, math.radians(CFG.max_rotation_deg)), atol=2e-4)
            pose = new
        np.testing.assert_allclose(rotation_angle64(pose[:3, :3], facing(pose[:3, 3], lookat)), 0.0, atol=2e-3)


_facing_all = jax.jit(lambda p, qs: jax.vmap(lambda q: look_at(p, q)[:3, :3])(qs))


def _greedy_reference(rot, position, points, valid):
    """Greedy least-rotation visiting order from the start rotation (numpy loops)."""
    facing = np.asarray(_facing_all(jnp.asarray(position), jnp.asarray(points)), np.float64)
    order, current, left = [], np.asarray(rot, np.float64), [i for i in range(len(points)) if valid[i]]
    while left:
        angles = [rotation_angle64(current, facing[i]) for i in left]
        nxt = left[int(np.argmin(angles))]
        order.append(nxt)
        current = facing[nxt]
        left.remove(nxt)
    return order


def test_observe_visits_every_lookat_point_in_greedy_order():
    rng = np.random.default_rng(1)
    step = jax.jit(lambda pose, q: observe_step(pose, q, CFG))
    for trial in range(6):
        pose = np.asarray(_random_pose(rng))
        position = pose[:3, 3]
        points = (position + rng.normal(size=(10, 3))).astype(np.float32)
        valid = np.arange(10) < 10 - trial  # trailing invalid slots are never visited
        queue = observe_queue(points, jnp.asarray(valid))
        want = _greedy_reference(pose[:3, :3], position, points, valid)
        order, done = [], False
        for _ in range(400):
            before = queue.visited
            new_pose, queue, done = step(pose, queue)
            new_pose = np.asarray(new_pose)
            assert rotation_angle64(pose[:3, :3], new_pose[:3, :3]) <= LIMIT_R
            np.testing.assert_allclose(new_pose[:3, 3], position, atol=0)
            newly = np.flatnonzero(np.asarray(queue.visited) & ~np.asarray(before))
            assert len(newly) <= 1
            if len(newly):
                i = int(newly[0])
                order.append(i)
                forward = new_pose[:3, 2].astype(np.float64)
                direction = (points[i] - position).astype(np.float64)
                assert np.dot(forward, direction / np.linalg.norm(direction)) > 1 - 1e-5  # it looks at the point
            pose = new_pose
            if bool(done):
                break
        assert bool(done)
        np.testing.assert_array_equal(np.asarray(queue.visited), valid)
        assert order == want


def test_in_view_against_hand_computed_angles():
    from narutojax.planning.motion import in_view

    cfg = dataclasses.replace(CFG, view_hfov_deg=90.0, view_vfov_deg=60.0, lookat_view_share=0.5, view_range=5.0)
    pose = look_at(jnp.array([0.0, 0.0, 1.0]), jnp.array([1.0, 0.0, 1.0]))  # looks along +x, level
    # inner half-angles: atan(0.5 * tan 45) = 26.57 deg across, atan(0.5 * tan 30) = 16.10 deg up/down
    deg = np.radians
    points = np.array([
        [np.cos(deg(25)), np.sin(deg(25)), 1.0],  # 25 deg left: inside
        [np.cos(deg(28)), -np.sin(deg(28)), 1.0],  # 28 deg right: outside
        [np.cos(deg(15)), 0.0, 1.0 + np.sin(deg(15))],  # 15 deg up: inside
        [np.cos(deg(17)), 0.0, 1.0 - np.sin(deg(17))],  # 17 deg down: outside
        [-1.0, 0.0, 1.0],  # behind
        [6.0, 0.0, 1.0],  # ahead, beyond view_range
    ], np.float32)
    assert np.asarray(in_view(pose, jnp.asarray(points), cfg)).tolist() == [True, False, True, False, False, False]


@pytest.mark.slow
def test_observe_in_view_turns_only_until_each_point_is_in_view():
    cfg = dataclasses.replace(CFG, max_rotation_deg=10.0, view_hfov_deg=90.0, view_vfov_deg=60.0, lookat_view_share=0.7)
    pose0 = look_at(jnp.array([0.0, 0.0, 1.0]), jnp.array([1.0, 0.0, 1.0]))
    yaws = np.radians([60.0, 120.0, -90.0])
    points = np.stack([np.cos(yaws), np.sin(yaws), np.ones(3)], axis=-1).astype(np.float32)
    counts = {}
    step = jax.jit(observe_step, static_argnames=("cfg", "in_view_counts"))
    for in_view_counts in (False, True):
        pose, queue, n = pose0, observe_queue(points, np.ones(3, bool)), 0
        done = False
        while not done and n < 200:
            pose, queue, done = step(pose, queue, cfg, in_view_counts=in_view_counts)
            n += 1
        assert bool(done) and bool(np.all(np.asarray(queue.visited)))
        counts[in_view_counts] = n
    # facing each point in turn: 60, 60 and 150 deg; steps of 10 deg less the safety factor land a hair
    # short, so each arrival takes one step more: 7 + 7 + 16 = 30. In view (half-width atan(0.7) = 35 deg):
    # turn to 30 deg (3 steps), on to 90 (6), back to -60 (15): 24
    assert counts == {False: 30, True: 24}, counts


def test_tour_order_against_brute_force_and_greedy():
    import itertools

    from narutojax.planning.motion import tour_order

    def cost_of(order, start, pair):
        return start[order[0]] + sum(pair[a, b] for a, b in zip(order[:-1], order[1:]))

    rng = np.random.default_rng(0)
    tour = jax.jit(tour_order)
    optimal = trials = 0
    for _ in range(30):
        dirs = rng.normal(size=(7, 3))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        angles = np.arccos(np.clip(dirs @ dirs.T, -1, 1)).astype(np.float32)
        start, pair, pending = angles[0, 1:], angles[1:, 1:], rng.random(6) < 0.8
        order, n = tour(jnp.asarray(start), jnp.asarray(pair), jnp.asarray(pending))
        order, n, index = np.asarray(order), int(n), np.flatnonzero(pending)
        assert sorted(order[:n].tolist()) == index.tolist() and np.all(order[n:] == -1)
        if n == 0:
            continue
        greedy, left, last = [], set(index.tolist()), None
        while left:
            nxt = min(left, key=lambda k: start[k] if last is None else pair[last, k])
            greedy.append(nxt)
            left.remove(nxt)
            last = nxt
        best = min(cost_of(p, start, pair) for p in itertools.permutations(index))
        mine = cost_of(order[:n], start, pair)
        assert best - 1e-5 <= mine <= cost_of(greedy, start, pair) + 1e-5
        optimal += abs(mine - best) < 1e-5
        trials += 1
    assert optimal >= 0.8 * trials, (optimal, trials)  # 2-opt is a heuristic: 28 of these 30 are optimal
