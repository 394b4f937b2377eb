"""Volumes, lookup kernels and the GT mesh SDF against slow obvious references."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from narutojax.ground_truth import distance as gt_sdf
from narutojax.planning.box_scenes import box, box_room, merge
from narutojax.planning.volumes import (
    grid_shape,
    make_volumes,
    sdf_at,
    segment_free,
    surface_mask,
    target_uncertainty,
    trilinear,
    volumes_from_arrays,
    voxel_centres,
)
from narutojax.sim.surface import closest_point_on_triangles


def test_grid_shape_office0_bound():
    assert grid_shape([[-2.2, 2.6], [-3.4, 2.1], [-1.4, 2.0]], 0.1) == (49, 56, 35)
    centres = voxel_centres([[0.0, 0.25], [0.0, 0.1], [0.0, 0.3]], 0.1)
    assert centres.shape == (3, 2, 4, 3)
    np.testing.assert_allclose(centres[2, 1, 3], [0.2, 0.1, 0.3], atol=1e-6)


def test_bad_bound_and_voxel_raise():
    with pytest.raises(ValueError, match="bound"):
        grid_shape([[0.0, -1.0], [0.0, 1.0], [0.0, 1.0]], 0.1)
    with pytest.raises(ValueError, match="voxel"):
        grid_shape([[0.0, 1.0], [0.0, 1.0], [0.0, 1.0]], 0.0)


def test_make_volumes_evaluates_on_lattice_in_chunks():
    bound = np.array([[0.0, 0.7], [-0.2, 0.3], [0.0, 0.4]])
    sdf_fn = lambda p: p[:, 0] * 2.0 - p[:, 1] + 0.5 * p[:, 2]
    unc_fn = lambda p: jnp.sum(p * p, axis=1)
    vol = jax.jit(lambda: make_volumes(sdf_fn, unc_fn, bound, 0.1, chunk=7, sdf_scale=0.1))()
    pts = voxel_centres(bound, 0.1)
    np.testing.assert_allclose(vol.sdf, 0.1 * (2 * pts[..., 0] - pts[..., 1] + 0.5 * pts[..., 2]), atol=1e-6)
    np.testing.assert_allclose(vol.uncertainty, np.sum(pts**2, axis=-1), atol=1e-6)
    np.testing.assert_allclose(vol.origin, bound[:, 0], atol=1e-7)


def _trilinear_reference(grid, u):
    u = np.clip(u, 0, np.array(grid.shape) - 1)
    total = 0.0
    for corner in itertools.product((0, 1), repeat=3):
        idx, w = [], 1.0
        for a in range(3):
            i0 = min(int(np.floor(u[a])), grid.shape[a] - 2)
            f = u[a] - i0
            idx.append(i0 + corner[a])
            w *= f if corner[a] else 1 - f
        total += w * grid[tuple(idx)]
    return total


def test_trilinear_matches_reference_with_clamping():
    rng = np.random.default_rng(0)
    grid = rng.normal(size=(4, 5, 3)).astype(np.float32)
    us = rng.uniform(-1.0, 6.0, size=(50, 3)).astype(np.float32)
    got = jax.jit(jax.vmap(lambda u: trilinear(jnp.asarray(grid), u)))(jnp.asarray(us))
    want = [_trilinear_reference(grid.astype(np.float64), u.astype(np.float64)) for u in us]
    np.testing.assert_allclose(got, want, atol=1e-5)


def test_segment_free_matches_loop_and_bound():
    rng = np.random.default_rng(1)
    bound = np.array([[0.0, 1.0], [0.0, 1.0], [0.0, 1.0]])
    sdf = rng.uniform(-0.05, 0.3, size=grid_shape(bound, 0.1)).astype(np.float32)
    vol = volumes_from_arrays(sdf, np.ones_like(sdf), bound, 0.1)
    ends = rng.uniform(-0.05, 1.05, size=(40, 2, 3)).astype(np.float32)
    got = jax.jit(jax.vmap(lambda a, b: segment_free(vol, a, b, 0.05, 9)))(jnp.asarray(ends[:, 0]), jnp.asarray(ends[:, 1]))
    for (a, b), free in zip(ends, np.asarray(got)):
        want = True
        for t in np.linspace(0.0, 1.0, 9):
            p = a + t * (b - a)
            inside = np.all(p >= bound[:, 0]) and np.all(p <= bound[:, 1])
            value = _trilinear_reference(sdf.astype(np.float64), (p - bound[:, 0]) / 0.1)
            want &= bool(inside and value > 0.05)
        assert bool(free) == want
    assert 5 < int(np.sum(got)) < 35


def test_target_uncertainty_band():
    sdf = np.array([-0.01, 0.0, 0.02, 0.049, 0.05, 0.2], np.float32).reshape(6, 1, 1)
    unc = np.arange(1, 7, dtype=np.float32).reshape(6, 1, 1)
    vol = volumes_from_arrays(
        np.broadcast_to(sdf, (6, 2, 2)), np.broadcast_to(unc, (6, 2, 2)), [[0, 0.5], [0, 0.1], [0, 0.1]], 0.1
    )
    np.testing.assert_array_equal(surface_mask(vol, 0.05)[:, 0, 0], [False, True, True, True, False, False])
    np.testing.assert_allclose(target_uncertainty(vol, 0.05)[:, 0, 0], [0, 2, 3, 4, 0, 0])


# ----------------------------------------------------------------------------- GT SDF


def _closest_point_reference(p, a, b, c):
    """Projection onto the plane if inside the triangle, else the best of the three edges."""
    n = np.cross(b - a, c - a)
    n = n / np.linalg.norm(n)
    q = p - np.dot(p - a, n) * n
    area = np.dot(np.cross(b - a, c - a), n)
    w = [
        np.dot(np.cross(c - b, q - b), n) / area,
        np.dot(np.cross(a - c, q - c), n) / area,
        np.dot(np.cross(b - a, q - a), n) / area,
    ]
    if min(w) >= 0:
        return q
    best = None
    for u, v in ((a, b), (b, c), (c, a)):
        t = np.clip(np.dot(p - u, v - u) / np.dot(v - u, v - u), 0.0, 1.0)
        cand = u + t * (v - u)
        if best is None or np.linalg.norm(p - cand) < np.linalg.norm(p - best):
            best = cand
    return best


def test_closest_point_on_triangles_matches_reference():
    rng = np.random.default_rng(2)
    p, a, b, c = (rng.normal(size=(300, 3)) for _ in range(4))
    bary, squared = closest_point_on_triangles(p, np.stack([a, b, c], axis=1))
    got = bary[:, :1] * a + bary[:, 1:2] * b + bary[:, 2:] * c
    want = np.array([_closest_point_reference(*x) for x in zip(p, a, b, c)])
    np.testing.assert_allclose(got, want, atol=1e-9)
    np.testing.assert_allclose(gt_sdf.point_triangle_distance(p, a, b, c), np.sqrt(squared), atol=1e-12)
    d_jax = jax.vmap(gt_sdf.point_triangle_distance_jax)(
        jnp.asarray(p, jnp.float32), jnp.asarray(np.stack([a, b, c], axis=1), jnp.float32)
    )
    np.testing.assert_allclose(d_jax, np.linalg.norm(p - want, axis=1), atol=2e-5)


@pytest.fixture(scope="module")
def small_scene():
    furniture = [((0.5, 0.5, 0.0), (1.2, 0.9, 0.6))]
    chambers = [((1.8, 1.2, 0.3), (2.6, 2.2, 1.3), 0.1)]
    return box_room(size=(3.0, 2.5, 2.0), furniture=furniture, chambers=chambers)


def _inside(p, lo, hi):
    return np.all((p > np.asarray(lo)) & (p < np.asarray(hi)), axis=1)


def test_mesh_sdf_matches_brute_force_and_box_membership(small_scene):
    vertices, faces, bound = small_scene
    mesh = gt_sdf.MeshSDF(vertices, faces, exact_band=0.5)
    rng = np.random.default_rng(3)
    pts = rng.uniform(bound[:, 0], bound[:, 1], size=(1500, 3))
    tri = vertices[faces].astype(np.float64)
    exact = np.array(
        [gt_sdf.point_triangle_distance(np.repeat(p[None], len(tri), 0), tri[:, 0], tri[:, 1], tri[:, 2]).min() for p in pts]
    )
    got = mesh.distance(pts)
    near = exact < 0.5
    assert near.sum() > 500
    np.testing.assert_allclose(got[near], exact[near], atol=2e-6)
    assert np.all(got[~near] >= exact[~near] - 2e-6) and np.all(got[~near] >= 0.5 - 2e-6)
    free = _inside(pts, (0, 0, 0), (3.0, 2.5, 2.0)) & ~_inside(pts, (0.5, 0.5, 0.0), (1.2, 0.9, 0.6))
    free &= ~_inside(pts, (1.8, 1.2, 0.3), (2.6, 2.2, 1.3)) | _inside(pts, (1.9, 1.3, 0.4), (2.5, 2.1, 1.2))
    np.testing.assert_array_equal(mesh.sdf(pts) > 0, free)


def test_lattice_sign_matches_point_sign_off_surface(small_scene):
    vertices, faces, bound = small_scene
    vertices = vertices + np.float32(0.013)  # surfaces off the lattice
    vol = gt_sdf.gt_volumes(type("S", (), dict(vertices=vertices, faces=faces, bound=bound))())
    pts = voxel_centres(bound, 0.1).reshape(-1, 3)
    np.testing.assert_allclose(np.asarray(vol.sdf).reshape(-1), gt_sdf.MeshSDF(vertices, faces).sdf(pts), atol=1e-6)
    assert float(sdf_at(vol, jnp.array([1.5, 1.8, 1.0]))) > 0.3  # room interior
    assert float(sdf_at(vol, jnp.array([0.85, 0.7, 0.3]))) < 0  # inside the furniture box


def test_box_and_merge_validate():
    v, f = merge([box((0, 0, 0), (1, 1, 1)), box((2, 0, 0), (3, 1, 1), inward=True)])
    assert v.shape == (16, 3) and f.shape == (24, 3) and f.max() == 15
    with pytest.raises(ValueError, match="lo < hi"):
        box((0, 0, 0), (1, 0, 1))
