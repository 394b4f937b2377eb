"""Small closed box meshes for planner tests and benchmarks (no dependency on the scene generator).

A room is an inward-facing box shell (seen from inside) with closed furniture boxes; a
"chamber" is a hollow box (outer box plus an inward-facing inner box) whose inside is free
space walled off from the room.
"""

from __future__ import annotations

import numpy as np

_BOX_FACES = np.array(
    [
        [0, 2, 1],
        [0, 3, 2],
        [4, 5, 6],
        [4, 6, 7],
        [0, 1, 5],
        [0, 5, 4],
        [1, 2, 6],
        [1, 6, 5],
        [2, 3, 7],
        [2, 7, 6],
        [3, 0, 4],
        [3, 4, 7],
    ],
    np.int32,
)


def box(lo, hi, inward: bool = False):
    """A closed axis-aligned box. lo, hi: (3,) -> vertices (8, 3) float32, faces (12, 3) int32
    (outward normals, or inward with ``inward``)."""
    lo, hi = np.asarray(lo, np.float32), np.asarray(hi, np.float32)
    if lo.shape != (3,) or hi.shape != (3,) or np.any(hi <= lo):
        raise ValueError(f"box: need lo < hi on every axis, got lo={lo.tolist()} hi={hi.tolist()}")
    corners = np.array([[lo[0], lo[1], lo[2]], [hi[0], lo[1], lo[2]], [hi[0], hi[1], lo[2]], [lo[0], hi[1], lo[2]]], np.float32)
    vertices = np.concatenate([corners, corners + np.array([0, 0, hi[2] - lo[2]], np.float32)], axis=0)
    faces = _BOX_FACES[:, ::-1].copy() if inward else _BOX_FACES.copy()
    return vertices, faces


def merge(parts):
    """Concatenate meshes [(vertices, faces), ...] -> vertices (V, 3), faces (F, 3)."""
    vertices, faces, offset = [], [], 0
    for v, f in parts:
        vertices.append(v)
        faces.append(f + offset)
        offset += len(v)
    return np.concatenate(vertices, axis=0), np.concatenate(faces, axis=0).astype(np.int32)


def box_room(size=(7.0, 4.0, 3.0), furniture=(), chambers=(), margin: float = 0.1):
    """A room [0, size] with furniture boxes [(lo, hi), ...] and hollow chambers
    [(lo, hi, wall), ...]. -> vertices (V, 3), faces (F, 3), bound (3, 2) (room box + margin)."""
    size = np.asarray(size, np.float32)
    parts = [box(np.zeros(3), size, inward=True)]
    parts += [box(lo, hi) for lo, hi in furniture]
    for lo, hi, wall in chambers:
        lo, hi = np.asarray(lo, np.float32), np.asarray(hi, np.float32)
        parts += [box(lo, hi), box(lo + wall, hi - wall, inward=True)]
    vertices, faces = merge(parts)
    bound = np.stack([np.full(3, -margin), size + margin], axis=1).astype(np.float32)
    return vertices, faces, bound


def office_like_room():
    """A furnished 4.8 x 5.5 x 3.4 m room (office0-size bound 49 x 56 x 35 at 0.1 m) for benchmarks."""
    furniture = [
        ((0.5, 0.5, 0.0), (2.0, 1.3, 0.75)),  # desk
        ((3.0, 3.5, 0.0), (4.3, 5.0, 0.9)),  # sofa
        ((0.0, 3.0, 0.0), (0.4, 5.0, 2.0)),  # shelf
        ((2.2, 2.0, 0.0), (2.7, 2.5, 1.1)),  # cabinet
        ((3.5, 0.6, 0.0), (4.1, 1.2, 0.45)),  # box
    ]
    v, f, _ = box_room(size=(4.6, 5.3, 3.2), furniture=furniture)
    bound = np.array([[-0.1, 4.7], [-0.1, 5.4], [-0.1, 3.3]], np.float32)
    return v, f, bound
