"""A fair ground truth for loaded scans: the GT surface an agent could have observed (SPEC section 7).

A GT point counts when some viewpoint that an agent starting at the run's start could reach sees it
within the sensor's range (the mapper's ``far``):

1. the free lattice: points ``spacing`` apart inside the bound, farther than the agent radius from
   the mesh (exact point-triangle distances, ``planning.gt_sdf.MeshDistance``);
2. reachable: the 6-connected component of the free lattice that holds the free point nearest to
   the start (with spacing <= 2 x radius no edge between two free points can pass through a
   surface: every point of an edge lies within one radius of a free end);
3. viewpoints: ``n_viewpoints`` reachable lattice points, seeded; a GT point is observed from a
   viewpoint within ``far`` when the ray toward it meets no surface more than ``eps`` before it
   (any direction: an agent turns freely).

``observed_share_curve`` gives the share against the number of viewpoints (convergence).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

DEFAULT_VIEWPOINTS = 256  # |share(N) - share(4N)| <= 1 point on the procedural presets (tests/test_fair_gt.py)


@dataclass(frozen=True)
class FreeLattice:
    """points: (X, Y, Z, 3) lattice positions; free: (X, Y, Z) bool clear of the mesh;
    reachable: (X, Y, Z) bool connected to the start through free neighbours."""

    points: np.ndarray
    free: np.ndarray
    reachable: np.ndarray


def free_lattice(scene, start, spacing: float = 0.1, radius: float = 0.05) -> FreeLattice:
    """The free lattice of a Scene (``vertices``, ``faces``, ``bound``) and the part reachable from ``start`` (3,)."""
    from narutojax.ground_truth.distance import MeshDistance

    if not 0 < spacing <= 2 * radius + 1e-9:
        raise ValueError(f"fair GT: lattice spacing {spacing} m must be in (0, 2 x agent radius = {2 * radius} m], or edges could cross surfaces")
    bound = np.asarray(scene.bound, np.float64)
    axes = [np.arange(lo + spacing / 2, hi, spacing) for lo, hi in bound]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    distance = MeshDistance(np.asarray(scene.vertices), np.asarray(scene.faces)).distance(grid.reshape(-1, 3))
    free = (distance > radius).reshape(grid.shape[:3])
    labels, _ = ndimage.label(free)  # 6-connectivity
    d2 = np.where(free, np.sum((grid - np.asarray(start, np.float64)) ** 2, axis=-1), np.inf)
    nearest = np.unravel_index(int(np.argmin(d2)), free.shape)
    reachable = (labels == labels[nearest]) & free if np.isfinite(d2[nearest]) else np.zeros_like(free)
    return FreeLattice(points=grid, free=free, reachable=reachable)


def pick_viewpoints(lattice: FreeLattice, n: int, seed: int = 0) -> np.ndarray:
    """``n`` seeded reachable lattice points (all of them when fewer). -> (min(n, R), 3)."""
    pts = lattice.points[lattice.reachable]
    if len(pts) == 0:
        raise ValueError("fair GT: no free lattice point is reachable from the start (is the start inside the scene?)")
    order = np.random.default_rng(seed).permutation(len(pts))
    return pts[order[:n]]


def observed_by(sensor, gt_points: np.ndarray, viewpoints: np.ndarray, far: float, eps: float = 0.03) -> np.ndarray:
    """Which GT points (N, 3) some viewpoint (M, 3) sees within ``far`` metres. -> (N,) bool.

    Only points not yet seen are tested from each further viewpoint."""
    seen = np.zeros(len(gt_points), bool)
    for view in viewpoints:
        todo = np.nonzero(~seen)[0]
        if len(todo) == 0:
            break
        delta = gt_points[todo] - view
        dist = np.linalg.norm(delta, axis=1)
        near = (dist <= far) & (dist > 1e-6)
        if not np.any(near):
            continue
        idx, d = todo[near], dist[near]
        hit = sensor.cast(view, delta[near] / d[:, None], with_color=False).depth  # metres along unit rays, 0: miss
        seen[idx[(hit <= 0) | (hit >= d - eps)]] = True
    return seen


def observed_share_curve(sensor, gt_points: np.ndarray, viewpoints: np.ndarray, far: float, counts, eps: float = 0.03) -> list[tuple[int, float]]:
    """Share (%) of GT points observed by the first n viewpoints, for each n of ``counts``."""
    return [(int(n), 100.0 * float(np.mean(observed_by(sensor, gt_points, viewpoints[:n], far, eps)))) for n in counts]
