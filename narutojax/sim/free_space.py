"""Free-space sampling from ground truth: points an agent can stand at, for any mesh.

A point is free when it is at least ``clearance`` from every face and enclosed: nearly every ray
of a coarse panorama hits the scene (outside a closed room, or in the gap between a wall and the
bound, most rays escape).
"""

from __future__ import annotations

import numpy as np

from narutojax.geometry import equirect_directions


def is_enclosed(sensor, point, min_hit_ratio: float = 0.95, width: int = 24, height: int = 12) -> bool:
    """Whether at least ``min_hit_ratio`` of a coarse panorama's rays from ``point`` (3,) hit."""
    hits = sensor.cast(np.asarray(point, np.float64), equirect_directions(width, height), with_color=False)
    return float(np.mean(hits.depth > 0)) >= min_hit_ratio


def sample_free_points(sensor, n: int, seed: int, clearance: float = 0.3, min_hit_ratio: float = 0.95, max_tries: int = 20000) -> np.ndarray:
    """``n`` seeded free points inside the scene bound. -> (n, 3) float32.

    Raises ValueError when fewer than ``n`` are found in ``max_tries`` candidates (a scene with
    no free space of that clearance).
    """
    rng = np.random.default_rng(seed)
    bound = np.asarray(sensor.scene.bound, np.float64)
    found: list[np.ndarray] = []
    tries = 0
    while len(found) < n and tries < max_tries:
        batch = rng.uniform(bound[:, 0], bound[:, 1], (256, 3))
        tries += len(batch)
        dist = sensor.distance_to_surface(batch, clearance)
        for point in batch[dist > clearance]:
            if is_enclosed(sensor, point, min_hit_ratio):
                found.append(point)
                if len(found) == n:
                    break
    if len(found) < n:
        raise ValueError(f"{sensor.scene.name}: found only {len(found)} of {n} free points with {clearance} m clearance")
    return np.asarray(found, np.float32)
