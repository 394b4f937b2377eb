"""Ground-truth signed distance of a triangle mesh (host side: numpy, scipy, one jitted kernel).

Distance: exact point-triangle closest distance (Ericson, Real-Time Collision Detection 5.1.5),
evaluated in float32 by a jitted kernel. Candidate triangles come from a KD-tree over the
centroids of the mesh subdivided so that no edge is longer than ``max_edge`` (the surface is
unchanged); R is the largest centroid-to-corner radius. A query first takes its 8 nearest
centroids (best = the smallest exact distance to their triangles). No other triangle can be
closer than the 8th centroid distance minus R; where that bound does not settle the answer, every
triangle whose centroid lies within min(best, exact_band) + R is checked. So the distance is
EXACT wherever it is below ``exact_band`` (0.5 m); beyond, the value is an upper bound that is
itself >= exact_band (almost always exact too). The planner's thresholds (5 and 8 cm, the
trilinear cells around them) read values well inside the band. The procedural apartment's
0.1 m volume (120 x 87 x 31 voxels, 183k triangles) takes about 10-15 s on 2 busy cores.

Sign: ray parity: a point is POSITIVE when a ray from it crosses the mesh an odd number of times.
A scene is a closed surface around the free space (a room shell seen from inside, the procedural
scenes' visible-surface mesh) plus closed furniture, so the room's free space has odd parity;
inside furniture, walls and outside the building are negative. Arbitrary points use a fixed
generic ray direction (not axis aligned, so that rays miss the edges of axis-aligned scenes);
lattice volumes share one +x ray per lattice row, offset by a few 1e-4 m in y and z.
"""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import trimesh
from scipy.spatial import cKDTree

from narutojax.planning.volumes import Volumes, grid_shape, volumes_from_arrays, voxel_centres
from narutojax.sim.surface import closest_point_on_triangles

_RAY_ROTATION_ANGLES = (0.3179, 0.2113, 0.4271)  # radians about x, y, z: a generic ray direction
_ROW_OFFSET = (1.377e-4, 2.719e-4)  # metres in y, z: lattice-row rays miss the edges of axis-aligned meshes


def point_triangle_distance(p, a, b, c):
    """Exact Euclidean distance from points to triangles. (N, 3) x 4 -> (N,) float64."""
    _, squared = closest_point_on_triangles(np.asarray(p, np.float64), np.stack([a, b, c], axis=1))
    return np.sqrt(squared)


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
def _pair_distances(points, triangles, ids):
    """points: (n, 3), triangles: (T, 3, 3), ids: (n,) -> (n,) distance of each point to its triangle."""
    return jax.vmap(point_triangle_distance_jax)(points, triangles[ids])


def _rotation() -> np.ndarray:
    ax, ay, az = _RAY_ROTATION_ANGLES
    rx = np.array([[1, 0, 0], [0, np.cos(ax), -np.sin(ax)], [0, np.sin(ax), np.cos(ax)]])
    ry = np.array([[np.cos(ay), 0, np.sin(ay)], [0, 1, 0], [-np.sin(ay), 0, np.cos(ay)]])
    rz = np.array([[np.cos(az), -np.sin(az), 0], [np.sin(az), np.cos(az), 0], [0, 0, 1]])
    return rz @ ry @ rx


