"""A plain numpy Moller-Trumbore ray-triangle reference for the simulator tests."""

import numpy as np


def reference_depth(origins: np.ndarray, directions: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest hit of each ray against every triangle (two-sided), in units of the direction.

    origins, directions: (N, 3); triangles: (F, 3, 3) -> t (N,) (0 on a miss), face (N,) (-1 on a miss).
    Moller-Trumbore, rearranged so that rays sharing an origin are one matrix product:
    det = -d.n, u = d.(e2 x s) / det, v = d.(s x e1) / det, t = e2.(s x e1) / det with s = o - a.
    """
    tri = triangles.astype(np.float64)
    a, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    normal = np.cross(e1, e2)
    origins = np.asarray(origins, np.float64)
    directions = np.asarray(directions, np.float64)
    t_out = np.zeros(len(origins))
    f_out = np.full(len(origins), -1)
    uniq, inverse = np.unique(origins, axis=0, return_inverse=True)
    for index, origin in enumerate(uniq):
        rows = np.nonzero(inverse.ravel() == index)[0]
        s = origin[None] - a
        w = np.cross(e2, s)
        q = np.cross(s, e1)
        tq = np.einsum("fc,fc->f", e2, q)
        for start in range(0, len(rows), 64):
            sel = rows[start : start + 64]
            d = directions[sel]
            det = -(d @ normal.T)
            ok = np.abs(det) > 1e-12
            inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
            u = (d @ w.T) * inv
            v = (d @ q.T) * inv
            t = tq[None] * inv
            hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9)
            t = np.where(hit, t, np.inf)
            best = np.argmin(t, axis=1)
            tb = t[np.arange(len(sel)), best]
            t_out[sel] = np.where(np.isfinite(tb), tb, 0.0)
            f_out[sel] = np.where(np.isfinite(tb), best, -1)
    return t_out, f_out

