"""The fair ground truth: GT seen from the free space reachable from the start (eval.fair_gt)."""

import numpy as np
import pytest
import trimesh

from narutojax import scenes
from narutojax.config import CameraConfig
from narutojax.eval import fair_gt
from narutojax.eval.evaluate import evaluate, fair_gt_points
from narutojax.eval.metrics import sample_surface
from narutojax.sim import Sensor
from tests.raytri import reference_depth


def room_with_sealed_closet(path):
    """A 4 x 3 x 2.5 m room (inward faces) holding a sealed 1 x 1 x 2.5 m closet: its walls seen from
    the room, its inside (an inward box, floor to ceiling) seen by nobody outside it."""
    room = trimesh.creation.box((4.0, 3.0, 2.5)).subdivide().subdivide()
    room.invert()
    outside = trimesh.creation.box((1.0, 1.0, 2.5))
    outside.apply_translation((1.5, 1.0, 0.0))
    inside = trimesh.creation.box((0.8, 0.8, 2.3))
    inside.invert()
    inside.apply_translation((1.5, 1.0, 0.0))
    mesh = trimesh.util.concatenate([room, outside, inside])
    mesh.export(path)
    return path, inside


@pytest.fixture(scope="module")
def closet(tmp_path_factory):
    path, inside = room_with_sealed_closet(tmp_path_factory.mktemp("closet") / "closet.ply")
    return scenes.load(str(path)), inside


@pytest.mark.slow
def test_the_sealed_closet_is_never_counted(closet):
    scene, inside = closet
    lattice = fair_gt.free_lattice(scene, (-1.0, 0.0, 0.0))
    assert lattice.free.sum() > lattice.reachable.sum() > 0  # the closet's inside is free but not reachable
    in_closet = np.all(np.abs(lattice.points - np.array([1.5, 1.0, 0.0])) < np.array([0.4, 0.4, 1.15]), axis=-1)
    assert np.any(lattice.free & in_closet) and not np.any(lattice.reachable & in_closet)
    points, share, n_views = fair_gt_points(scene, (-1.0, 0.0, 0.0), 5.0, 20_000, 0, 64)
    inner = np.all(np.abs(points - np.array([1.5, 1.0, 0.0])) < np.array([0.4 + 1e-3, 0.4 + 1e-3, 1.15 + 1e-3]), axis=-1)
    assert not np.any(inner)
    # the room's walls away from the closet are all counted
    all_points = sample_surface(scene, 20_000, 0)
    west = all_points[all_points[:, 0] < -0.5]
    kept = {tuple(p) for p in np.round(points, 9)}
    assert np.mean([tuple(p) in kept for p in np.round(west, 9)]) > 0.99
    area_inside = inside.area / trimesh.Trimesh(scene.vertices, scene.faces, process=False).area
    assert share < 100.0 * (1.0 - area_inside) + 0.5 and n_views == 64


def test_observed_by_matches_a_brute_force_ray_test(closet):
    scene, _ = closet
    points = sample_surface(scene, 300, seed=1)
    views = np.array([[-1.0, 0.0, 0.0], [0.5, -1.0, 0.5], [1.5, -0.2, -0.5]])
    sensor = Sensor(scene, CameraConfig(max_depth=20.0))
    got = fair_gt.observed_by(sensor, points, views, far=3.0)
    sensor.close()
    want = np.zeros(len(points), bool)
    for view in views:
        delta = points - view
        dist = np.linalg.norm(delta, axis=1)
        t, _ = reference_depth(np.broadcast_to(view, delta.shape), delta / dist[:, None], scene.triangles())
        want |= (dist <= 3.0) & ((t <= 0) | (t >= dist - 0.03))
    assert np.array_equal(got, want)
    assert 0 < want.sum() < len(points)


@pytest.mark.slow
def test_share_converges_at_the_default_viewpoint_count():
    scene = scenes.load("procedural:room:0")
    start = np.mean(np.asarray(scene.bound), axis=1)  # the room's centre is free
    lattice = fair_gt.free_lattice(scene, start)
    n = fair_gt.DEFAULT_VIEWPOINTS
    views = fair_gt.pick_viewpoints(lattice, 4 * n, seed=0)
    sensor = Sensor(scene, CameraConfig(max_depth=20.0))
    curve = dict(fair_gt.observed_share_curve(sensor, sample_surface(scene, 20_000, seed=0), views, 5.0, [n // 4, n, 4 * n]))
    sensor.close()
    assert abs(curve[n] - curve[4 * n]) <= 1.0, curve
    assert curve[n // 4] <= curve[n] <= curve[4 * n] and curve[4 * n] > 97.0


@pytest.mark.slow
def test_evaluate_with_the_fair_gt_says_so(closet):
    scene, _ = closet
    gt = trimesh.Trimesh(scene.vertices, scene.faces, process=False)
    metrics = evaluate(gt, scene, None, CameraConfig(), cull=False, gt_cull=True, n_points=20_000, start=(-1.0, 0.0, 0.0), n_viewpoints=64)
    assert metrics["gt"].startswith("fair GT") and 70 < metrics["fair_gt_share"] < 100
    assert metrics["completion_ratio"] == pytest.approx(100.0)  # the GT itself completes the fair GT
    # the same seed's samples of the same mesh coincide; a second sampling of it leaves some 5 cm discs
    # empty at 20,000 points: about a Poisson count's zero share
    poisson = 100.0 * (1.0 - np.exp(-20_000 * np.pi * 0.05**2 / gt.area))
    assert metrics["sampling_ceiling_ratio"] == pytest.approx(poisson, abs=5.0) and metrics["sampling_ceiling_ratio"] < 99.0
    with pytest.raises(ValueError, match="needs the run's start"):
        evaluate(gt, scene, None, CameraConfig(), cull=False, gt_cull=True, n_points=1000)
