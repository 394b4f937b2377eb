"""Ground-truth signed distance of a triangle mesh (host side, numpy + scipy).

Distance: exact point-triangle closest distance (Ericson, Real-Time Collision Detection 5.1.5).
Candidate triangles come from a KD-tree over the centroids of the mesh subdivided so that no edge
is longer than ``max_edge`` (the surface is unchanged). A query takes its k nearest centroids;
the result is certified exact when the k-th centroid distance minus the largest
centroid-to-corner radius R is at least the best distance found (no other triangle can be
closer); uncertified points are retried with 8x more candidates, finally against all triangles.
Points farther than ``exact_band`` (0.5 m) from every surface stop early with the distance to
their nearest candidate (an upper bound >= exact_band): the planner's thresholds (5 and 8 cm,
the trilinear cells around them) only read values well inside the band. The apartment-size
volume (about 374k voxels) takes a few seconds.

Sign: ray parity. A ray from the point in a fixed generic direction (not axis aligned, so that
rays do not graze the edges of axis-aligned scenes) crosses the mesh an odd number of times
when the point is enclosed by an odd number of closed surfaces. A scene is a closed room shell
seen from inside plus closed furniture, so the room's free space (inside the shell, outside all
furniture) has odd parity and is POSITIVE; inside furniture, inside double-sided walls and
outside the building are negative.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import trimesh
from scipy.spatial import cKDTree

from .volumes import Volumes, grid_shape, volumes_from_arrays, voxel_centres

_RAY_ROTATION_ANGLES = (0.3179, 0.2113, 0.4271)  # radians about x, y, z: a generic ray direction


def closest_point_on_triangles(p, a, b, c):
    """Closest point of each triangle to each point. p, a, b, c: (N, 3) -> (N, 3) float64."""
    p, a, b, c = (np.asarray(v, np.float64) for v in (p, a, b, c))
    dot = lambda u, v: np.einsum("ij,ij->i", u, v)
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = dot(ab, ap), dot(ac, ap)
    bp = p - b
    d3, d4 = dot(ab, bp), dot(ac, bp)
    cp = p - c
    d5, d6 = dot(ab, cp), dot(ac, cp)
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4
    safe = lambda x: np.where(np.abs(x) > 1e-300, x, 1.0)
    v_ab = d1 / safe(d1 - d3)
    w_ac = d2 / safe(d2 - d6)
    w_bc = (d4 - d3) / safe((d4 - d3) + (d5 - d6))
    denom = safe(va + vb + vc)
    v_in, w_in = vb / denom, vc / denom
    candidates = [
        a,
        b,
        a + v_ab[:, None] * ab,
        c,
        a + w_ac[:, None] * ac,
        b + w_bc[:, None] * (c - b),
        a + v_in[:, None] * ab + w_in[:, None] * ac,
    ]
    regions = [
        (d1 <= 0) & (d2 <= 0),
        (d3 >= 0) & (d4 <= d3),
        (vc <= 0) & (d1 >= 0) & (d3 <= 0),
        (d6 >= 0) & (d5 <= d6),
        (vb <= 0) & (d2 >= 0) & (d6 <= 0),
        (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0),
    ]
    out = candidates[-1].copy()
    taken = np.zeros(len(p), bool)
    for region, cand in zip(regions, candidates[:-1]):
        use = region & ~taken
        out[use] = cand[use]
        taken |= use
    return out


def point_triangle_distance(p, a, b, c):
    """Exact Euclidean distance from points to triangles. (N, 3) x 4 -> (N,) float64."""
    return np.linalg.norm(np.asarray(p, np.float64) - closest_point_on_triangles(p, a, b, c), axis=1)


def point_triangle_distance_jax(p, tri):
    """Same as ``point_triangle_distance`` for ONE point and ONE triangle, in jax (float32).
    p: (3,), tri: (3, 3) corners -> ()."""
    a, b, c = tri[0], tri[1], tri[2]
    ab, ac, ap, bp, cp = b - a, c - a, p - a, p - b, p - c
    d1, d2, d3, d4, d5, d6 = ab @ ap, ac @ ap, ab @ bp, ac @ bp, ab @ cp, ac @ cp
    vc, vb, va = d1 * d4 - d3 * d2, d5 * d2 - d1 * d6, d3 * d6 - d5 * d4
    safe = lambda x: jnp.where(jnp.abs(x) > 1e-30, x, 1.0)
    denom = safe(va + vb + vc)
    closest = a + (vb / denom) * ab + (vc / denom) * ac
    choices = [
        ((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0), b + ((d4 - d3) / safe((d4 - d3) + (d5 - d6))) * (c - b)),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + (d2 / safe(d2 - d6)) * ac),
        ((d6 >= 0) & (d5 <= d6), c),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + (d1 / safe(d1 - d3)) * ab),
        ((d3 >= 0) & (d4 <= d3), b),
        ((d1 <= 0) & (d2 <= 0), a),
    ]
    for cond, point in choices:  # applied in reverse priority, so the first region wins
        closest = jnp.where(cond, point, closest)
    return jnp.linalg.norm(p - closest)


@jax.jit
def _min_distance_to_candidates(points, triangles, ids):
    """points: (n, 3), triangles: (T, 3, 3), ids: (n, k) -> (n,) min distance over each row's candidates."""
    per_point = lambda p, row: jnp.min(jax.vmap(lambda t: point_triangle_distance_jax(p, t))(triangles[row]))
    return jax.vmap(per_point)(points, ids)


