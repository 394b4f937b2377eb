"""The visible surface of a union of axis-aligned boxes, as coloured quads.

Used by the procedural scene generator. Solid boxes (walls, slabs, furniture parts) may touch or
overlap; what is emitted is exactly the boundary between the solid union and the free region (a
given axis-aligned "interior" box minus the solids), each face cell oriented toward free space:
no bottoms of objects standing on something, no faces inside or against another box, nothing on
the outside of the interior box, no coplanar duplicates. Faces are cut into grid cells (about
``cell`` metres, aligned to the world grid) and cells that straddle another box's edge are split
along it, so coverage is decided exactly per cell.

All coordinates must be rounded to a common decimal grid (the generator rounds to 0.1 mm) so that
touching boxes share bit-identical coordinates.
"""

from __future__ import annotations

import numpy as np

PATTERN_CHECKER, PATTERN_VSTRIPES, PATTERN_HSTRIPES, PATTERN_NOISE = 0, 1, 2, 3
COORD_DECIMALS = 4  # layout coordinates are rounded to this many decimals (0.1 mm)

_TANGENTS = ((1, 2), (2, 0), (0, 1))  # (u, v) per normal axis, with e_u x e_v = e_axis
_EPS = 1e-5  # offset of the probe point in front of a face cell (coordinates differ by >= 1e-4)
_TOL = 1e-7  # equality tolerance between rounded coordinates


def _grid_lines(lo: float, hi: float, cell: float) -> np.ndarray:
    """Cut positions of [lo, hi]: lo, hi and the world-grid multiples of ``cell`` not within cell/3 of an end."""
    k = np.arange(np.ceil(lo / cell), np.floor(hi / cell) + 1)
    inner = np.round(k * cell, COORD_DECIMALS)
    inner = inner[(inner > lo + cell / 3) & (inner < hi - cell / 3)]
    return np.concatenate([[lo], inner, [hi]])


def _intervals(rows: np.ndarray, values: np.ndarray):
    """Per-row sorted unique cut values -> consecutive intervals: (row, start, end) arrays, sorted by row."""
    order = np.lexsort((values, rows))
    rows, values = rows[order], values[order]
    keep = np.ones(len(rows), bool)
    keep[1:] = (rows[1:] != rows[:-1]) | (values[1:] > values[:-1] + _TOL)
    rows, values = rows[keep], values[keep]
    same = rows[1:] == rows[:-1]
    return rows[:-1][same], values[:-1][same], values[1:][same]


def _split_cells(cells: np.ndarray, split: np.ndarray, edges_u: tuple, edges_v: tuple) -> np.ndarray:
    """Split the cells with any True in split (N, C) along the hider edges strictly inside them.

    cells: (N, 4) [u0, u1, v0, v1]; edges_u, edges_v: (lo (C,), hi (C,)) hider extents. Returns (M, 4).
    """
    rows = np.flatnonzero(split.any(axis=1))
    sub = split[rows]
    r_idx, c_idx = np.nonzero(sub)
    pieces_u, pieces_v = [], []
    for k, edges in ((0, edges_u), (2, edges_v)):
        vals = np.concatenate([edges[0][c_idx], edges[1][c_idx]])
        rr = np.concatenate([r_idx, r_idx])
        inside = (vals > cells[rows[rr], k] + _TOL) & (vals < cells[rows[rr], k + 1] - _TOL)
        all_rows = np.concatenate([np.arange(len(rows)), np.arange(len(rows)), rr[inside]])
        all_vals = np.concatenate([cells[rows, k], cells[rows, k + 1], vals[inside]])
        (pieces_u if k == 0 else pieces_v).append(_intervals(all_rows, all_vals))
    (ru, u0, u1), (rv, v0, v1) = pieces_u[0], pieces_v[0]
    nu, nv = np.bincount(ru, minlength=len(rows)), np.bincount(rv, minlength=len(rows))
    start_u, start_v = np.cumsum(nu) - nu, np.cumsum(nv) - nv
    counts = nu * nv
    owner = np.repeat(np.arange(len(rows)), counts)
    local = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    iu = start_u[owner] + local // nv[owner]
    iv = start_v[owner] + local % nv[owner]
    pieces = np.stack([u0[iu], u1[iu], v0[iv], v1[iv]], axis=1)
    return np.concatenate([cells[~split.any(axis=1)], pieces], axis=0)


