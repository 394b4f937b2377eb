"""Passive mapping: the paper's "Neural Mapping, tracking disabled" baseline, and recorded sequences.

Both run the active loop's one step (``runner.run`` with ``run_parts.RunParts``): the planner is a
replay of given poses (``planning.replay``), so frames are taken, tracked, stored as keyframes and
mapped on the active loop's schedule (the start frame with ``first_frame_iters`` iterations, a
keyframe every ``keyframe_every`` steps, a map update of ``map_iters`` iterations every
``map_every`` steps), and the run folder is written by the same writer (``run_finish``).

- A scan of a simulated scene (``run_passive``): the poses of a TUM / 4x4 pose file, or of a built-in
  orbit or lawn-mower scan of the free space. With Neural SLAM (``tracking.enabled``, ``narutojax map
  --tracking``) the scan is what the camera is commanded to do; the world executes each move with the
  actuation noise of ``noise`` (refused when it would enter GT geometry) and every frame is tracked
  from the motion prior, as in an active run. Without tracking and actuation noise the poses are the
  scan's.
- A recorded RGB-D sequence (``narutojax map --sequence DIR``, ``run_sequence``): the frames of a TUM
  RGB-D or NICE-SLAM Replica folder (``narutojax.sequences``) through a recorded simulator
  (``sequences.SequenceSimulator``), the replay of its GT poses.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from narutojax import config as config_module
from narutojax import scenes, trajectories
from narutojax.config import Config
from narutojax.planning.replay import replay_factory
from narutojax.provenance import warn_kernel_fallback
from narutojax.run_parts import RunParts
from narutojax.scenes import orient
from narutojax.sim.frames import SensorFrames  # noqa: F401  (re-exported: the frame source of a simulated scene)
from narutojax.sim.simulator import scene_simulator

TRAJECTORIES = ("orbit", "closed_orbit", "lawnmower")


def passive_poses(sensor, trajectory: str, steps: int) -> np.ndarray:
    """Poses (steps, 4, 4) of a built-in scan name or from a pose file (first ``steps``)."""
    if trajectory == "orbit":
        return trajectories.orbit(sensor, steps)
    if trajectory == "closed_orbit":
        return trajectories.closed_orbit(sensor, steps)
    if trajectory == "lawnmower":
        return trajectories.lawn_mower(sensor, steps)
    poses = trajectories.read_poses(trajectory)
    if len(poses) < steps:
        raise ValueError(f"trajectory file {trajectory} holds {len(poses)} poses, fewer than --steps {steps}")
    return poses[:steps]


def _mapping_config(config: Config, steps: int, active_rays: bool | None) -> Config:
    """``config`` with ``loop.steps`` = the frames to map and, when given, ``mapping.active_rays``."""
    mapping = config.mapping if active_rays is None else dataclasses.replace(config.mapping, active_rays=active_rays)
    return dataclasses.replace(config, mapping=mapping, loop=dataclasses.replace(config.loop, steps=steps))


def run_passive(config: Config, trajectory: str, steps: int, out_dir, active_rays: bool | None = None) -> dict:
    """Passive mapping of ``steps`` frames along ``trajectory`` (``passive_poses``) end to end, through
    ``runner.run``; writes the run folder of an active run (mesh.ply, metrics.json, trajectory*.txt,
    uncertainty.npz, figures). -> the metrics dict (Acc / Comp / Comp ratio / MAD, ``mode`` "passive")."""
    from narutojax import runner

    warn_kernel_fallback(config.mapping.encoding_backend)
    config = _mapping_config(config, steps, active_rays)
    scene = scenes.load(config.scene.spec, config.scene)
    simulator = scene_simulator(config, scene)
    try:
        poses = passive_poses(simulator.ground_truth, trajectory, steps)
        parts = RunParts(simulator=simulator, planner_factory=replay_factory(poses), first_pose=poses[0], scene=scene, derived=orient.scene_record(scene), metrics={"mode": "passive", "trajectory": trajectory})
        return runner.run(config, out_dir, progress=False, parts=parts).metrics
    finally:
        simulator.close()


def run_sequence(config: Config, sequence_dir, out_dir, steps: int | None = None, active_rays: bool | None = None) -> dict:
    """Passive mapping of a recorded RGB-D sequence (``narutojax map --sequence DIR``). Writes
    config.json, mesh.ply, uncertainty.npz, slices.png, metrics.json, trajectory.txt and
    trajectory_est.txt (the poses frames were mapped at) and, when the sequence has GT poses,
    trajectory_gt.txt; all TUM files with the sequence's timestamps.

    Layouts, intrinsics (the folder's camera.yaml / intrinsics.json, else the config's camera fields)
    and pose conventions: ``narutojax.sequences``. Poses: the first frame's is the GT's (identity
    without GT); the later ones are the GT's, or tracked with ``tracking.enabled`` (``--tracking``;
    a sequence has no commands, so the motion prior ``command`` becomes Co-SLAM's ``velocity``); no GT
    and no tracking is an error, and so is actuation or depth noise (simulator settings). Mapping
    bound: ``scene.bound`` when given, else ``sequences.sequence_bound``: the frames' depth
    back-projected at their GT poses (without GT: all at the first pose) grown by
    ``scene.bound_margin``. steps: map the first frames only (None: all).
    Metrics: ATE / RPE (``eval.trajectory_error``) when GT poses exist; there is no GT mesh, so Acc,
    Comp, Comp ratio and MAD are absent (``mesh_metrics`` in metrics.json says so). -> the metrics dict.
    """
    from narutojax import runner, sequences

    if config.noise.moves or any(v > 0 for v in config_module.depth_noise(config)):
        raise ValueError("noise.translation_std / rotation_std_deg / depth_std (and camera.depth_noise_std) perturb a simulated scene; a recorded sequence takes none")
    sequence = sequences.read_sequence(sequence_dir, config.camera)
    if steps is not None and not 1 <= steps <= len(sequence):
        raise ValueError(f"--steps {steps}: the sequence {sequence.root} has {len(sequence)} frames")
    steps = len(sequence) if steps is None else steps
    has_gt = sequence.gt_poses is not None
    if not has_gt and not config.tracking.enabled:
        raise ValueError(f"sequence {sequence.root} has no GT poses ({'groundtruth.txt' if sequence.layout == 'tum' else 'traj.txt'}): map it with --tracking (tracking.enabled=true)")
    tracking = config.tracking
    if tracking.enabled and tracking.motion_prior == "command":
        tracking = dataclasses.replace(tracking, motion_prior="velocity")
    config = _mapping_config(dataclasses.replace(config, camera=dataclasses.replace(sequence.camera, depth_scale=sequence.depth_scale), tracking=tracking), steps, active_rays)
    poses = sequence.gt_poses[:steps] if has_gt else np.repeat(np.eye(4, dtype=np.float32)[None], steps, axis=0)
    if config.scene.bound:
        bound, bound_source = np.asarray(config.scene.bound, np.float32), "scene.bound"
    else:
        bound, bound_source = sequences.sequence_bound(sequence, poses, config.scene.bound_margin), "back-projected depth" + (" at the GT poses" if has_gt else " at the first pose")
    warn_kernel_fallback(config.mapping.encoding_backend)
    config = dataclasses.replace(config, scene=dataclasses.replace(config.scene, spec=f"sequence:{sequence.root}", bound=tuple(tuple(float(v) for v in row) for row in bound)))
    record = {
        "dir": str(sequence.root),
        "layout": sequence.layout,
        "frames": steps,
        "intrinsics": sequence.intrinsics_source,
        "depth_scale": sequence.depth_scale,
        "bound": np.asarray(bound).tolist(),
        "bound_source": bound_source,
        "gt_poses": has_gt,
    }
    metrics = {"mode": "sequence", "sequence": record}
    if not has_gt:
        metrics["pose_metrics"] = "absent: the sequence has no GT poses"
    parts = RunParts(
        simulator=sequences.SequenceSimulator(sequence, bound, config.camera),
        planner_factory=replay_factory(poses),
        first_pose=poses[0],
        derived={"sequence": record},
        metrics=metrics,
        stamps=sequence.timestamps[:steps],
        gt_known=has_gt,
    )
    return runner.run(config, Path(out_dir), progress=False, parts=parts).metrics