class MeshDistance:
    """Unsigned distance queries against one triangle mesh (a KD-tree over subdivided triangles).

    vertices: (V, 3), faces: (F, 3); max_edge: subdivision edge length for the distance
    candidates (metres); exact_band: the distance is certified exact below this (metres), an upper
    bound beyond it. Also the evaluation's exact point-to-mesh distances (``eval.metrics``).
    """

    def __init__(self, vertices, faces, max_edge: float = 1.0, exact_band: float = 0.5):
        vertices = np.asarray(vertices, np.float64)
        faces = np.asarray(faces, np.int64)
        if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
            raise ValueError(f"{type(self).__name__}: need vertices (V, 3) and faces (F, 3) with F > 0, got {vertices.shape} and {faces.shape}")
        if faces.min() < 0 or faces.max() >= len(vertices):
            raise ValueError(f"{type(self).__name__}: face indices out of range [0, {len(vertices)})")
        self.triangles = vertices[faces]  # (F, 3, 3)
        self.exact_band = float(exact_band)
        self._init_distance(vertices, faces, max_edge)

    # ------------------------------------------------------------------ distance

    def _init_distance(self, vertices, faces, max_edge):
        sub_v, sub_f = trimesh.remesh.subdivide_to_size(vertices, faces, max_edge=max_edge, max_iter=20)
        tris = np.asarray(sub_v, np.float64)[np.asarray(sub_f)]
        self._sub = tris
        self._sub_jax = jnp.asarray(tris, jnp.float32)
        centroids = tris.mean(axis=1)
        self._radius = float(np.max(np.linalg.norm(tris - centroids[:, None, :], axis=2)))
        self._tree = cKDTree(centroids)

    def distance(self, points, k: int = 8, chunk: int = 65536) -> np.ndarray:
        """Unsigned distance to the mesh (float32 arithmetic). points: (N, 3) -> (N,) float64.

        Exact wherever the distance is below ``exact_band``; beyond it, an upper bound of the
        exact value that is itself >= exact_band (see the module doc)."""
        points = np.asarray(points, np.float64).reshape(-1, 3)
        out = np.empty(len(points))
        for start in range(0, len(points), chunk):
            out[start : start + chunk] = self._distance_chunk(points[start : start + chunk], k)
        return out

    def _distance_chunk(self, points, k):
        k = min(k, len(self._sub))
        dc, ic = self._tree.query(points, k=k)
        dc, ic = dc.reshape(len(points), k), ic.reshape(len(points), k)
        best = self._candidates_min(points, ic)
        # no triangle outside the k candidates is closer than the k-th centroid distance minus R
        need = dc[:, -1] - self._radius < np.minimum(best, self.exact_band)
        if np.any(need):
            # every triangle that can be closer than min(best, band) has its centroid within that + R
            pts = points[need]
            balls = self._tree.query_ball_point(pts, np.minimum(best[need], self.exact_band) + self._radius, return_sorted=False)
            lengths = np.fromiter((len(b) for b in balls), np.int64, len(balls))
            ids = np.fromiter(itertools.chain.from_iterable(balls), np.int64, int(lengths.sum()))  # one pass, not an array a point
            owner = np.repeat(np.arange(len(pts)), lengths)
            d = self._pairs_distance(pts[owner], ids)
            refined = np.full(len(pts), np.inf)
            np.minimum.at(refined, owner, d)
            best[need] = np.minimum(best[need], refined)
        return best

    def _candidates_min(self, points, ids) -> np.ndarray:
        """Min exact distance over each row of candidate triangle ids. points: (n, 3), ids: (n, k) -> (n,)."""
        k = ids.shape[1]
        return self._pairs_distance(np.repeat(points, k, axis=0), ids.reshape(-1)).reshape(len(points), k).min(axis=1)

    def _pairs_distance(self, points, ids) -> np.ndarray:
        """Exact distance of points[i] to triangle ids[i], in padded jax calls of two fixed sizes (two compiles)."""
        block = 1 << 14 if len(points) <= 1 << 14 else 1 << 18
        out = np.empty(len(points))
        for start in range(0, len(points), block):
            p, i = points[start : start + block], ids[start : start + block]
            n = len(p)
            if n < block:
                p = np.concatenate([p, np.zeros((block - n, 3))])
                i = np.concatenate([i, np.zeros(block - n, np.int64)])
            d = _pair_distances(jnp.asarray(p, jnp.float32), self._sub_jax, jnp.asarray(i, jnp.int32))
            out[start : start + n] = np.asarray(d)[:n]
        return out