def _face_cells(i, axis, sign, lo, hi, cell, free_lo, free_hi):
    """Visible cells of one face of box i: (K, 4) rows [u0, u1, v0, v1], and the plane coordinate."""
    q = hi[i, axis] if sign > 0 else lo[i, axis]
    probe = q + sign * _EPS
    if not (free_lo[axis] < probe < free_hi[axis]):
        return None, q
    u, v = _TANGENTS[axis]
    u0, u1 = max(lo[i, u], free_lo[u]), min(hi[i, u], free_hi[u])
    v0, v1 = max(lo[i, v], free_lo[v]), min(hi[i, v], free_hi[v])
    if u1 - u0 < _TOL or v1 - v0 < _TOL:
        return None, q
    near = (lo[:, axis] <= q + _TOL) & (hi[:, axis] >= q - _TOL)
    near &= (lo[:, u] < u1 - _TOL) & (hi[:, u] > u0 + _TOL) & (lo[:, v] < v1 - _TOL) & (hi[:, v] > v0 + _TOL)
    near[i] = False
    cand = np.flatnonzero(near)
    blocker = (lo[cand, axis] < probe) & (hi[cand, axis] > probe)
    coplanar = np.abs((hi if sign > 0 else lo)[cand, axis] - q) < _TOL
    hider = cand[blocker | (coplanar & (cand < i))]  # probe inside it, or a lower box owns the same face
    if len(hider) and np.any(
        (lo[hider, u] <= u0 + _TOL) & (hi[hider, u] >= u1 - _TOL) & (lo[hider, v] <= v0 + _TOL) & (hi[hider, v] >= v1 - _TOL)
    ):
        return None, q  # one box hides the whole face
    gu, gv = _grid_lines(u0, u1, cell[i]), _grid_lines(v0, v1, cell[i])
    cu0, cv0 = np.meshgrid(gu[:-1], gv[:-1], indexing="ij")
    cu1, cv1 = np.meshgrid(gu[1:], gv[1:], indexing="ij")
    cells = np.stack([cu0.ravel(), cu1.ravel(), cv0.ravel(), cv1.ravel()], axis=1)
    if len(hider):
        hl_u, hh_u, hl_v, hh_v = lo[hider, u], hi[hider, u], lo[hider, v], hi[hider, v]
        c = cells[:, :, None]
        overlap = (hl_u < c[:, 1] - _TOL) & (hh_u > c[:, 0] + _TOL) & (hl_v < c[:, 3] - _TOL) & (hh_v > c[:, 2] + _TOL)

        def inside(x, a, b):
            return (x > a + _TOL) & (x < b - _TOL)

        crosses = inside(hl_u, c[:, 0], c[:, 1]) | inside(hh_u, c[:, 0], c[:, 1])
        crosses |= inside(hl_v, c[:, 2], c[:, 3]) | inside(hh_v, c[:, 2], c[:, 3])
        split = overlap & crosses
        if split.any():
            cells = _split_cells(cells, split, (hl_u, hh_u), (hl_v, hh_v))
        mu = 0.5 * (cells[:, 0] + cells[:, 1])[:, None]
        mv = 0.5 * (cells[:, 2] + cells[:, 3])[:, None]
        hidden = ((hl_u < mu) & (hh_u > mu) & (hl_v < mv) & (hh_v > mv)).any(axis=1)
        cells = cells[~hidden]
    return (cells if len(cells) else None), q


def visible_quads(lo: np.ndarray, hi: np.ndarray, cell: np.ndarray, free_lo: np.ndarray, free_hi: np.ndarray):
    """Cells of the solid/free boundary of a union of boxes.

    lo, hi: (B, 3) float64 box corners; cell: (B,) grid size per box; free_lo, free_hi: (3,) the
    interior box (free space is its inside minus all boxes).
    Returns corners (Q, 4, 3) float64, counter-clockwise seen from the free side, and
    box_index (Q,) int64 the box each quad belongs to. Order is deterministic (box, axis, side).
    """
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    quads, owners = [], []
    for i in range(len(lo)):
        for axis in range(3):
            for sign in (-1, 1):
                cells, q = _face_cells(i, axis, sign, lo, hi, cell, free_lo, free_hi)
                if cells is None:
                    continue
                u, v = _TANGENTS[axis]
                corners = np.empty((len(cells), 4, 3))
                corners[:, :, axis] = q
                order = ((0, 2), (1, 2), (1, 3), (0, 3)) if sign > 0 else ((0, 2), (0, 3), (1, 3), (1, 2))
                for k, (cu, cv) in enumerate(order):
                    corners[:, k, u] = cells[:, cu]
                    corners[:, k, v] = cells[:, cv]
                quads.append(corners)
                owners.append(np.full(len(cells), i, np.int64))
    return np.concatenate(quads, axis=0), np.concatenate(owners)