def _rotation() -> np.ndarray:
    ax, ay, az = _RAY_ROTATION_ANGLES
    rx = np.array([[1, 0, 0], [0, np.cos(ax), -np.sin(ax)], [0, np.sin(ax), np.cos(ax)]])
    ry = np.array([[np.cos(ay), 0, np.sin(ay)], [0, 1, 0], [-np.sin(ay), 0, np.cos(ay)]])
    rz = np.array([[np.cos(az), -np.sin(az), 0], [np.sin(az), np.cos(az), 0], [0, 0, 1]])
    return rz @ ry @ rx


class MeshSDF:
    """Signed distance queries against one triangle mesh (precomputed search structures).

    vertices: (V, 3), faces: (F, 3); max_edge: subdivision edge length for the distance
    candidates (metres); cell: bucket size (metres) of the parity ray test; exact_band: the
    distance is certified exact below this (metres), an upper bound beyond it.
    """

    def __init__(self, vertices, faces, max_edge: float = 1.0, cell: float = 0.25, exact_band: float = 0.5):
        vertices = np.asarray(vertices, np.float64)
        faces = np.asarray(faces, np.int64)
        if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
            raise ValueError(f"MeshSDF: need vertices (V, 3) and faces (F, 3) with F > 0, got {vertices.shape} and {faces.shape}")
        if faces.min() < 0 or faces.max() >= len(vertices):
            raise ValueError(f"MeshSDF: face indices out of range [0, {len(vertices)})")
        self.triangles = vertices[faces]  # (F, 3, 3)
        self.exact_band = float(exact_band)
        self._init_distance(vertices, faces, max_edge)
        self._init_parity(cell)

    # ------------------------------------------------------------------ distance

    def _init_distance(self, vertices, faces, max_edge):
        sub_v, sub_f = trimesh.remesh.subdivide_to_size(vertices, faces, max_edge=max_edge, max_iter=20)
        tris = np.asarray(sub_v, np.float64)[np.asarray(sub_f)]
        self._sub = tris
        self._sub_jax = jnp.asarray(tris, jnp.float32)
        centroids = tris.mean(axis=1)
        self._radius = float(np.max(np.linalg.norm(tris - centroids[:, None, :], axis=2)))
        self._tree = cKDTree(centroids)

    def distance(self, points, k: int = 8) -> np.ndarray:
        """Unsigned distance to the mesh (float32 arithmetic). points: (N, 3) -> (N,) float64.

        Exact (certified) wherever the distance is below ``exact_band``; beyond it, the distance to
        the nearest of the k candidate triangles (an upper bound of the exact value, itself
        >= exact_band)."""
        points = np.asarray(points, np.float64).reshape(-1, 3)
        n_tri = len(self._sub)
        out = np.empty(len(points))
        pending = np.arange(len(points))
        while len(pending):
            if k >= n_tri:  # brute force over all triangles
                ids = np.broadcast_to(np.arange(n_tri), (len(pending), n_tri))
                out[pending] = self._candidates_min(points[pending], ids)
                break
            dc, ic = self._tree.query(points[pending], k=k)
            best = self._candidates_min(points[pending], ic)
            lower = dc[:, -1] - self._radius  # no triangle outside the candidates is closer than this
            certified = (lower >= best) | (lower >= self.exact_band)
            out[pending[certified]] = best[certified]
            pending = pending[~certified]
            k *= 8
        return out

    def _candidates_min(self, points, ids, pairs_per_call: int = 1 << 19) -> np.ndarray:
        """Min exact distance over candidate triangles, in fixed-size padded jax calls (few compiles)."""
        k = ids.shape[1]
        rows = max(1, pairs_per_call // k)
        rows = 1 << int(np.ceil(np.log2(min(rows, max(len(points), 1)))))
        out = np.empty(len(points))
        for start in range(0, len(points), rows):
            p = points[start : start + rows]
            i = ids[start : start + rows]
            n = len(p)
            if n < rows:
                p = np.concatenate([p, np.repeat(p[:1], rows - n, axis=0)])
                i = np.concatenate([i, np.repeat(i[:1], rows - n, axis=0)])
            d = _min_distance_to_candidates(jnp.asarray(p, jnp.float32), self._sub_jax, jnp.asarray(i, jnp.int32))
            out[start : start + n] = np.asarray(d)[:n]
        return out

    # ------------------------------------------------------------------ sign

    def _init_parity(self, cell):
        rot = _rotation()
        tris = self.triangles @ rot.T  # ray along +x in this frame
        y, z = tris[:, :, 1], tris[:, :, 2]
        area2 = (y[:, 1] - y[:, 0]) * (z[:, 2] - z[:, 0]) - (y[:, 2] - y[:, 0]) * (z[:, 1] - z[:, 0])
        keep = np.abs(area2) > 1e-14
        self._rot = rot
        self._ptris = tris[keep]
        self._parea = area2[keep]
        lo = self._ptris[:, :, 1:].min(axis=1)
        hi = self._ptris[:, :, 1:].max(axis=1)
        self._cell = float(cell)
        self._corner = lo.min(axis=0) - cell
        c0 = np.floor((lo - self._corner) / cell).astype(np.int64)
        c1 = np.floor((hi - self._corner) / cell).astype(np.int64)
        self._ncells = c1.max(axis=0) + 2
        span = c1 - c0 + 1
        count = span[:, 0] * span[:, 1]
        tri_id = np.repeat(np.arange(len(count)), count)
        local = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
        iy = c0[tri_id, 0] + local // span[tri_id, 1]
        iz = c0[tri_id, 1] + local % span[tri_id, 1]
        cell_id = iy * self._ncells[1] + iz
        order = np.argsort(cell_id, kind="stable")
        self._cell_tris = tri_id[order]
        counts = np.bincount(cell_id, minlength=int(self._ncells[0] * self._ncells[1]))
        self._cell_start = np.concatenate([[0], np.cumsum(counts)])

    def odd_parity(self, points, chunk: int = 32768) -> np.ndarray:
        """Whether a ray from each point crosses the mesh an odd number of times. (N, 3) -> (N,) bool."""
        points = np.asarray(points, np.float64).reshape(-1, 3)
        out = np.zeros(len(points), bool)
        for start in range(0, len(points), chunk):
            out[start : start + chunk] = self._parity_chunk(points[start : start + chunk])
        return out

    def _parity_chunk(self, points):
        p = points @ self._rot.T
        cyz = np.floor((p[:, 1:] - self._corner) / self._cell).astype(np.int64)
        inside = np.all((cyz >= 0) & (cyz < self._ncells), axis=1)
        cell_id = np.where(inside, cyz[:, 0] * self._ncells[1] + cyz[:, 1], 0)
        begin = self._cell_start[cell_id]
        count = np.where(inside, self._cell_start[cell_id + 1] - begin, 0)
        pid = np.repeat(np.arange(len(p)), count)
        local = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
        tid = self._cell_tris[np.repeat(begin, count) + local]
        tri = self._ptris[tid]
        py, pz = p[pid, 1], p[pid, 2]
        y, z = tri[:, :, 1], tri[:, :, 2]
        # barycentric weights of (py, pz) in the projected triangle
        w0 = ((y[:, 1] - py) * (z[:, 2] - pz) - (y[:, 2] - py) * (z[:, 1] - pz)) / self._parea[tid]
        w1 = ((y[:, 2] - py) * (z[:, 0] - pz) - (y[:, 0] - py) * (z[:, 2] - pz)) / self._parea[tid]
        w2 = 1.0 - w0 - w1
        hit = (w0 > 0) & (w1 > 0) & (w2 > 0)
        x_hit = w0 * tri[:, 0, 0] + w1 * tri[:, 1, 0] + w2 * tri[:, 2, 0]
        crossing = hit & (x_hit > p[pid, 0])
        return (np.bincount(pid[crossing], minlength=len(p)) % 2).astype(bool)

    # ------------------------------------------------------------------ signed

    def sdf(self, points) -> np.ndarray:
        """Signed distance in metres, positive in the room's free space. (N, 3) -> (N,) float64."""
        points = np.asarray(points, np.float64).reshape(-1, 3)
        return np.where(self.odd_parity(points), 1.0, -1.0) * self.distance(points)


def gt_sdf_grid(vertices, faces, bound, voxel: float = 0.1) -> np.ndarray:
    """GT SDF (metres) at the voxel centres of a bound. -> (X, Y, Z) float32."""
    points = voxel_centres(bound, voxel).reshape(-1, 3)
    return MeshSDF(vertices, faces).sdf(points).astype(np.float32).reshape(grid_shape(bound, voxel))


def gt_volumes(scene, voxel: float = 0.1, uncertainty=None) -> Volumes:
    """Volumes of a Scene (``.vertices``, ``.faces``, ``.bound``) with its GT SDF; uncertainty
    (X, Y, Z) defaults to ones."""
    sdf = gt_sdf_grid(scene.vertices, scene.faces, scene.bound, voxel)
    unc = np.ones_like(sdf) if uncertainty is None else uncertainty
    return volumes_from_arrays(sdf, unc, scene.bound, voxel)
