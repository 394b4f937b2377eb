"""A plain numpy Moller-Trumbore ray-triangle reference for the simulator tests."""

import numpy as np


def reference_depth(origins: np.ndarray, directions: np.ndarray, triangles: np.ndarray, chunk: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Nearest hit of each ray against every triangle (two-sided), in units of the direction.

    origins, directions: (N, 3); triangles: (F, 3, 3) -> t (N,) (0 on a miss), face (N,) (-1 on a miss).
    """
    tri = triangles.astype(np.float64)
    a, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    t_out = np.zeros(len(origins))
    f_out = np.full(len(origins), -1)
    for start in range(0, len(origins), chunk):
        o = origins[start : start + chunk, None, :].astype(np.float64)
        d = directions[start : start + chunk, None, :].astype(np.float64)
        p = np.cross(d, e2[None])
        det = np.einsum("rfc,fc->rf", p, e1)
        ok = np.abs(det) > 1e-12
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        s = o - a[None]
        u = np.einsum("rfc,rfc->rf", s, p) * inv
        q = np.cross(s, e1[None])
        v = np.einsum("rfc,rfc->rf", np.broadcast_to(d, q.shape), q) * inv
        t = np.einsum("fc,rfc->rf", e2, q) * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9)
        t = np.where(hit, t, np.inf)
        best = np.argmin(t, axis=1)
        tb = t[np.arange(len(t)), best]
        t_out[start : start + chunk] = np.where(np.isfinite(tb), tb, 0.0)
        f_out[start : start + chunk] = np.where(np.isfinite(tb), best, -1)
    return t_out, f_out
