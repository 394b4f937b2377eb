"""Camera trajectories: TUM and 4x4 pose files, and built-in passive scans (orbit, lawn-mower).

TUM format: one line per pose, ``timestamp tx ty tz qx qy qz qw`` (camera-to-world, OpenCV
camera axes as everywhere in narutojax). A 4x4 file holds 16 numbers per pose (one pose per line
or four lines per pose).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from narutojax import geometry


def write_tum(path, poses: np.ndarray, timestamps: np.ndarray | None = None) -> None:
    """Write poses (T, 4, 4) as a TUM trajectory file (timestamps default to the step index)."""
    poses = np.asarray(poses, np.float64).reshape(-1, 4, 4)
    stamps = np.arange(len(poses), dtype=np.float64) if timestamps is None else np.asarray(timestamps, np.float64)
    quats = Rotation.from_matrix(poses[:, :3, :3]).as_quat()  # (x, y, z, w), vectorised on the host
    quats = np.where(quats[:, 3:] < 0, -quats, quats)  # w >= 0, as geometry.rotmat_to_quat
    lines = []
    for stamp, (x, y, z, w), t in zip(stamps, quats, poses[:, :3, 3]):
        lines.append(f"{stamp:.6f} {t[0]:.6f} {t[1]:.6f} {t[2]:.6f} {x:.8f} {y:.8f} {z:.8f} {w:.8f}")
    Path(path).write_text("\n".join(lines) + "\n")


def read_poses(path) -> np.ndarray:
    """Read a TUM (8 numbers per line) or 4x4 (16 numbers per pose) pose file -> (T, 4, 4) float32.

    Comment lines (``#``) are skipped; a malformed file gets an error naming it and the line.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"trajectory file {path} does not exist")
    rows = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        try:
            rows.append([float(v) for v in line.replace(",", " ").split()])
        except ValueError:
            raise ValueError(f"trajectory file {path}, line {number}: not numbers: {line[:60]!r}") from None
    if not rows:
        raise ValueError(f"trajectory file {path} holds no poses")
    widths = {len(r) for r in rows}
    if widths == {8}:
        data = np.asarray(rows)
        out = np.tile(np.eye(4), (len(data), 1, 1))
        out[:, :3, :3] = Rotation.from_quat(data[:, 4:8]).as_matrix()  # TUM's qx qy qz qw is scipy's order
        out[:, :3, 3] = data[:, 1:4]
    elif widths == {16}:
        out = np.asarray(rows).reshape(-1, 4, 4)
    elif widths == {4}:
        if len(rows) % 4:
            raise ValueError(f"trajectory file {path}: {len(rows)} rows of 4 numbers is not a whole number of 4x4 poses")
        out = np.asarray(rows).reshape(-1, 4, 4)
    else:
        raise ValueError(f"trajectory file {path}: expected TUM lines (8 numbers) or 4x4 poses (16 or 4 per line), got widths {sorted(widths)}")
    if not np.all(np.isfinite(out)):
        raise ValueError(f"trajectory file {path} has non-finite values")
    return out.astype(np.float32)


def _view_pose(xy, z: float, yaw: float, pitch: float) -> np.ndarray:
    """Camera-to-world (4, 4) at (x, y, z) looking along yaw (about +z from +x) and pitch (up > 0), radians."""
    eye = np.array([xy[0], xy[1], z])
    direction = np.array([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)])
    return np.asarray(geometry.look_at(eye, eye + direction))


def _free_height(sensor, xy: np.ndarray, z: float, clearance: float) -> float:
    """Lift ``z`` in 10 cm steps until the point is ``clearance`` from all geometry."""
    top = float(sensor.scene.bound[2, 1]) - 0.3
    while z < top and sensor.distance_to_surface(np.array([[xy[0], xy[1], z]]), clearance)[0] <= clearance:
        z += 0.1
    return z


def limit_motion(poses: np.ndarray, max_translation: float = 0.1, max_rotation_deg: float = 10.0) -> np.ndarray:
    """Follow target poses with the agent's motion limits (SPEC section 5: 10 cm, 10 deg a step).

    Frame 0 is the first target; each next frame moves from the previous frame toward its target
    by the largest fraction f <= 1 that keeps both limits (straight-line translation and SLERP
    rotation by the same f), so a scan too fast for the agent lags instead of jumping (and cuts
    its corners: positions keep less than the targets' clearance, in the room preset >= 13 cm).
    poses: (T, 4, 4) -> (T, 4, 4) float32.
    """
    targets = np.asarray(poses, np.float64)
    out = targets.copy()
    max_angle = np.radians(max_rotation_deg)
    for t in range(1, len(targets)):
        prev_rot, prev_pos = out[t - 1, :3, :3], out[t - 1, :3, 3]
        relative = Rotation.from_matrix(prev_rot.T @ targets[t, :3, :3]).as_rotvec()
        move = targets[t, :3, 3] - prev_pos
        angle, dist = float(np.linalg.norm(relative)), float(np.linalg.norm(move))
        # 1e-4 below the limits, so float32 storage cannot push a step over them
        f = min(1.0, (max_angle - 1e-4) / max(angle, 1e-12), (max_translation - 1e-4) / max(dist, 1e-12))
        out[t, :3, :3] = prev_rot @ Rotation.from_rotvec(f * relative).as_matrix()
        out[t, :3, 3] = prev_pos + f * move
    return out.astype(np.float32)


