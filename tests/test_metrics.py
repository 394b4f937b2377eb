"""Accuracy / Completion / Completion ratio / MAD against hand-computed values and brute force."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh

from narutojax.eval.metrics import (
    evaluate_meshes,
    mad,
    point_metrics,
    point_to_mesh_metrics,
    sample_surface,
    sampling_floor_cm,
    sampling_reference,
)
from narutojax.ground_truth.distance import point_triangle_distance


def plane(size=2.0, n=4, z=0.0):
    """A square in the plane z = const, split into 2 n^2 triangles."""
    xs = np.linspace(-size / 2, size / 2, n + 1)
    gx, gy = np.meshgrid(xs, xs, indexing="ij")
    vertices = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, z)], axis=1)
    faces = []
    for i in range(n):
        for j in range(n):
            a, b, c, d = i * (n + 1) + j, (i + 1) * (n + 1) + j, (i + 1) * (n + 1) + j + 1, i * (n + 1) + j + 1
            faces += [[a, b, c], [a, c, d]]
    return trimesh.Trimesh(vertices, np.array(faces), process=False)


def sphere(radius=1.0):
    return trimesh.creation.icosphere(subdivisions=4, radius=radius)


def shifted(mesh, offset):
    return trimesh.Trimesh(mesh.vertices + np.asarray(offset)[None, :], mesh.faces, process=False)


def test_point_metrics_hand_computed():
    recon = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    gt = np.array([[0.0, 0.0, 0.02], [1.0, 0.0, 0.1], [5.0, 0.0, 0.0]])
    out = point_metrics(recon, gt, threshold=0.05)
    assert out["accuracy_cm"] == pytest.approx((2.0 + 10.0) / 2)
    assert out["completion_cm"] == pytest.approx((2.0 + 10.0 + 400.0) / 3)
    assert out["completion_ratio"] == pytest.approx(100.0 / 3)
    swapped = out["reference_swapped"]
    assert swapped["acc_cm"] == pytest.approx(out["completion_cm"])
    assert swapped["comp_cm"] == pytest.approx(out["accuracy_cm"])
    assert swapped["comp_ratio"] == pytest.approx(50.0)


def test_point_metrics_match_brute_force():
    rng = np.random.default_rng(3)
    recon = rng.uniform(0, 0.3, (40, 3))
    gt = rng.uniform(0, 0.3, (55, 3))
    pair = np.linalg.norm(recon[:, None, :] - gt[None, :, :], axis=-1)
    out = point_metrics(recon, gt, threshold=0.05)
    assert out["accuracy_cm"] == pytest.approx(pair.min(axis=1).mean() * 100)
    assert out["completion_cm"] == pytest.approx(pair.min(axis=0).mean() * 100)
    assert out["completion_ratio"] == pytest.approx(np.mean(pair.min(axis=0) < 0.05) * 100)
    assert out["reference_swapped"]["comp_ratio"] == pytest.approx(np.mean(pair.min(axis=1) < 0.05) * 100)


def test_sampling_is_seeded_uniform_by_area_and_on_the_mesh():
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 2, 0], [3, 0, 1], [4, 0, 1], [3, 3, 1], [9, 9, 9]], float)
    faces = np.array([[0, 1, 2], [3, 4, 5], [6, 6, 6]])  # areas 1, 1.5 and a degenerate face
    mesh = (vertices, faces)
    a = sample_surface(mesh, 20_000, seed=5)
    np.testing.assert_array_equal(a, sample_surface(mesh, 20_000, seed=5))
    assert not np.allclose(a[:100], sample_surface(mesh, 20_000, seed=6)[:100])
    first = np.abs(a[:, 2]) < 1e-12
    second = np.abs(a[:, 2] - 1.0) < 1e-12
    assert np.all(first | second)  # never on the degenerate face
    assert first.mean() == pytest.approx(1.0 / 2.5, abs=0.015)
    # inside the triangles, uniformly (the mean is the centroid)
    p = a[first]
    assert np.all(p[:, 0] >= 0) and np.all(p[:, 1] >= 0) and np.all(p[:, 0] + p[:, 1] / 2 <= 1 + 1e-12)
    np.testing.assert_allclose(p[:, :2].mean(axis=0), [1 / 3, 2 / 3], atol=0.01)
    np.testing.assert_allclose(a[second].mean(axis=0), [10 / 3, 1.0, 1.0], atol=0.02)


def test_identical_meshes_give_zero_and_full_completion():
    gt = sphere()
    out = evaluate_meshes(gt, gt, n_points=200_000, seed=0)
    assert out["accuracy_cm"] == 0.0 and out["completion_cm"] == 0.0
    assert out["completion_ratio"] == 100.0
    assert out["n_points"] == 200_000 and not out["recon_empty"]


@pytest.mark.slow
def test_three_centimetre_offset():
    gt = plane()
    out = evaluate_meshes(shifted(gt, [0, 0, 0.03]), gt, n_points=50_000, seed=1)
    assert out["accuracy_cm"] == pytest.approx(3.0, abs=0.2)
    assert out["completion_cm"] == pytest.approx(3.0, abs=0.2)
    assert out["completion_ratio"] == 100.0
    # a sphere 3 cm larger, with a different seed than any identical sampling could hide behind
    big = trimesh.creation.icosphere(subdivisions=5, radius=1.03)
    out = evaluate_meshes(big, sphere(), n_points=100_000, seed=2)
    assert out["accuracy_cm"] == pytest.approx(3.0, abs=0.2)
    assert out["completion_cm"] == pytest.approx(3.0, abs=0.2)
    assert out["completion_ratio"] == 100.0


def test_ten_centimetre_offset_gives_no_completion():
    gt = plane()
    out = evaluate_meshes(shifted(gt, [0, 0, 0.10]), gt, n_points=50_000, seed=0)
    assert out["completion_ratio"] < 1.0
    assert out["accuracy_cm"] == pytest.approx(10.0, abs=0.2)


@pytest.mark.slow
def test_half_reconstruction():
    gt = sphere()
    keep = gt.triangles_center[:, 0] > 0
    half = trimesh.Trimesh(gt.vertices, gt.faces[keep], process=False)
    out = evaluate_meshes(half, gt, n_points=100_000, seed=0)
    assert out["completion_ratio"] == pytest.approx(50.0, abs=3.0)
    assert out["accuracy_cm"] < 1.0
    assert out["completion_cm"] > 20.0
    # the reference's swapped figures: its "Comp ratio" is the reconstruction's precision
    assert out["reference_swapped"]["comp_ratio"] > 99.0
    assert out["reference_swapped"]["acc_cm"] == out["completion_cm"]


def test_empty_reconstruction_is_a_result_not_a_crash():
    empty = trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), int), process=False)
    out = evaluate_meshes(empty, sphere(), n_points=1000)
    assert out["recon_empty"]
    assert out["accuracy_cm"] == float("inf") and out["completion_cm"] == float("inf")
    assert out["completion_ratio"] == 0.0 and out["reference_swapped"]["comp_ratio"] == 0.0
    with pytest.raises(ValueError, match="ground-truth"):
        evaluate_meshes(sphere(), empty, n_points=1000)


def brute_point_to_mesh(points, mesh):
    """Distance of each point to its closest triangle, every triangle tried (the slow reference)."""
    tris = np.asarray(mesh.triangles)
    return np.array([point_triangle_distance(np.repeat(p[None], len(tris), 0), tris[:, 0], tris[:, 1], tris[:, 2]).min() for p in points])


def test_point_to_mesh_hand_computed_offset_has_no_sampling_floor():
    gt = plane(n=1)  # two triangles
    recon = shifted(plane(n=3), [0, 0, 0.01])  # the same square 1 cm higher, triangulated otherwise
    rp, gp = sample_surface(recon, 500, 0), sample_surface(gt, 500, 1)
    out = point_to_mesh_metrics(recon, gt, rp, gp)
    assert out["accuracy_cm"] == pytest.approx(1.0, abs=1e-4)
    assert out["completion_cm"] == pytest.approx(1.0, abs=1e-4)
    assert out["completion_ratio"] == 100.0
    # point-to-point at 500 points per 4 m^2: the nearest sample lies centimetres away
    assert point_metrics(rp, gp)["accuracy_cm"] > 3.0
    # a perfect reconstruction scores 0 exactly where point-to-point keeps its floor
    perfect = point_to_mesh_metrics(plane(n=3), gt, sample_surface(plane(n=3), 500, 2), gp)
    assert perfect["accuracy_cm"] < 1e-4 and perfect["completion_cm"] < 1e-4
    floor = sampling_floor_cm(gt, 500, 0)
    assert floor == pytest.approx(point_metrics(sample_surface(gt, 500, 1), sample_surface(gt, 500, 0))["accuracy_cm"])
    assert 0.5 * 100 * np.sqrt(4.0 / 500) * 0.7 < floor < 0.5 * 100 * np.sqrt(4.0 / 500) * 1.5  # about 0.5 sqrt(area / n)


def test_a_perfect_reconstructions_completion_ratio_is_below_100_when_points_are_sparse():
    gt = plane(n=1)  # 4 m^2
    a, b = sample_surface(gt, 500, 0), sample_surface(gt, 500, 1)
    pairwise = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)  # brute force, 500 x 500
    ref = sampling_reference(gt, 500, 0)
    assert ref["ceiling_ratio"] == pytest.approx(100.0 * np.mean(pairwise.min(axis=1) < 0.05))
    assert ref["floor_cm"] == pytest.approx(100.0 * pairwise.min(axis=0).mean()) and ref["floor_cm"] == sampling_floor_cm(gt, 500, 0)
    # 125 points per m^2 leave about one sample per 5 cm disc: a third of the GT points have none
    assert 50.0 < ref["ceiling_ratio"] < 80.0
    fair = a[a[:, 0] > 0.0]  # the GT points in use, e.g. a fair GT's
    assert sampling_reference(gt, 500, 0, gt_points=fair)["ceiling_ratio"] == pytest.approx(100.0 * np.mean(pairwise[a[:, 0] > 0.0].min(axis=1) < 0.05))
    assert sampling_reference(gt, 20_000, 0)["ceiling_ratio"] == 100.0  # 5000 per m^2: every disc holds samples


def test_point_to_mesh_matches_brute_force_on_a_half_sphere():
    gt = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    keep = gt.triangles_center[:, 0] > 0
    recon = trimesh.Trimesh(gt.vertices * 1.02, gt.faces[keep], process=False)
    rp, gp = sample_surface(recon, 300, 0), sample_surface(gt, 300, 1)
    out = point_to_mesh_metrics(recon, gt, rp, gp)
    acc, comp = brute_point_to_mesh(rp, gt), brute_point_to_mesh(gp, recon)
    assert out["accuracy_cm"] == pytest.approx(100 * acc.mean(), abs=1e-4)
    assert out["completion_cm"] == pytest.approx(100 * comp.mean(), abs=1e-4)
    assert out["completion_ratio"] == pytest.approx(100 * np.mean(comp < 0.05))
    assert 40.0 < out["completion_ratio"] < 60.0


def test_point_to_mesh_empty_reconstruction_and_slivers():
    empty = trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), int), process=False)
    gt = plane(n=1)
    out = point_to_mesh_metrics(empty, gt, np.zeros((0, 3)), sample_surface(gt, 100, 0))
    assert out == {"accuracy_cm": float("inf"), "completion_cm": float("inf"), "completion_ratio": 0.0}
    # a zero-area face (marching cubes emits them) changes nothing
    sliver = trimesh.Trimesh(np.vstack([gt.vertices, [[5.0, 5.0, 5.0]]]), np.vstack([gt.faces, [[0, 0, len(gt.vertices)]]]), process=False)
    gp = sample_surface(gt, 100, 0)
    assert point_to_mesh_metrics(sliver, gt, gp, gp)["completion_cm"] < 1e-4


def box_sdf(points, half):
    q = np.abs(points) - half[None, :]
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


def test_mad_of_exact_sdf_is_zero():
    half = np.array([1.0, 0.6, 0.4])
    box = trimesh.creation.box(extents=2 * half)
    assert mad(lambda p: box_sdf(p, half), box, n_points=200_000, seed=0) < 1e-4
    ball = sphere()
    exact = lambda p: np.linalg.norm(p, axis=1) - 1.0
    assert mad(exact, ball, n_points=50_000) < 0.1  # the icosphere's faces lie within 1 mm inside
    assert mad(lambda p: np.linalg.norm(p, axis=1) - 1.05, ball, n_points=50_000) == pytest.approx(5.0, abs=0.15)


def test_mad_jitted_fixed_chunks():
    traces = []

    @jax.jit
    def sdf(p):
        traces.append(p.shape)
        return jnp.linalg.norm(p, axis=1) - 0.9

    ball = sphere()
    value = mad(sdf, ball, n_points=10_000, seed=3, chunk=4096)
    assert traces == [(4096, 3)]
    points = sample_surface(ball, 10_000, seed=3)
    assert value == pytest.approx(np.abs(np.linalg.norm(points, axis=1) - 0.9).mean() * 100, rel=1e-5)


# ----------------------------------------------------------------------------- reports


def test_markdown_table_and_row():
    from narutojax.eval.report import markdown_row, markdown_table

    a = point_metrics(np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]), np.array([[0.0, 0.0, 0.02], [1.0, 0.0, 0.1], [5.0, 0.0, 0.0]]))
    b = dict(a, accuracy_cm=2.0, completion_cm=float("inf"))
    assert markdown_row("x", a).startswith("| x | 6.00 | 137.33 | 33.33 | 137.33 | 6.00 | 50.00 |")
    table = markdown_table({"office0": a, "room0": b}, gt_label="GT culled by virtual cameras", mean_row=True)
    lines = table.splitlines()
    assert lines[0] == "Ground truth: GT culled by virtual cameras."
    assert lines[2].startswith("| run | Acc (cm) | Comp (cm) | Comp ratio (%) | ref. Acc (cm)")
    assert lines[4].startswith("| office0 | 6.00 | 137.33 |")
    assert lines[5].startswith("| room0 | 2.00 | inf |")
    assert lines[6].startswith("| mean | 4.00 | inf | 33.33 |")
    plain = markdown_table([("a", dict(a, mad_cm=1.44))], reference=False)
    assert plain.splitlines()[0] == "| run | Acc (cm) | Comp (cm) | Comp ratio (%) | MAD (cm) |"
    assert plain.splitlines()[2] == "| a | 6.00 | 137.33 | 33.33 | 1.44 |"
    assert "perfect reconstruction" not in table + plain
    sparse = markdown_table([("apartment", dict(a, sampling_ceiling_ratio=96.823)), ("room", dict(a, sampling_ceiling_ratio=100.0))])
    assert "A perfect reconstruction scores at most 96.82 % Comp ratio here" in sparse


def test_metrics_json_roundtrip(tmp_path):
    from narutojax.eval.report import mean_metrics, read_metrics_json, write_metrics_json

    empty = trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), int), process=False)
    out = evaluate_meshes(empty, sphere(), n_points=100)
    path = write_metrics_json({"trial0": out, "n": np.int64(3), "x": np.float32(0.5)}, tmp_path / "sub" / "m.json")
    back = read_metrics_json(path)
    assert back["trial0"]["accuracy_cm"] is None and back["trial0"]["recon_empty"] is True
    assert back["trial0"]["completion_ratio"] == 0.0 and back["n"] == 3 and back["x"] == 0.5
    mean = mean_metrics([{"a": 1.0, "r": {"b": 2.0}, "flag": True}, {"a": 3.0, "r": {"b": 4.0}}])
    assert mean == {"a": 2.0, "r": {"b": 3.0}}
    with pytest.raises(FileNotFoundError, match="metrics file"):
        read_metrics_json(tmp_path / "missing.json")
