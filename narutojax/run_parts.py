"""What a run is made of besides its config: the simulator it observes, the planner that moves it,
where it starts and what its run folder adds (``runner.run(config, out, parts=RunParts(...))``).

Every mode is one ``runner.run`` through the active loop's one step (``loop.make_loop``):

- an active run: the config's scene (a MuJoCo ``Sensor``) and the NARUTO planner (``parts`` None);
- a passive scan (``passive.run_passive``): the scene and a replay of the scan's poses
  (``planning.replay``), starting at its first pose;
- a recorded sequence (``passive.run_sequence``): a ``sim.simulator.RecordedSimulator`` playing the
  frames, the replay of its GT poses (or of its first pose, every later one tracked), no GT mesh.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np


@dataclass(frozen=True)
class RunParts:
    """simulator: a ``sim.simulator.Simulator`` (``scene_simulator`` on a MuJoCo scene) or a ``Sensor``; planner_factory: (planning_cfg, bound)
    -> planner (None: the NARUTO planner); first_pose: (4, 4) the start (None: sampled from the seed
    as an active run's); scene: the GT scene the run is evaluated on (None: no GT mesh, no
    evaluation); derived: config.json's derived record; metrics: metrics.json keys the mode adds;
    stamps: (T,) timestamps of the trajectory files (None: the step numbers); gt_known: the true
    poses are known (False: a recording without GT; no trajectory_gt.txt, no ATE / RPE)."""

    simulator: Any
    planner_factory: Callable | None = None
    first_pose: np.ndarray | None = None
    scene: Any = None
    derived: dict | None = None
    metrics: dict = field(default_factory=dict)
    stamps: np.ndarray | None = None
    gt_known: bool = True


def frame_source(host):
    """The host-side frame source of a loop's simulator (``pixels(t, c2w, pixel_index, noise_seed,
    miss_depth)``, t the loop step): the simulator's ``frames`` (a recording's by step; a MuJoCo
    scene's ``sim.frames.SensorFrames``), else its own ``observe`` (``sim.frames.ObservedFrames``)."""
    frames = getattr(host, "frames", None)
    if frames is not None:
        return frames
    from narutojax.sim.frames import ObservedFrames

    return ObservedFrames(host)


def with_refined_keyframes(poses: np.ndarray, keyframe_poses: np.ndarray, keyframe_every: int) -> np.ndarray:
    """The run's estimated poses (N, 4, 4) with bundle adjustment's final keyframe poses (K, 4, 4)
    written in: keyframe 0 is the start (pose 0), keyframe r >= 1 the frame of step r * keyframe_every,
    taken at pose r * keyframe_every - 1 (a step observes before it moves). -> (N, 4, 4)."""
    poses = np.array(poses, np.float32)
    index = np.concatenate([[0], np.arange(1, len(keyframe_poses)) * keyframe_every - 1]).astype(int)
    keep = index < len(poses)
    poses[index[keep]] = np.asarray(keyframe_poses, np.float32)[keep]
    return poses


def final_loss(records: dict) -> float | None:
    """The last map update's loss of a run's records (None: no update ran)."""
    mapped = np.flatnonzero(records["mapped"]) if records else []
    return float(records["map_loss"][mapped[-1]]) if len(mapped) else None


def tracking_summary(config, records: dict) -> dict:
    """metrics.json's tracking figures from a run's records: whether tracking was on, the median share
    of a tracked step's pixels the tracker used (the ICP pairs' with backend=none), and the steps
    whose tracking kept the prior (too few usable pixels). Step 1's pose is known, not tracked."""
    on = config.tracking.enabled
    usable = np.asarray(records["track_usable"][1:]) if on and records else np.zeros(0)
    return {
        "tracking": on,
        "tracking_usable_share": float(np.median(usable)) if len(usable) else None,
        "tracking_untracked_frames": int(np.sum(records["track_kept"])) if on and records else 0,
    }


__all__ = ["RunParts", "final_loss", "frame_source", "tracking_summary", "with_refined_keyframes"]