def _ellipse_length(radii: np.ndarray) -> float:
    a, b = float(radii[0]), float(radii[1])
    return float(np.pi * (3 * (a + b) - np.sqrt((3 * a + b) * (a + 3 * b))))  # Ramanujan


def orbit(sensor, n_frames: int, laps: float = 2.0, turns: float | None = None, clearance: float = 0.25, closed: bool = False) -> np.ndarray:
    """A passive scan the agent could fly: round an ellipse at 35 % of the bound's extents around
    its centre, the view turning about the vertical ``turns`` extra times over the scan and its
    pitch sweeping floor to ceiling (-55 to +31 deg), within the motion limits (``limit_motion``).

    The turning view sees the walls from the ellipse and the central furniture from all sides;
    a view fixed to the orbit (outward, ``turns=0``) covers two thirds of the room preset.
    ``laps`` shrinks when the frames cannot cover it at 8 cm a step; ``turns`` (None) is the most
    that a 9 deg yaw step allows (pitch takes the rest of the 10 deg), a half-integer so the second lap looks where the first
    did not. closed: whole laps and whole turns, the last frame the first one again (the same place,
    facing the same way: a planted loop for loop closure; ``closed_orbit``). sensor: the scene's
    Sensor (for free-space checks) -> poses (n_frames, 4, 4) float32.
    """
    bound = np.asarray(sensor.scene.bound, np.float64)
    centre = bound.mean(axis=1)
    radius = 0.35 * (bound[:2, 1] - bound[:2, 0])
    laps = min(laps, 0.08 * n_frames / _ellipse_length(radius))
    if closed:
        laps = float(np.floor(laps))
        if laps < 1:
            raise ValueError(f"a closed orbit needs at least one whole lap at 8 cm a step: {n_frames} frames cover {0.08 * n_frames:.1f} m of a {_ellipse_length(radius):.1f} m ellipse")
    if turns is None:
        turns = max(0.0, np.floor(n_frames * 9.0 / 360.0 - laps - (1.0 if closed else 0.5)) + (0.0 if closed else 0.5))
    floor = float(sensor.scene.vertices[:, 2].min())
    poses = []
    for i in range(n_frames):
        progress = i / max(n_frames - 1, 1) if closed else i / max(n_frames, 1)
        theta = 2 * np.pi * laps * progress
        xy = centre[:2] + radius * np.array([np.cos(theta), np.sin(theta)])
        z = _free_height(sensor, xy, floor + 1.4 + 0.3 * np.sin(3 * theta), clearance)
        yaw = theta + 2 * np.pi * turns * progress
        pitch = -0.2 - 0.75 * np.sin(5 * 2 * np.pi * progress)  # 5 sweeps from 55 deg down (floor) to 31 deg up (ceiling)
        poses.append(_view_pose(xy, z, yaw, pitch))
    return limit_motion(np.stack(poses))


def closed_orbit(sensor, n_frames: int) -> np.ndarray:
    """``orbit`` with whole laps and turns that ends where and as it began (``orbit(closed=True)``).
    -> poses (n_frames, 4, 4) float32."""
    return orbit(sensor, n_frames, closed=True)


def lawn_mower(sensor, n_frames: int, spacing: float = 1.0, clearance: float = 0.25) -> np.ndarray:
    """A passive scan: back-and-forth rows ``spacing`` apart at 1.5 m, turning the view around
    a full circle every 2 m along the rows with a pitch sweep, within the motion limits
    (``limit_motion``: with too few frames for the rows, the scan ends early).
    -> poses (n_frames, 4, 4) float32."""
    bound = np.asarray(sensor.scene.bound, np.float64)
    lo, hi = bound[:2, 0] + 0.6, bound[:2, 1] - 0.6
    ys = np.arange(lo[1], hi[1] + 1e-9, spacing)
    waypoints = []
    for row, y in enumerate(ys):
        xs = (lo[0], hi[0]) if row % 2 == 0 else (hi[0], lo[0])
        waypoints += [(xs[0], y), (xs[1], y)]
    waypoints = np.asarray(waypoints)
    seg = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    floor = float(sensor.scene.vertices[:, 2].min())
    poses = []
    for i in range(n_frames):
        s = arc[-1] * i / max(n_frames - 1, 1)
        k = min(int(np.searchsorted(arc, s, side="right")) - 1, len(seg) - 1)
        t = (s - arc[k]) / max(seg[k], 1e-9)
        xy = waypoints[k] + t * (waypoints[k + 1] - waypoints[k])
        z = _free_height(sensor, xy, floor + 1.5, clearance)
        yaw = 2 * np.pi * s / 2.0
        pitch = -0.3 - 0.35 * np.sin(2 * np.pi * s / 3.1)
        poses.append(_view_pose(xy, z, yaw, pitch))
    return limit_motion(np.stack(poses))


def path_length(poses: np.ndarray) -> float:
    """Total camera-centre travel in metres of poses (T, 4, 4)."""
    centres = np.asarray(poses)[:, :3, 3]
    return float(np.sum(np.linalg.norm(np.diff(centres, axis=0), axis=1)))


def revisited_share(points: np.ndarray, radius: float = 0.5) -> float:
    """Share of positions (S, 3) within ``radius`` metres of an earlier one (0 without any): the
    planner returning to places it has been (stops, goals)."""
    points = np.asarray(points, np.float64).reshape(-1, 3)
    if len(points) == 0:
        return 0.0
    revisits = sum(bool(np.any(np.linalg.norm(points[:i] - points[i], axis=1) <= radius)) for i in range(1, len(points)))
    return revisits / len(points)
