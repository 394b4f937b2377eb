"""Mesh extraction: analytic SDFs in truncation units -> marching cubes -> coloured, oriented mesh."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh
from skimage.measure import marching_cubes

from narutojax.mapping.mesh import extract_mesh, lattice_shape, query_chunked, sdf_lattice, valid_cell_mask

TRUNC = 0.1
CENTRE = np.array([0.05, -0.03, 0.02], np.float32)
RADIUS = 0.5
BOUND = np.array([[-0.7, 0.7], [-0.7, 0.7], [-0.7, 0.7]], np.float32)


def sphere_colour(points):
    return np.clip((points - BOUND[:, 0][None, :]) / 1.4, 0.0, 1.0).astype(np.float32)


def sphere_query(points):
    """Exact sphere SDF in truncation units and a position-dependent colour."""
    dist = np.linalg.norm(points - CENTRE[None, :], axis=1)
    return (dist - RADIUS) / TRUNC, sphere_colour(points)


def test_lattice_shape_stays_inside_bound():
    assert lattice_shape([[0, 1], [0, 0.5], [-1, 1]], 0.1) == (11, 6, 21)
    assert lattice_shape([[0, 1.05], [0, 0.5], [-1, 1]], 0.1) == (11, 6, 21)
    with pytest.raises(ValueError, match="voxel"):
        lattice_shape([[0, 1], [0, 1], [0, 1]], 0.0)
    with pytest.raises(ValueError, match="bound"):
        lattice_shape([[0, 1], [1, 0], [0, 1]], 0.1)


def test_query_chunked_pads_to_fixed_size_and_matches_direct_call():
    rng = np.random.default_rng(0)
    points = rng.uniform(-1, 1, (1000, 3)).astype(np.float32)
    sizes = []

    def query(p):
        sizes.append(p.shape[0])
        return sphere_query(p)

    sdf, rgb = query_chunked(query, points, chunk=256)
    assert sizes == [256] * 4
    ref_sdf, ref_rgb = sphere_query(points)
    np.testing.assert_allclose(sdf, ref_sdf, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(rgb, ref_rgb, atol=1e-7)


def test_sdf_lattice_point_order_matches_loop_reference():
    bound = np.array([[0.0, 0.2], [1.0, 1.3], [-0.1, 0.0]])
    voxel = 0.1
    lin = lambda p: (p[:, 0] * 100 + p[:, 1] * 10 + p[:, 2], np.zeros_like(p))
    lattice = sdf_lattice(lin, bound, voxel, chunk=7)
    assert lattice.shape == (3, 4, 2)
    for i in range(3):
        for j in range(4):
            for k in range(2):
                x, y, z = bound[0, 0] + i * voxel, bound[1, 0] + j * voxel, bound[2, 0] + k * voxel
                assert lattice[i, j, k] == pytest.approx(x * 100 + y * 10 + z, abs=1e-4)


def test_skimage_mask_is_indexed_by_cell_upper_corner():
    """valid_cell_mask relies on this skimage convention."""
    grid = np.stack(np.meshgrid(*[np.arange(8)] * 3, indexing="ij"), -1).astype(np.float32)
    plane = grid[..., 0] - 3.5  # surface between x = 3 and x = 4
    mask = np.zeros(plane.shape, bool)
    mask[4, 2, 5] = True
    verts, _, _, _ = marching_cubes(plane, 0.0, mask=mask)
    np.testing.assert_allclose(verts[:, 0], 3.5)
    assert verts[:, 1].min() == 1 and verts[:, 1].max() == 2
    assert verts[:, 2].min() == 4 and verts[:, 2].max() == 5


def test_valid_cell_mask_matches_loop_reference():
    rng = np.random.default_rng(1)
    sdf = rng.uniform(-4, 4, (5, 4, 6)).astype(np.float32)
    sdf[2, 1, 3] = np.nan
    mask = valid_cell_mask(sdf, 3.0)
    for i in range(5):
        for j in range(4):
            for k in range(6):
                if i == 0 or j == 0 or k == 0:
                    expect = False
                else:
                    corners = sdf[i - 1 : i + 1, j - 1 : j + 1, k - 1 : k + 1]
                    expect = bool(np.all(np.isfinite(corners)) and np.all(np.abs(corners) < 3.0))
                assert mask[i, j, k] == expect


def test_sphere_mesh_is_accurate_coloured_and_oriented():
    mesh = extract_mesh(sphere_query, BOUND, voxel=0.02, sdf_clip=3.0, chunk=65536)
    assert len(mesh.faces) > 1000
    dist = np.abs(np.linalg.norm(mesh.vertices - CENTRE[None, :], axis=1) - RADIUS)
    assert dist.max() < 0.01
    # colours are the query's colour at the vertices (uint8 quantised)
    expect = np.round(sphere_colour(mesh.vertices.astype(np.float32)) * 255)
    np.testing.assert_allclose(mesh.visual.vertex_colors[:, :3].astype(np.float64), expect, atol=1.0)
    # normals point toward positive SDF (outward for a sphere)
    outward = mesh.triangles_center - CENTRE[None, :]
    assert np.all(np.sum(mesh.face_normals * outward, axis=1) > 0)
    # the surface is closed: area and volume of the sphere
    assert mesh.area == pytest.approx(4 * np.pi * RADIUS**2, rel=0.02)
    assert mesh.volume == pytest.approx(4 / 3 * np.pi * RADIUS**3, rel=0.02)


def test_clipped_cells_give_no_spurious_faces():
    """Far from the surface the field flips sign wildly with |s| >= clip: no faces there."""

    def wild(points):
        s, rgb = sphere_query(points)
        far = np.abs(s) >= 3.0
        checker = np.where(np.floor(points[:, 0] / 0.05).astype(np.int64) % 2 == 0, 5.0, -5.0)
        return np.where(far, checker, s).astype(np.float32), rgb

    mesh = extract_mesh(wild, BOUND, voxel=0.02, sdf_clip=3.0)
    dist = np.abs(np.linalg.norm(mesh.vertices - CENTRE[None, :], axis=1) - RADIUS)
    assert len(mesh.faces) > 1000 and dist.max() < 0.01
    # and without the clip (huge clip) the checkerboard does produce faces: the test can fail
    unclipped = extract_mesh(wild, BOUND, voxel=0.02, sdf_clip=1e9)
    far_dist = np.abs(np.linalg.norm(unclipped.vertices - CENTRE[None, :], axis=1) - RADIUS)
    assert far_dist.max() > 0.1


def test_jitted_query_compiles_once_and_gives_same_mesh():
    traces = []

    @jax.jit
    def query(points):
        traces.append(points.shape)
        dist = jnp.linalg.norm(points - jnp.asarray(CENTRE)[None, :], axis=1)
        return (dist - RADIUS) / TRUNC, jnp.clip((points - jnp.asarray(BOUND[:, 0])[None, :]) / 1.4, 0.0, 1.0)

    mesh = extract_mesh(query, BOUND, voxel=0.04, chunk=4096)
    ref = extract_mesh(sphere_query, BOUND, voxel=0.04, chunk=4096)
    assert traces == [(4096, 3)]
    np.testing.assert_array_equal(mesh.faces, ref.faces)
    np.testing.assert_allclose(mesh.vertices, ref.vertices, atol=1e-5)


def test_no_surface_gives_empty_mesh():
    mesh = extract_mesh(lambda p: (np.ones(len(p), np.float32), np.zeros((len(p), 3), np.float32)), BOUND, voxel=0.1)
    assert len(mesh.faces) == 0 and len(mesh.vertices) == 0


def test_ply_roundtrip_keeps_colours(tmp_path):
    mesh = extract_mesh(sphere_query, BOUND, voxel=0.1)
    path = tmp_path / "sphere.ply"
    mesh.export(path)
    loaded = trimesh.load(path, process=False)
    np.testing.assert_allclose(loaded.vertices, mesh.vertices, atol=1e-6)
    np.testing.assert_array_equal(loaded.faces, mesh.faces)
    np.testing.assert_array_equal(loaded.visual.vertex_colors, mesh.visual.vertex_colors)


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="chunk"):
        extract_mesh(sphere_query, BOUND, chunk=0)
    with pytest.raises(ValueError, match="sdf_clip"):
        extract_mesh(sphere_query, BOUND, sdf_clip=0.0)
    with pytest.raises(ValueError, match="query_fn returned"):
        extract_mesh(lambda p: (np.zeros(3), np.zeros((3, 3))), BOUND, voxel=0.2, chunk=64)
