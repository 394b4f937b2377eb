"""Mesh extraction from a neural SDF: dense lattice, marching cubes at 0, vertex colours (SPEC section 4, "Mesh").

The field is queried on a dense lattice of ``voxel`` spacing over the marching-cubes bound, in
fixed-size chunks (the last one padded) so that a jitted query compiles once. Cells with a corner
where |s| >= ``sdf_clip`` (truncation units) are left empty: far from observed surfaces the
network's SDF is unconstrained, and without the mask marching cubes would put spurious faces
where it happens to change sign. Faces are oriented with normals toward positive SDF (free space).
"""

from __future__ import annotations

from typing import Callable

import jax
import numpy as np
import trimesh
from skimage.measure import marching_cubes

from narutojax import bounds

QueryFn = Callable[[np.ndarray], tuple]


def map_queries(field, params, truncation: float) -> tuple[QueryFn, Callable]:
    """Host-side queries of one map for mesh extraction and evaluation.

    field: the mapper's Field; params: its FieldParams; truncation: metres per SDF unit.
    -> (query for ``extract_mesh``: points (n, 3) -> (sdf (n,) in truncation units, rgb (n, 3)),
        metric SDF: points (n, 3) -> (n,) metres). The parameters enter the jitted functions as
        arguments, not as baked-in constants, so the compiled code is shared between maps of one
        shape (a run's snapshots, its final mesh, the next trial).
    """
    query = jax.jit(field.sdf_and_color_batch)
    metric = jax.jit(lambda prm, p: field.sdf_and_color_batch(prm, p)[0] * truncation)
    return (lambda p: query(params, p)), (lambda p: metric(params, p))


def lattice_shape(bound, voxel: float) -> tuple[int, int, int]:
    """Number of lattice points per axis for ``voxel`` spacing inside ``bound`` (3, 2): the one rule
    of ``bounds.lattice_shape`` (from the minimum corner, not past the maximum), at least 2 per axis."""
    bound = check_mesh_bound(bound)
    shape = bounds.lattice_shape(bound, voxel, "extract_mesh")
    if min(shape) < 2:
        raise ValueError(f"extract_mesh: bound {bound.tolist()} is thinner than one voxel of {voxel} m on some axis")
    return shape


def check_mesh_bound(bound) -> np.ndarray:
    """Validate a bound as float64 (3, 2) with min < max; raises ValueError naming it."""
    arr = np.asarray(bound, dtype=np.float64)
    if arr.shape != (3, 2) or not np.all(np.isfinite(arr)) or np.any(arr[:, 1] <= arr[:, 0]):
        raise ValueError(f"extract_mesh: bound must be finite [[xmin,xmax],[ymin,ymax],[zmin,zmax]] with min < max, got {arr.tolist()}")
    return arr


def query_chunked(query_fn: QueryFn, points: np.ndarray, chunk: int = 65536) -> tuple[np.ndarray, np.ndarray]:
    """Call ``query_fn`` on ``points`` in chunks of exactly ``chunk`` points (the last padded).

    query_fn: points (chunk, 3) float32 -> (sdf (chunk,), rgb (chunk, 3)); points: (N, 3)
    -> sdf (N,) float32, rgb (N, 3) float32.
    """
    points = np.asarray(points, np.float32)
    n = points.shape[0]
    sdf = np.empty((n,), np.float32)
    rgb = np.empty((n, 3), np.float32)
    for start in range(0, n, chunk):
        block = points[start : start + chunk]
        m = block.shape[0]
        if m < chunk:
            block = np.concatenate([block, np.repeat(block[-1:], chunk - m, axis=0)], axis=0)
        s, c = query_fn(block)
        s = np.asarray(s, np.float32).reshape(-1)
        c = np.asarray(c, np.float32).reshape(-1, 3)
        if s.shape[0] != chunk or c.shape[0] != chunk:
            raise ValueError(f"extract_mesh: query_fn returned sdf {s.shape} and rgb {c.shape} for {chunk} points")
        sdf[start : start + m] = s[:m]
        rgb[start : start + m] = c[:m]
    return sdf, rgb


def lattice_points(bound, shape: tuple[int, int, int], voxel: float, flat_index: np.ndarray) -> np.ndarray:
    """World coordinates of lattice points given by C-order flat indices. -> (N, 3) float32."""
    ijk = np.stack(np.unravel_index(flat_index, shape), axis=-1).astype(np.float64)
    return (np.asarray(bound, np.float64)[:, 0][None, :] + ijk * voxel).astype(np.float32)


def sdf_lattice(query_fn: QueryFn, bound, voxel: float = 0.02, chunk: int = 65536) -> np.ndarray:
    """The SDF on the dense lattice over ``bound``. -> (nx, ny, nz) float32 (C order, x slowest)."""
    shape = lattice_shape(bound, voxel)
    total = int(np.prod(shape))
    out = np.empty((total,), np.float32)
    # Build the points chunk by chunk: the full lattice of an office scene is ~1e7 points.
    step = chunk * 16
    for start in range(0, total, step):
        idx = np.arange(start, min(start + step, total))
        out[idx] = query_chunked(query_fn, lattice_points(bound, shape, voxel, idx), chunk)[0]
    return out.reshape(shape)


