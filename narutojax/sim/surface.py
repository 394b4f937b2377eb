"""Exact point-to-triangle queries on the ground-truth mesh (numpy, host side).

Used to find which face a MuJoCo ray hit (MuJoCo reports the distance, not the face), for the
barycentric colour lookup, and for the sphere-sweep collision query ``segment_free``.
"""

from __future__ import annotations

import numpy as np


def closest_point_on_triangles(points: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest point on each triangle (Ericson, Real-Time Collision Detection 5.1.5), vectorised.

    points: (N, 3); triangles: (N, 3, 3) (one triangle per point, broadcast beforehand)
    -> (barycentric (N, 3) weights of the closest point, squared distance (N,)).
    """
    p = points.astype(np.float64)
    a, b, c = (triangles[:, i].astype(np.float64) for i in range(3))
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2

    n = len(p)
    bary = np.zeros((n, 3))
    done = np.zeros(n, bool)

    def assign(mask, w):
        nonlocal done
        m = mask & ~done
        bary[m] = w[m] if w.ndim == 2 else w
        done |= m

    ones, zeros = np.ones(n), np.zeros(n)
    assign((d1 <= 0) & (d2 <= 0), np.stack([ones, zeros, zeros], 1))
    assign((d3 >= 0) & (d4 <= d3), np.stack([zeros, ones, zeros], 1))
    assign((d6 >= 0) & (d5 <= d6), np.stack([zeros, zeros, ones], 1))
    with np.errstate(divide="ignore", invalid="ignore"):
        v = np.nan_to_num(d1 / (d1 - d3))
        assign((vc <= 0) & (d1 >= 0) & (d3 <= 0), np.stack([1 - v, v, zeros], 1))
        w = np.nan_to_num(d2 / (d2 - d6))
        assign((vb <= 0) & (d2 >= 0) & (d6 <= 0), np.stack([1 - w, zeros, w], 1))
        w = np.nan_to_num((d4 - d3) / ((d4 - d3) + (d5 - d6)))
        assign((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0), np.stack([zeros, 1 - w, w], 1))
        denom = va + vb + vc
        denom = np.where(np.abs(denom) < 1e-30, 1e-30, denom)
        v, w = vb / denom, vc / denom
        assign(np.ones(n, bool), np.stack([1 - v - w, v, w], 1))
    closest = bary[:, 0:1] * a + bary[:, 1:2] * b + bary[:, 2:3] * c
    return bary, np.sum((closest - p) ** 2, axis=1)


class FaceLocator:
    """Finds the mesh face on which (or nearest to which) a surface point lies.

    A uniform grid of cells maps each cell to the faces whose (slightly grown) box overlaps it,
    stored as one sorted array of (cell key, face) pairs; a query looks up its cell's faces.
    vertices: (V, 3), faces: (F, 3); cell: cell size in metres (None: from the edge lengths).
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, cell: float | None = None, tol: float = 1e-4):
        self.triangles = vertices[faces].astype(np.float64)
        self.face_min = self.triangles.min(axis=1)
        self.face_max = self.triangles.max(axis=1)
        self._origin, self._dual_u, self._dual_v, self._normal = _dual_bases(self.triangles)
        if cell is None:
            edges = np.linalg.norm(self.triangles - np.roll(self.triangles, 1, axis=1), axis=2).max(axis=1)
            cell = float(np.clip(0.35 * np.median(edges), 0.01, 0.25))
        self.cell = cell
        self.tol = tol
        self.grid_origin = self.face_min.min(axis=0) - 2 * tol
        lo = np.floor((self.face_min - tol - self.grid_origin) / cell).astype(np.int64)
        hi = np.floor((self.face_max + tol - self.grid_origin) / cell).astype(np.int64)
        self.dims = hi.max(axis=0) + 1
        keys, owners = [], []
        extent = hi - lo + 1
        for ext in np.unique(extent, axis=0):
            sel = np.nonzero(np.all(extent == ext, axis=1))[0]
            offs = np.stack(np.meshgrid(*(np.arange(e) for e in ext), indexing="ij"), axis=-1).reshape(-1, 3)
            cells = lo[sel][:, None, :] + offs[None]
            keys.append(self._key(cells.reshape(-1, 3)))
            owners.append(np.repeat(sel, len(offs)))
        keys, owners = np.concatenate(keys), np.concatenate(owners)
        order = np.argsort(keys, kind="stable")
        self.keys, self.owner = keys[order], owners[order].astype(np.int64)

    def _key(self, cells: np.ndarray) -> np.ndarray:
        return (cells[:, 0] * self.dims[1] + cells[:, 1]) * self.dims[2] + cells[:, 2]

    def _cell_ranges(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cells = np.floor((points - self.grid_origin) / self.cell).astype(np.int64)
        outside = np.any((cells < 0) | (cells >= self.dims), axis=1)
        key = self._key(np.clip(cells, 0, self.dims - 1))
        start = np.searchsorted(self.keys, key, "left")
        stop = np.searchsorted(self.keys, key, "right")
        stop = np.where(outside, start, stop)
        return start, stop - start

    def locate(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """points: (N, 3) on or near the surface -> face id (N,) int32, barycentric (N, 3),
        distance to that face (N,) (inf where the point's cell holds no face).

        Among the faces of the point's cell: the one whose plane is nearest and that contains the
        point's projection (dual-basis barycentrics, ``tol`` slack); points with no such face get
        the face at the exact smallest distance among the cell's faces.
        """
        points = np.asarray(points, np.float64).reshape(-1, 3)
        n = len(points)
        start, count = self._cell_ranges(points)
        best_face = np.full(n, -1, np.int64)
        best_score = np.full(n, np.inf)
        best_u, best_v = np.zeros(n), np.zeros(n)
        tol = self.tol
        for j in range(int(count.max()) if n else 0):
            act = np.nonzero(count > j)[0]
            face = self.owner[start[act] + j]
            rel = points[act] - self._origin[face]
            u = np.einsum("nc,nc->n", rel, self._dual_u[face])
            v = np.einsum("nc,nc->n", rel, self._dual_v[face])
            plane = np.abs(np.einsum("nc,nc->n", rel, self._normal[face]))
            inside = (u >= -tol) & (v >= -tol) & (u + v <= 1 + tol)
            better = inside & (plane < best_score[act])
            idx = act[better]
            best_face[idx], best_score[idx], best_u[idx], best_v[idx] = face[better], plane[better], u[better], v[better]
        ub, vb = np.clip(best_u, 0, 1), np.clip(best_v, 0, 1)
        scale = np.maximum(ub + vb, 1.0)
        ub, vb = ub / scale, vb / scale
        bary = np.stack([1 - ub - vb, ub, vb], axis=1)
        dist = best_score.copy()
        miss = np.nonzero(~np.isfinite(best_score) & (count > 0))[0]
        for j in range(int(count[miss].max()) if len(miss) else 0):
            act = miss[count[miss] > j]
            face = self.owner[start[act] + j]
            b2, d2 = closest_point_on_triangles(points[act], self.triangles[face])
            d = np.sqrt(d2)
            better = d < dist[act]
            idx = act[better]
            best_face[idx], dist[idx], bary[idx] = face[better], d[better], b2[better]
        return best_face.astype(np.int32), bary.astype(np.float32), dist.astype(np.float32)

    def min_distance(self, points: np.ndarray, radius: float) -> np.ndarray:
        """Exact distance from each point to the mesh, for points within ``radius`` of it.

        points: (N, 3) -> (N,) distance, ``inf`` where no face is within ``radius``.
        Candidates are faces whose box, grown by ``radius``, holds the points' box.
        """
        lo, hi = points.min(axis=0) - radius, points.max(axis=0) + radius
        near = np.nonzero(np.all(self.face_max >= lo, axis=1) & np.all(self.face_min <= hi, axis=1))[0]
        out = np.full(len(points), np.inf)
        if len(near) == 0:
            return out
        for start in range(0, len(near), 2048):
            tri = self.triangles[near[start : start + 2048]]
            m = len(tri)
            _, d2 = closest_point_on_triangles(np.repeat(points, m, axis=0), np.tile(tri, (len(points), 1, 1)))
            out = np.minimum(out, np.sqrt(d2.reshape(len(points), m).min(axis=1)))
        return out


def _dual_bases(triangles: np.ndarray):
    """Per face: corner a, dual vectors (du, dv) with dot(p - a, du), dot(p - a, dv) the
    barycentric weights of corners b and c of p's projection, and the unit normal. -> 4 x (F, 3)."""
    a = triangles[:, 0]
    e1, e2 = triangles[:, 1] - a, triangles[:, 2] - a
    g11, g12, g22 = (np.einsum("ij,ij->i", x, y) for x, y in ((e1, e1), (e1, e2), (e2, e2)))
    det = g11 * g22 - g12 * g12
    det = np.where(np.abs(det) < 1e-20, np.inf, det)  # degenerate faces never contain a point
    du = (g22[:, None] * e1 - g12[:, None] * e2) / det[:, None]
    dv = (g11[:, None] * e2 - g12[:, None] * e1) / det[:, None]
    normal = np.cross(e1, e2)
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-30)
    return a, du, dv, normal