class MeshSDF(MeshDistance):
    """Signed distance queries against one triangle mesh (precomputed search structures).

    vertices: (V, 3), faces: (F, 3); max_edge: subdivision edge length for the distance
    candidates (metres); cell: bucket size (metres) of the parity ray test (None: twice the median triangle size); exact_band: the
    distance is certified exact below this (metres), an upper bound beyond it.
    """

    def __init__(self, vertices, faces, max_edge: float = 1.0, cell: float | None = None, exact_band: float = 0.5):
        super().__init__(vertices, faces, max_edge=max_edge, exact_band=exact_band)
        if cell is None:  # bucket about two triangles wide
            edges = np.linalg.norm(self.triangles - np.roll(self.triangles, 1, axis=1), axis=2).max(axis=1)
            cell = float(np.clip(2.0 * np.median(edges), 0.05, 0.5))
        self._init_parity(cell)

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

    def odd_parity_lattice(self, bound, voxel: float) -> np.ndarray:
        """``odd_parity`` at every voxel centre of a bound, one ray per lattice row. -> (X, Y, Z) bool.

        The points of a row (same y, z) share a ray along +x, offset by a few 1e-4 m in y and z so
        that it does not run through the edges of axis-aligned meshes; the sign of points that
        close to a surface is immaterial (|SDF| < 1 mm)."""
        shape = grid_shape(bound, voxel)
        b = np.asarray(bound, np.float64)
        xs, ys, zs = (b[a, 0] + voxel * np.arange(n) for a, n in enumerate(shape))
        oy, oz = b[1, 0] + _ROW_OFFSET[0], b[2, 0] + _ROW_OFFSET[1]
        tri = self.triangles
        y, z = tri[:, :, 1], tri[:, :, 2]
        area2 = (y[:, 1] - y[:, 0]) * (z[:, 2] - z[:, 0]) - (y[:, 2] - y[:, 0]) * (z[:, 1] - z[:, 0])
        keep = np.abs(area2) > 1e-14
        tri, y, z, area2 = tri[keep], y[keep], z[keep], area2[keep]
        j0 = np.maximum(np.ceil((y.min(axis=1) - oy) / voxel), 0).astype(np.int64)
        j1 = np.minimum(np.floor((y.max(axis=1) - oy) / voxel), shape[1] - 1).astype(np.int64)
        k0 = np.maximum(np.ceil((z.min(axis=1) - oz) / voxel), 0).astype(np.int64)
        k1 = np.minimum(np.floor((z.max(axis=1) - oz) / voxel), shape[2] - 1).astype(np.int64)
        nj, nk = np.maximum(j1 - j0 + 1, 0), np.maximum(k1 - k0 + 1, 0)
        count = nj * nk
        tid = np.repeat(np.arange(len(tri)), count)
        local = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
        j = j0[tid] + local // np.maximum(nk[tid], 1)
        k = k0[tid] + local % np.maximum(nk[tid], 1)
        py, pz = oy + voxel * j, oz + voxel * k
        ty, tz = y[tid], z[tid]
        w0 = ((ty[:, 1] - py) * (tz[:, 2] - pz) - (ty[:, 2] - py) * (tz[:, 1] - pz)) / area2[tid]
        w1 = ((ty[:, 2] - py) * (tz[:, 0] - pz) - (ty[:, 0] - py) * (tz[:, 2] - pz)) / area2[tid]
        w2 = 1.0 - w0 - w1
        hit = (w0 > 0) & (w1 > 0) & (w2 > 0)
        x_hit = (w0 * tri[tid, 0, 0] + w1 * tri[tid, 1, 0] + w2 * tri[tid, 2, 0])[hit]
        row = (j * shape[2] + k)[hit]
        bins = np.searchsorted(xs, x_hit, side="left")  # the hit lies beyond the lattice points [0, bins)
        hist = np.zeros((shape[1] * shape[2], shape[0] + 1), np.int64)
        np.add.at(hist, (row, bins), 1)
        beyond = np.cumsum(hist[:, ::-1], axis=1)[:, ::-1][:, 1:]  # hits with x_hit > x_i, for each i
        return (beyond % 2).astype(bool).reshape(shape[1], shape[2], shape[0]).transpose(2, 0, 1)

    def sdf_lattice(self, bound, voxel: float) -> np.ndarray:
        """Signed distance at every voxel centre of a bound. -> (X, Y, Z) float64."""
        dist = self.distance(voxel_centres(bound, voxel).reshape(-1, 3)).reshape(grid_shape(bound, voxel))
        return np.where(self.odd_parity_lattice(bound, voxel), dist, -dist)


def gt_sdf_grid(vertices, faces, bound, voxel: float = 0.1) -> np.ndarray:
    """GT SDF (metres) at the voxel centres of a bound. -> (X, Y, Z) float32."""
    return MeshSDF(vertices, faces).sdf_lattice(bound, voxel).astype(np.float32)


def gt_volumes(scene, voxel: float = 0.1, uncertainty=None) -> Volumes:
    """Volumes of a Scene (``.vertices``, ``.faces``, ``.bound``) with its GT SDF; uncertainty
    (X, Y, Z) defaults to ones."""
    sdf = gt_sdf_grid(scene.vertices, scene.faces, scene.bound, voxel)
    unc = np.ones_like(sdf) if uncertainty is None else uncertainty
    return volumes_from_arrays(sdf, unc, scene.bound, voxel)