def valid_cell_mask(sdf: np.ndarray, sdf_clip: float) -> np.ndarray:
    """Per-lattice-point mask in skimage's convention: True at (i+1, j+1, k+1) when the cell
    [i, i+1] x [j, j+1] x [k, k+1] has all 8 corners finite with |s| < sdf_clip.

    sdf: (nx, ny, nz) -> (nx, ny, nz) bool. (skimage's marching cubes processes a cell when the
    mask is set at the cell's upper corner; tests/test_mesh.py checks this.)
    """
    ok = np.isfinite(sdf) & (np.abs(sdf) < sdf_clip)
    cell = ok[:-1, :-1, :-1].copy()
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                cell &= ok[dx : dx + ok.shape[0] - 1, dy : dy + ok.shape[1] - 1, dz : dz + ok.shape[2] - 1]
    mask = np.zeros(sdf.shape, bool)
    mask[1:, 1:, 1:] = cell
    return mask


def empty_mesh() -> trimesh.Trimesh:
    """A mesh with no vertices and no faces."""
    return trimesh.Trimesh(np.zeros((0, 3), np.float64), np.zeros((0, 3), np.int64), process=False)


def mesh_from_lattice(sdf: np.ndarray, bound, voxel: float, sdf_clip: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    """Marching cubes at level 0 on a lattice, clipped cells left empty.

    sdf: (nx, ny, nz) with lattice point (i, j, k) at bound[:, 0] + (i, j, k) * voxel
    -> vertices (V, 3) float64 world, faces (F, 3) int64, normals toward positive SDF.
    """
    bound = check_mesh_bound(bound)
    mask = valid_cell_mask(sdf, sdf_clip)
    empty = (np.zeros((0, 3), np.float64), np.zeros((0, 3), np.int64))
    if not mask.any():
        return empty
    volume = np.where(np.isfinite(sdf), sdf, sdf_clip).astype(np.float32)
    try:
        # With skimage's 'descent' winding the right-hand face normals point toward increasing s
        # (free space); tests/test_mesh.py checks this on a sphere.
        verts, faces, _, _ = marching_cubes(volume, level=0.0, spacing=(voxel,) * 3, gradient_direction="descent", mask=mask)
    except (RuntimeError, ValueError):  # no sign change in the valid cells
        return empty
    return verts.astype(np.float64) + bound[:, 0][None, :], faces.astype(np.int64)


def extract_mesh(query_fn: QueryFn, bound, voxel: float = 0.02, sdf_clip: float = 3.0, chunk: int = 65536) -> trimesh.Trimesh:
    """Extract a coloured triangle mesh from a neural field.

    query_fn: points (chunk, 3) float32 world metres -> (sdf (chunk,) in truncation units,
      rgb (chunk, 3) in [0, 1]); may be a jitted JAX function (always called with ``chunk`` points);
    bound: (3, 2) marching-cubes bound in metres; voxel: lattice spacing in metres;
    sdf_clip: cells with a corner where |s| >= sdf_clip are left empty; chunk: points per call.
    -> trimesh.Trimesh (not processed: vertices as marching cubes made them) with face normals
    toward positive SDF and vertex colours (uint8 RGBA) from ``query_fn`` at the vertices; an empty
    mesh when no valid cell contains the surface. Write it with ``mesh.export("x.ply")``.
    """
    if chunk < 1:
        raise ValueError(f"extract_mesh: chunk must be >= 1, got {chunk}")
    if not sdf_clip > 0:
        raise ValueError(f"extract_mesh: sdf_clip must be > 0, got {sdf_clip}")
    sdf = sdf_lattice(query_fn, bound, voxel, chunk)
    vertices, faces = mesh_from_lattice(sdf, bound, voxel, sdf_clip)
    if len(faces) == 0:
        return empty_mesh()
    _, rgb = query_chunked(query_fn, vertices.astype(np.float32), chunk)
    return colored_mesh(vertices, faces, rgb)


def colored_mesh(vertices: np.ndarray, faces: np.ndarray, rgb: np.ndarray) -> trimesh.Trimesh:
    """A trimesh with vertex colours. vertices: (V, 3), faces: (F, 3), rgb: (V, 3) in [0, 1]."""
    rgb8 = np.clip(np.round(np.nan_to_num(np.asarray(rgb, np.float64)) * 255.0), 0, 255).astype(np.uint8)
    rgba = np.concatenate([rgb8, np.full((rgb8.shape[0], 1), 255, np.uint8)], axis=1)
    return trimesh.Trimesh(vertices, faces, vertex_colors=rgba, process=False)
