"""Passive mapping: the paper's "Neural Mapping, tracking disabled" baseline.

Frames are rendered along a given trajectory (a TUM / 4x4 pose file, or a built-in orbit or
lawn-mower scan of the free space) and mapped on the same schedule as the active loop: the first
frame with ``first_frame_iters`` iterations, a keyframe every ``keyframe_every`` steps, a map update
of ``map_iters`` iterations every ``map_every`` steps.

Neural SLAM (``tracking.enabled``, ``narutojax map --tracking``): the trajectory is what the camera is
commanded to do; the world executes each move with the actuation noise of ``noise`` (refused when it
would enter GT geometry), every frame is tracked from the motion prior (by default ICP of its depth
grid against the previous frame's, ``mapping.odometry``; with ``tracking.backend=map`` also against the
frozen map, Co-SLAM's tracking rows of the paper's Table 2), and frames are mapped at the tracked poses. Without
tracking and actuation noise the poses are the trajectory's, as before.

Recorded RGB-D sequences (``narutojax map --sequence DIR``, ``run_sequence``): the same schedule on
the frames of a TUM RGB-D or NICE-SLAM Replica folder (``narutojax.sequences``), through the frame
source that ``map_frames`` takes instead of a Sensor.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from narutojax import actuation, scenes, trajectories
from narutojax import config as config_module
from narutojax.config import Config
from narutojax.eval import observed as obs
from narutojax.mapping.frame import MISS_DEPTH, Frame
from narutojax.mapping.mapper import check_finite, make_mapper
from narutojax.observation import stratified_pixels
from narutojax.provenance import run_provenance, warn_kernel_fallback
from narutojax.scenes import orient
from narutojax.sim import Sensor
from narutojax.tracking.tracker import make_tracker, motion_prior

TRAJECTORIES = ("orbit", "lawnmower")


def passive_poses(sensor, trajectory: str, steps: int) -> np.ndarray:
    """Poses (steps, 4, 4) of a built-in scan name or from a pose file (first ``steps``)."""
    if trajectory == "orbit":
        return trajectories.orbit(sensor, steps)
    if trajectory == "lawnmower":
        return trajectories.lawn_mower(sensor, steps)
    poses = trajectories.read_poses(trajectory)
    if len(poses) < steps:
        raise ValueError(f"trajectory file {trajectory} holds {len(poses)} poses, fewer than --steps {steps}")
    return poses[:steps]


class SensorFrames:
    """The frame source of a simulated scene: frames rendered by a ``Sensor`` at the given pose.

    A frame source has ``bound`` (3, 2) (the mapping bound), ``recorded`` (False: the true pose of a
    frame is the commanded move executed, ``_slam_pose``; True: it is the given pose, and ``pixels``
    returns the recording's, as ``sequences.SequenceFrames``) and
    ``pixels(t, c2w, pixel_index, noise_seed, miss_depth) -> rgb (P, 3), depth (P,)``."""

    recorded = False

    def __init__(self, sensor: Sensor):
        self.sensor = sensor
        self.bound = sensor.scene.bound

    def pixels(self, t: int, c2w, pixel_index, noise_seed=None, miss_depth: float = 0.0):
        """``Sensor.render_pixels`` at c2w (4, 4) (t is not needed)."""
        return self.sensor.render_pixels(c2w, pixel_index, noise_seed=noise_seed, miss_depth=miss_depth)


def map_frames(config: Config, sensor, poses: np.ndarray, key, progress=None, on_frame=None, trajectory: dict | None = None):
    """Map frames rendered at ``poses`` (T, 4, 4). -> (mapper, final MapperState, per-update losses).

    sensor: a ``Sensor`` or a frame source (``SensorFrames``; a recorded sequence's
    ``sequences.SequenceFrames``, whose ``poses`` are its GT poses, or the first pose repeated when
    it has none and every later one is tracked). progress(t, metrics) after each map update;
    on_frame(t, mapper, state) after each frame; trajectory: a dict that receives "est" and "gt"
    (T, 4, 4) (the poses frames were mapped at and the true ones; both ``poses`` without tracking and
    actuation noise) and "track_seconds" (per tracked frame)."""
    source = sensor if hasattr(sensor, "recorded") else SensorFrames(sensor)
    cfg = config.mapping
    steps = len(poses)
    mapper = make_mapper(cfg, config.camera, source.bound, capacity=steps // cfg.keyframe_every + 1)
    k_init, k_pix, k_map = jax.random.split(key, 3)
    state = mapper.init(k_init)
    n_total = mapper.camera.width * mapper.camera.height
    miss = MISS_DEPTH if cfg.miss_free_space else 0.0
    tracker = make_tracker(config.tracking, config.camera, mapper.field, config.camera.far) if config.tracking.enabled else None
    est, gt = np.array(poses, np.float32), np.array(poses, np.float32)
    track_seconds, track_usable, track_kept = [], [], []
    losses = []
    odometry = tracker.odometry if tracker is not None else None
    reference = None  # frontend=icp: the last frame's depth grid at its estimated pose
    for t in range(steps):
        if t == 0 and odometry is not None:
            reference = odometry.next_reference(odometry.blank_reference(), jnp.asarray(_odometry_grid(config, source, odometry, 0, gt[0], miss)), jnp.asarray(est[0]), True)
        if t > 0 and (tracker is not None or config.noise.moves):
            gt[t], est[t], seconds, track_metrics, reference = _slam_pose(config, source, tracker, state.params, poses, gt, est, t, jax.random.fold_in(jax.random.fold_in(key, 7), t), miss, reference)
            if seconds is not None:
                track_seconds.append(seconds)
                track_usable.append(float(track_metrics["usable"] if tracker.casts_pool else track_metrics["matched"]))  # backend=none: the ICP pairs' share
                track_kept.append(not bool(track_metrics["tracked"]))
        if not (t == 0 or t % cfg.keyframe_every == 0 or t % cfg.map_every == 0):  # a frame nobody uses is not cast
            if on_frame is not None:
                on_frame(t, mapper, state)
            continue
        pixel_index = np.asarray(stratified_pixels(jax.random.fold_in(k_pix, t), n_total, mapper.n_pixels))
        rgb, depth = source.pixels(t, gt[t], pixel_index, noise_seed=config.loop.seed * 1_000_003 + t, miss_depth=miss)
        frame = Frame(c2w=jnp.asarray(est[t]), pixel_index=jnp.asarray(pixel_index), rgb=jnp.asarray(rgb), depth=jnp.asarray(depth))
        k_t = jax.random.fold_in(k_map, t)
        if t == 0:
            state, metrics = mapper.first_frame(state, k_t, frame)
        elif t % cfg.keyframe_every == 0:
            state = mapper.add_keyframe(state, frame)
        if t > 0 and t % cfg.map_every == 0:
            state, metrics = mapper.update(state, k_t, frame, cfg.map_iters)
        if cfg.bundle_adjust and (t == 0 or t % cfg.map_every == 0):  # the update refined this frame's and the keyframes' poses
            est[t] = np.asarray(metrics["frame_c2w"])
            stored = int(state.keyframes.count)  # keyframe row r is frame r * keyframe_every
            est[: stored * cfg.keyframe_every : cfg.keyframe_every] = np.asarray(state.keyframes.poses[:stored])
        if t == 0 or t % cfg.map_every == 0:
            check_finite(metrics, t)
            losses.append(float(metrics["loss"]))
            if progress is not None:
                progress(t, metrics)
        if on_frame is not None:
            on_frame(t, mapper, state)
    if trajectory is not None:
        trajectory.update(est=est, gt=gt, track_seconds=track_seconds, track_usable=track_usable, track_kept=track_kept)
    return mapper, state, losses


def _odometry_grid(config: Config, source, odometry, t: int, pose, miss: float) -> np.ndarray:
    """Frame t's depth grid for the ICP front end, cast at its true pose (4, 4). -> (h, w) float32."""
    _, depth = source.pixels(t, pose, odometry.pixel_index, noise_seed=[config.loop.seed, t, 2], miss_depth=miss)
    return np.asarray(depth, np.float32).reshape(odometry.shape)


def _slam_pose(config: Config, source, tracker, params, commanded, gt, est, t: int, key, miss: float, reference=None):
    """Frame t's true pose (the commanded move executed with actuation noise from the last true pose,
    refused into GT geometry; a recorded frame's: the given one) and the agent's estimate (tracked
    from the motion prior, or the prior). reference: frontend=icp, the last frame's
    ``OdometryReference``. -> (gt (4, 4), est (4, 4), tracking seconds or None, the tracker's metrics
    or None, the reference for the next frame)."""
    k_move, k_pix, k_track = jax.random.split(key, 3)
    if source.recorded:
        true_pose, target = gt[t], commanded[t]
    else:
        executed = np.asarray(actuation.executed_move(k_move, jnp.asarray(gt[t - 1]), jnp.asarray(commanded[t - 1]), jnp.asarray(commanded[t]), config.noise))
        refused = config.noise.moves and not source.sensor.segment_free(gt[t - 1][:3, 3], executed[:3, 3], config.planning.agent_radius)
        true_pose = gt[t - 1] if refused else executed
        target = commanded[t - 1] if refused else commanded[t]
    kind = config.tracking.motion_prior if tracker is not None else "command"
    prior = motion_prior(kind, jnp.asarray(est[t - 1]), jnp.asarray(est[max(t - 2, 0)]), jnp.asarray(commanded[t - 1]), jnp.asarray(target))
    if tracker is None:
        return true_pose, np.asarray(prior), None, None, reference
    if tracker.casts_pool:
        stencil = np.asarray(tracker.pixels(k_pix))
        rgb, depth = source.pixels(t, true_pose, stencil, noise_seed=[config.loop.seed, t, 1], miss_depth=miss)
        frame = tracker.frame_from(jnp.asarray(stencil), jnp.asarray(rgb), jnp.asarray(depth))
    else:
        frame = tracker.blank_frame()
    odometry_input = None
    if tracker.odometry is not None:
        odometry_input = (jnp.asarray(_odometry_grid(config, source, tracker.odometry, t, true_pose, miss)), reference)
    start = time.perf_counter()
    pose, metrics = tracker.track(params, frame, prior, k_track, odometry_input)
    pose = np.asarray(pose)
    seconds = time.perf_counter() - start
    if odometry_input is not None:
        reference = tracker.odometry.next_reference(reference, odometry_input[0], jnp.asarray(pose), metrics["odometry_ok"])
    return true_pose, pose, seconds, metrics, reference


def tracking_summary(config: Config, slam: dict) -> dict:
    """metrics.json's tracking figures from ``map_frames``' trajectory record: whether tracking was on,
    the median ms per tracked frame (the first, compiling, call left out), the median share of a
    frame's cast pixels the tracker used, and the frames it did not track (too few usable pixels: the
    prior pose was kept)."""
    seconds = slam["track_seconds"][1:]
    return {
        "tracking": config.tracking.enabled,
        "tracking_ms_per_frame": 1e3 * float(np.median(seconds)) if seconds else None,
        "tracking_usable_share": float(np.median(slam["track_usable"])) if slam["track_usable"] else None,
        "tracking_untracked_frames": int(sum(slam["track_kept"])),
    }


def run_passive(config: Config, trajectory: str, steps: int, out_dir, active_rays: bool | None = None) -> dict:
    """Passive mapping end to end; writes mesh.ply, uncertainty.npz, metrics.json, trajectory.txt, slices.png to out_dir.

    -> the metrics dict (Acc / Comp / Comp ratio / MAD and timing).
    """
    from narutojax import config as C
    from narutojax.eval.evaluate import evaluate
    from narutojax.eval.report import write_metrics_json
    from narutojax.mapping import uncertainty_file
    from narutojax.mapping.mesh import map_queries
    from narutojax.viz.plots import save_slices

    warn_kernel_fallback(config.mapping.encoding_backend)
    if active_rays is not None:
        config = dataclasses.replace(config, mapping=dataclasses.replace(config.mapping, active_rays=active_rays))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    scene = scenes.load(config.scene.spec, config.scene)
    C.save(config, out / "config.json", derived=orient.scene_record(scene))
    sensor = Sensor(scene, config.camera, depth_noise=config_module.depth_noise(config))
    poses = passive_poses(sensor, trajectory, steps)
    start = time.perf_counter()
    snapshots = {"steps": [], "ratio": [], "seconds": []}
    every = config.loop.snapshot_every

    def on_frame(t, mapper, state):  # completion snapshots every loop.snapshot_every frames, as active runs
        if every and (t + 1) % every == 0:
            from narutojax.eval.snapshots import save_snapshot_mesh, snapshot

            mesh, ratio, seconds = snapshot(mapper.field, state.params, mapper.bound, config.mapping, scene, config.loop.eval_points, config.loop.seed)
            written = time.perf_counter()
            save_snapshot_mesh(mesh, out, t + 1)
            snapshots["steps"].append(t + 1)
            snapshots["ratio"].append(ratio)
            snapshots["seconds"].append(seconds + time.perf_counter() - written)  # not mapping time

    slam: dict = {}
    mapper, state, losses = map_frames(config, sensor, poses, jax.random.PRNGKey(config.loop.seed), on_frame=on_frame, trajectory=slam)
    est, gt = slam["est"], slam["gt"]
    for name, values in (("trajectory.txt", est), ("trajectory_est.txt", est), ("trajectory_gt.txt", gt)):
        trajectories.write_tum(out / name, values)
    map_seconds = time.perf_counter() - start - sum(snapshots["seconds"])
    mesh, volumes = extract_outputs(mapper, state, config)
    space = obs.observed_space(SensorFrames(sensor), config.camera, est, mapper.bound, config.mapping.truncation, MISS_DEPTH if config.mapping.miss_free_space else 0.0, sensor_poses=gt)
    mesh, observed_metrics = obs.observed_mesh(mesh, space, config.mapping.mesh_observed_only, scene)
    mesh.export(out / "mesh.ply")
    uncertainty_file.save(out / "uncertainty.npz", mapper.field, state.params)
    save_slices(out / "slices.png", np.asarray(volumes.sdf), np.asarray(volumes.uncertainty), scene.bound, title=f"{scene.name} passive {trajectory}")
    _, sdf_m = map_queries(mapper.field, state.params, config.mapping.truncation)
    metrics = evaluate(mesh, scene, est, config.camera, cull=True, sdf_fn=sdf_m, n_points=config.loop.eval_points, seed=config.loop.seed)
    metrics.update(observed_metrics)
    from narutojax.eval.trajectory_error import trajectory_metrics

    metrics.update(trajectory_metrics(est, gt))
    metrics.update(
        **tracking_summary(config, slam),
        noise=dataclasses.asdict(config.noise),
        mode="passive",
        trajectory=trajectory,
        steps=steps,
        active_rays=config.mapping.active_rays,
        trajectory_length_m=trajectories.path_length(gt),
        mapping_wall_s=map_seconds,
        final_loss=losses[-1] if losses else None,
        scene=scene.name,
        completion_curve={"steps": snapshots["steps"], "ratio": snapshots["ratio"]},
        **run_provenance(config.mapping.encoding_backend),
    )
    write_metrics_json(metrics, out / "metrics.json")
    sensor.close()
    return json.loads((out / "metrics.json").read_text())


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
    from narutojax import config as C
    from narutojax import sequences
    from narutojax.eval.report import write_metrics_json
    from narutojax.eval.trajectory_error import trajectory_metrics
    from narutojax.mapping import uncertainty_file
    from narutojax.viz.plots import save_slices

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
    config = dataclasses.replace(
        config,
        camera=dataclasses.replace(sequence.camera, depth_scale=sequence.depth_scale),
        tracking=tracking,
        mapping=config.mapping if active_rays is None else dataclasses.replace(config.mapping, active_rays=active_rays),
    )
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
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    C.save(config, out / "config.json", derived={"sequence": record})
    start = time.perf_counter()
    slam: dict = {}
    frames = sequences.SequenceFrames(sequence, bound)
    mapper, state, losses = map_frames(config, frames, poses, jax.random.PRNGKey(config.loop.seed), trajectory=slam)
    map_seconds = time.perf_counter() - start
    est, stamps = slam["est"], sequence.timestamps[:steps]
    for name in ("trajectory.txt", "trajectory_est.txt"):
        trajectories.write_tum(out / name, est, stamps)
    if has_gt:
        trajectories.write_tum(out / "trajectory_gt.txt", poses, stamps)
    mesh, volumes = extract_outputs(mapper, state, config)
    space = obs.observed_space(frames, config.camera, est, bound, config.mapping.truncation, MISS_DEPTH if config.mapping.miss_free_space else 0.0)
    mesh, observed_metrics = obs.observed_mesh(mesh, space, config.mapping.mesh_observed_only)
    mesh.export(out / "mesh.ply")
    uncertainty_file.save(out / "uncertainty.npz", mapper.field, state.params)
    save_slices(out / "slices.png", np.asarray(volumes.sdf), np.asarray(volumes.uncertainty), bound, title=f"{sequence.root.name} ({sequence.layout} sequence)")
    metrics = dict(trajectory_metrics(est, poses)) if has_gt else {"pose_metrics": "absent: the sequence has no GT poses"}
    metrics.update(observed_metrics)
    metrics.update(
        mesh_metrics="absent: a recorded sequence has no GT mesh, so Acc / Comp / Comp ratio / MAD are not computed",
        mesh_faces=int(len(mesh.faces)),
        **tracking_summary(config, slam),
        mode="sequence",
        sequence=record,
        steps=steps,
        active_rays=config.mapping.active_rays,
        trajectory_length_m=trajectories.path_length(poses if has_gt else est),
        mapping_wall_s=map_seconds,
        final_loss=losses[-1] if losses else None,
        **run_provenance(config.mapping.encoding_backend),
    )
    write_metrics_json(metrics, out / "metrics.json")
    return json.loads((out / "metrics.json").read_text())


def extract_outputs(mapper, state, config: Config, voxel: float | None = None):
    """The final mesh (marching cubes at ``mesh_voxel``) and the planning-resolution volumes."""
    from narutojax.mapping.mesh import extract_mesh, map_queries
    from narutojax.planning.volumes import make_volumes

    params = state.params
    query, _ = map_queries(mapper.field, params, config.mapping.truncation)
    mesh = extract_mesh(query, mapper.bound, voxel=voxel or config.mapping.mesh_voxel, sdf_clip=config.mapping.mesh_sdf_clip)
    volumes = jax.jit(
        lambda prm: make_volumes(
            lambda p: mapper.field.sdf_and_color_batch(prm, p)[0],
            lambda p: mapper.field.uncertainty_batch(prm, p),
            mapper.bound,
            config.planning.voxel,
            sdf_scale=config.mapping.truncation,
        )
    )(params)
    return mesh, volumes
