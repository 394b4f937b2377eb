"""How a run explored, from its records and the ground truth (planner-agnostic, for metrics.json):
the share of Observe steps, the stops (maximal runs of Observe steps: where the agent stood and
turned), how many stops lie within ``revisit_radius`` of an earlier one (the planner returning to
places it has seen), and the share of Observe frames that are more than half empty (most of the
view returns nothing within ``camera.max_depth``: looking out of an opening or at an unresolvable
target), cast on a coarse grid of the camera's pixels.
"""

from __future__ import annotations

import numpy as np

from narutojax.planning.protocol import OBSERVE
from narutojax.trajectories import revisited_share


def observe_stops(actions: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Positions of the stops: one per maximal run of Observe actions, at the pose its first step
    turned from. actions: (T,) int, poses: (T + 1, 4, 4) (the first pose, then one per step) -> (S, 3)."""
    actions = np.asarray(actions)
    observe = actions == OBSERVE
    starts = np.flatnonzero(observe & ~np.concatenate([[False], observe[:-1]]))
    return np.asarray(poses, np.float64)[starts, :3, 3].reshape(-1, 3)


def empty_share(sensor, c2w: np.ndarray, grid: tuple[int, int] = (32, 18)) -> float:
    """Share of a frame's rays that return nothing within the sensor's range, on a ``grid``
    (across, down) of the camera's pixels. c2w: (4, 4) -> float in [0, 1]."""
    cols = np.linspace(0, sensor.width - 1, grid[0]).round().astype(int)
    rows = np.linspace(0, sensor.height - 1, grid[1]).round().astype(int)
    index = (rows[:, None] * sensor.width + cols[None, :]).reshape(-1)
    c2w = np.asarray(c2w, np.float64)
    hits = sensor.cast(c2w[:3, 3], sensor._camera_dirs[index] @ c2w[:3, :3].T, with_color=False)
    return float(np.mean(hits.depth <= 0))


def exploration_stats(sensor, actions: np.ndarray, poses: np.ndarray, revisit_radius: float = 0.5) -> dict:
    """The run's exploration figures. actions: (T,) int; poses: (T + 1, 4, 4) -> dict with
    observe_share (share of steps), stops, stops_revisited_share, observe_empty_frame_share
    (Observe frames, at the pose each Observe step produced, more than half empty)."""
    actions = np.asarray(actions)
    poses = np.asarray(poses, np.float64)
    stops = observe_stops(actions, poses)
    observed = poses[1:][actions == OBSERVE]
    empty = [empty_share(sensor, pose) > 0.5 for pose in observed]
    return {
        "observe_share": float(np.mean(actions == OBSERVE)) if len(actions) else 0.0,
        "stops": int(len(stops)),
        "stops_revisited_share": revisited_share(stops, revisit_radius),
        "observe_empty_frame_share": float(np.mean(empty)) if empty else 0.0,
    }
