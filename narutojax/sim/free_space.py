"""Free space and egress from ground truth: points an agent can stand at, for any mesh.

One predicate serves the start sampler, the egress guard and the planner (SPEC section 8):
``escape_share(sensor, point)``, the share of a coarse panorama's rays within ``band_deg`` of the
horizon that return nothing. A horizontal band, so an open ceiling or a hole in the floor alone
does not make a point "outside"; in the gap between a wall and the bound, or beyond an open side,
most horizontal rays escape.

- A free start: at least ``clearance`` from every face, inside the bound, and ``escape_share``
  at most ``1 - min_hit_ratio``.
- The egress guard (``egress_ok``): a move may not end where ``escape_share`` exceeds
  ``max_escape`` or outside the bound (the paper's "leaving the building" check on open scans).
"""

from __future__ import annotations

import numpy as np

from narutojax.geometry import equirect_directions


def band_directions(band_deg: float = 30.0, width: int = 24, height: int = 12) -> np.ndarray:
    """Unit directions of a ``width`` x ``height`` panorama whose elevation is within ``band_deg``
    of the horizon (band_deg >= 90: the whole sphere). -> (N, 3) float32."""
    dirs = equirect_directions(width, height)
    elevation = np.degrees(np.arcsin(np.clip(dirs[:, 2], -1.0, 1.0)))
    keep = np.abs(elevation) <= band_deg + 1e-6
    if not np.any(keep):
        raise ValueError(f"band_deg={band_deg} leaves no panorama row (height {height})")
    return dirs[keep]


def escape_share(sensor, point, band_deg: float = 30.0, width: int = 24, height: int = 12) -> float:
    """Share of the horizontal band's rays from ``point`` (3,) that hit nothing within the sensor's range."""
    hits = sensor.cast(np.asarray(point, np.float64), band_directions(band_deg, width, height), with_color=False)
    return float(np.mean(hits.depth <= 0))


def inside_bound(bound, point) -> bool:
    """Whether ``point`` (3,) lies inside ``bound`` (3, 2) (closed box)."""
    bound = np.asarray(bound, np.float64)
    point = np.asarray(point, np.float64)
    return bool(np.all(point >= bound[:, 0]) and np.all(point <= bound[:, 1]))


def egress_ok(sensor, point, max_escape: float, band_deg: float = 30.0) -> bool:
    """The egress guard: ``point`` (3,) is inside the scene bound and at most ``max_escape`` of its
    horizontal band's rays escape (``max_escape`` >= 1: only the bound is checked)."""
    if not inside_bound(sensor.scene.bound, point):
        return False
    return max_escape >= 1.0 or escape_share(sensor, point, band_deg) <= max_escape


def is_enclosed(sensor, point, min_hit_ratio: float = 0.95, width: int = 24, height: int = 12, band_deg: float = 90.0) -> bool:
    """Whether at least ``min_hit_ratio`` of a coarse panorama's rays from ``point`` (3,) hit
    (``band_deg`` < 90: only rays within that elevation of the horizon count)."""
    return escape_share(sensor, point, band_deg, width, height) <= 1.0 - min_hit_ratio + 1e-9


def sample_free_points(sensor, n: int, seed: int, clearance: float = 0.3, min_hit_ratio: float = 0.95, max_tries: int = 20000, band_deg: float = 90.0) -> np.ndarray:
    """``n`` seeded free points inside the scene bound. -> (n, 3) float32.

    A candidate is free at ``clearance`` from every face and enclosed (``is_enclosed`` with
    ``min_hit_ratio`` over the rays within ``band_deg`` of the horizon). Raises ValueError when fewer
    than ``n`` are found in ``max_tries`` candidates, saying what to change.
    """
    rng = np.random.default_rng(seed)
    bound = np.asarray(sensor.scene.bound, np.float64)
    found: list[np.ndarray] = []
    tries = clear = 0
    while len(found) < n and tries < max_tries:
        batch = rng.uniform(bound[:, 0], bound[:, 1], (256, 3))
        tries += len(batch)
        dist = sensor.distance_to_surface(batch, clearance)
        for point in batch[dist > clearance]:
            clear += 1
            if is_enclosed(sensor, point, min_hit_ratio, band_deg=band_deg):
                found.append(point)
                if len(found) == n:
                    break
    if len(found) < n:
        band = "all" if band_deg >= 90 else f"within {band_deg:g} deg of the horizon"
        raise ValueError(
            f"{sensor.scene.name}: found only {len(found)} of {n} free points with {clearance} m clearance in {tries} candidates "
            f"({clear} were clear of geometry, but fewer than {min_hit_ratio:.0%} of their panorama rays ({band}) hit the scene). "
            "Give a start pose (--start x,y,z[,yaw] or loop.start), lower loop.start_hit_ratio for an open scan, "
            "or check scene.unit_scale / scene.up_axis / scene.bound."
        )
    return np.asarray(found, np.float32)