def _hash_unit(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray, seed: int) -> np.ndarray:
    """Deterministic pseudo-random value in [0, 1) per integer lattice point (splitmix64 mixing)."""
    with np.errstate(over="ignore"):
        h = ix.astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15)
        h ^= iy.astype(np.uint64) * np.uint64(0xC2B2AE3D27D4EB4F)
        h ^= iz.astype(np.uint64) * np.uint64(0x165667B19E3779F9)
        h ^= np.uint64(seed & 0xFFFFFFFF) * np.uint64(0x27D4EB2F165667C5)
        h ^= h >> np.uint64(30)
        h *= np.uint64(0xBF58476D1CE4E5B9)
        h ^= h >> np.uint64(27)
        h *= np.uint64(0x94D049BB133111EB)
        h ^= h >> np.uint64(31)
    return (h >> np.uint64(11)).astype(np.float64) / float(2**53)


def value_noise(points: np.ndarray, seed: int) -> np.ndarray:
    """Smooth lattice value noise in [0, 1]. points: (N, 3) in lattice units -> (N,)."""
    base = np.floor(points)
    frac = points - base
    w = frac * frac * (3.0 - 2.0 * frac)
    base = base.astype(np.int64)
    total = np.zeros(len(points))
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                weight = (w[:, 0] if dx else 1 - w[:, 0]) * (w[:, 1] if dy else 1 - w[:, 1]) * (w[:, 2] if dz else 1 - w[:, 2])
                total += weight * _hash_unit(base[:, 0] + dx, base[:, 1] + dy, base[:, 2] + dz, seed)
    return total


def paint_quads(corners, box_index, pattern, color_a, color_b, scale, grain, seed: int) -> np.ndarray:
    """Per-vertex colours of quads from their boxes' materials.

    corners: (Q, 4, 3); box_index: (Q,); per box: pattern (B,) int (PATTERN_*), color_a/color_b
    (B, 3) in [0, 1], scale (B,) pattern period in metres, grain (B,) amplitude of the fine
    per-vertex brightness noise. The pattern is evaluated at each quad's centre (crisp cell
    colours: checker, vertical/horizontal stripes, or smooth noise blending a -> b); the grain
    varies per vertex. Returns (Q, 4, 3) float64 in [0, 1].
    """
    centre = corners.mean(axis=1)
    pat, s = pattern[box_index], scale[box_index]
    cell = np.floor(centre / s[:, None]).astype(np.int64)
    mix = np.zeros(len(corners))
    checker = (cell.sum(axis=1) % 2).astype(np.float64)
    vstripes = (np.floor((centre[:, 0] + centre[:, 1]) / s).astype(np.int64) % 2).astype(np.float64)
    hstripes = (cell[:, 2] % 2).astype(np.float64)
    smooth = value_noise(centre / s[:, None], seed + 1)
    mix = np.where(pat == PATTERN_CHECKER, checker, mix)
    mix = np.where(pat == PATTERN_VSTRIPES, vstripes, mix)
    mix = np.where(pat == PATTERN_HSTRIPES, hstripes, mix)
    mix = np.where(pat == PATTERN_NOISE, smooth, mix)
    base = color_a[box_index] * (1.0 - mix[:, None]) + color_b[box_index] * mix[:, None]
    fine = value_noise(corners.reshape(-1, 3) / 0.07, seed + 2).reshape(-1, 4) * 2.0 - 1.0
    shade = 1.0 + grain[box_index][:, None] * fine
    return np.clip(base[:, None, :] * shade[:, :, None], 0.0, 1.0)
