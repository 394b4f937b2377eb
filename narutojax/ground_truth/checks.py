"""The run's ground-truth checks on the host (the simulator's scene, never the map): the start pose
(a user's, checked, or a seeded free point), executed poses outside the scene and GT collisions,
audited after the run independently of the guards that acted during it.
"""

from __future__ import annotations

import numpy as np

from narutojax import config as C
from narutojax import geometry


def start_pose(sensor, seed: int, loop_cfg: C.LoopConfig | None = None, agent_radius: float = 0.05) -> np.ndarray:
    """The run's start pose (4, 4): ``loop_cfg.start`` when given (checked), else a seeded random
    free point (``start_clearance`` from every face, ``start_hit_ratio`` of its horizontal panorama
    hitting) looking level in a seeded random yaw."""
    from narutojax.sim.free_space import sample_free_points

    loop_cfg = loop_cfg or C.LoopConfig()
    if loop_cfg.start:
        return given_start_pose(sensor, loop_cfg.start, agent_radius)
    point = sample_free_points(sensor, 1, seed=seed, clearance=loop_cfg.start_clearance, min_hit_ratio=loop_cfg.start_hit_ratio, band_deg=30.0)[0].astype(np.float64)
    yaw = np.random.default_rng(seed).uniform(-np.pi, np.pi)
    target = point + np.array([np.cos(yaw), np.sin(yaw), 0.0])
    return np.asarray(geometry.look_at(point, target), np.float32)


def given_start_pose(sensor, start, agent_radius: float) -> np.ndarray:
    """A user's start (x, y, z[, yaw_deg]) as a level pose (4, 4); a clear error names the value when
    it has the wrong length, lies outside the scene bound or within ``agent_radius`` of the mesh."""
    values = tuple(float(v) for v in start)
    if len(values) not in (3, 4) or not all(np.isfinite(values)):
        raise ValueError(f"loop.start / --start must be x,y,z or x,y,z,yaw_deg (finite numbers), got {start!r}")
    point = np.asarray(values[:3], np.float64)
    bound = np.asarray(sensor.scene.bound, np.float64)
    if np.any(point < bound[:, 0]) or np.any(point > bound[:, 1]):
        raise ValueError(f"loop.start / --start {list(values)}: the point lies outside the scene bound {bound.tolist()}")
    distance = float(sensor.distance_to_surface(point[None], agent_radius + 1e-3)[0])
    if distance <= agent_radius:
        raise ValueError(f"loop.start / --start {list(values)}: the point is {distance:.3f} m from the scene's surface, inside the agent radius {agent_radius} m")
    if backface_share(sensor, point) > 0.5:
        raise ValueError(f"loop.start / --start {list(values)}: the point lies inside geometry (most rays from it hit faces from behind)")
    yaw = np.radians(values[3]) if len(values) == 4 else 0.0
    target = point + np.array([np.cos(yaw), np.sin(yaw), 0.0])
    return np.asarray(geometry.look_at(point, target), np.float32)


def backface_share(sensor, point) -> float:
    """Share of a panorama's hits from ``point`` (3,) that meet a face from behind (its normal points
    away from the point): near 0 in free space of a consistently oriented mesh, near 1 inside a solid."""
    dirs = geometry.equirect_directions(24, 12).astype(np.float64)
    hits = sensor.cast(np.asarray(point, np.float64), dirs)
    hit = hits.face_id >= 0
    if not np.any(hit):
        return 0.0
    tri = np.asarray(sensor.scene.vertices, np.float64)[np.asarray(sensor.scene.faces)[hits.face_id[hit]]]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    return float(np.mean(np.einsum("ij,ij->i", normal, dirs[hit]) > 0))


def outside_poses(sensor, poses: np.ndarray) -> int:
    """Executed poses outside the scene, by a ground-truth check independent of the egress guard:
    outside the bound, or where most rays of a full panorama meet faces from behind (inside a
    solid, or outside a closed building). -> count."""
    bound = np.asarray(sensor.scene.bound, np.float64)
    count = 0
    for pose in np.asarray(poses, np.float64):
        p = pose[:3, 3]
        if np.any(p < bound[:, 0]) or np.any(p > bound[:, 1]) or backface_share(sensor, p) > 0.5:
            count += 1
    return count


def gt_collisions(sensor, poses: np.ndarray, radius: float) -> int:
    """Executed moves (between consecutive poses (T, 4, 4)) whose agent sphere entered the GT mesh,
    re-checked after the run with the simulator (refused moves never execute, so this audits it)."""
    centres = np.asarray(poses, np.float64)[:, :3, 3]
    moved = np.nonzero(np.linalg.norm(np.diff(centres, axis=0), axis=1) > 0)[0]
    return int(sum(not sensor.segment_free(centres[i], centres[i + 1], radius) for i in moved))
