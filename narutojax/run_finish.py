"""The end of a run (``runner.run``, every mode): the output mesh of what was observed, the evaluation,
metrics.json and timing.json, and the run folder's files and figures."""

from __future__ import annotations

import dataclasses
import json
import resource
import time
from pathlib import Path

import numpy as np

from narutojax import trajectories
from narutojax.eval.observed import observed_mesh
from narutojax.eval.trajectory_error import trajectory_metrics
from narutojax.ground_truth import gt_collisions, outside_poses
from narutojax.planning.protocol import ACTION_NAMES
from narutojax.provenance import run_provenance
from narutojax.run_parts import final_loss, tracking_summary
from narutojax.run_timing import module_timing


def finish(loop, config, state, scene, ground_truth, poses, records, snapshots, out, wall_start, init_seconds, loop_seconds, stopped=None, compile_seconds=0.0, gt_poses=None, progress_rule=None, parts=None, timer_marks=None):
    """Final mesh, metrics, timing and figures of a finished run of ``config`` (stopped: where
    ``loop.stop_when_done`` ended it early, recorded as ``stopped_early``; loop_seconds: the chunks'
    run time, compile_seconds: their ahead-of-time compile, 0 for a reused loop). poses: the agent's
    (T + 1, 4, 4), the culling's cameras; gt_poses: the true ones (None: the same), on
    which path length, collisions and exploration are measured; progress_rule: the run's
    ``stop_rule.SurfaceProgress`` (its marks with every other step's frame are the mesh's observed space; required); scene: the GT
    scene (None: a recording, no evaluation); ground_truth: its simulator's GT oracle (the MuJoCo sensor; None without one); parts: the
    run's ``run_parts.RunParts`` (its metrics, stamps and gt_known; None: an active run's); timer_marks:
    {timer: entries} the simulator's timers held when the run began (``run_timing.module_timing``).
    -> (metrics, timing)."""
    from narutojax.mapping.mesh import extract_mesh, map_queries

    gt_poses = poses if gt_poses is None else gt_poses
    query, sdf_m = map_queries(loop.mapper.field, state.mapper.params, config.mapping.truncation)
    t0 = time.perf_counter()
    mesh = extract_mesh(query, loop.mapper.bound, voxel=config.mapping.mesh_voxel, sdf_clip=config.mapping.mesh_sdf_clip)
    mesh_seconds = time.perf_counter() - t0
    mesh, observed_metrics = observed_mesh(mesh, progress_rule.every_frame_space(records), config.mapping.mesh_observed_only, scene)
    observed_metrics.update(done_at_step=progress_rule.stalled_at, observed_surface_curve=progress_rule.curve())
    observed_seconds = time.perf_counter() - t0 - mesh_seconds
    t0 = time.perf_counter()
    metrics = _scene_metrics(config, scene, ground_truth, mesh, sdf_m, poses, gt_poses, records)
    metrics.update(observed_metrics)
    eval_seconds = time.perf_counter() - t0
    metrics.update(_run_metrics(loop, config, state, records, poses, gt_poses, parts))
    metrics.update(stopped_early=stopped, wall_time_s=time.perf_counter() - wall_start, mapping_wall_s=init_seconds + loop_seconds)
    if parts is None or parts.gt_known:
        metrics.update(trajectory_metrics(poses, gt_poses))
    timing = module_timing(loop, state, timer_marks)
    steps = len(records["pose"])
    timing.update(
        init_and_first_frame_s=init_seconds,
        loop_compile_s=compile_seconds,
        loop_s=loop_seconds,
        loop_ms_per_step=1e3 * loop_seconds / max(steps, 1),  # compile excluded (loop_compile_s)
        mesh_extract_s=mesh_seconds,
        mesh_observed_s=observed_seconds,  # casting the run's frames again for mapping.mesh_observed_only
        evaluate_s=eval_seconds,
    )
    if snapshots.get("seconds"):
        timing["snapshot_s"] = float(np.median(snapshots["seconds"]))  # median wall time of one completion snapshot
    if out is not None:
        _write_folder(out, loop, config, state, scene, ground_truth, mesh, poses, gt_poses, records, snapshots, metrics, timing, parts)
    return metrics, timing


def _scene_metrics(config, scene, ground_truth, mesh, sdf_m, poses, gt_poses, records) -> dict:
    """Acc / Comp / Comp ratio / MAD of the mesh against the GT scene (culled by the run's cameras) and
    the GT checks of the path: collisions, poses outside, exploration (nothing without a scene)."""
    from narutojax.eval.evaluate import evaluate
    from narutojax.eval.exploration import exploration_stats

    if scene is None:
        return {"mesh_metrics": "absent: a recorded sequence has no GT mesh, so Acc / Comp / Comp ratio / MAD are not computed", "mesh_faces": int(len(mesh.faces))}
    metrics = evaluate(mesh, scene, poses, config.camera, cull=True, sdf_fn=sdf_m, n_points=config.loop.eval_points, seed=config.loop.seed)
    metrics["scene"] = scene.name
    if ground_truth is not None:
        metrics.update(
            gt_collisions=gt_collisions(ground_truth, gt_poses, config.planning.agent_radius),
            outside_poses=outside_poses(ground_truth, gt_poses),
            exploration=exploration_stats(ground_truth, records["action"], gt_poses),
        )
    else:
        metrics["gt_checks"] = "absent: the simulator has no ground_truth oracle, so gt_collisions / outside_poses / exploration are not computed"
    return metrics


def _run_metrics(loop, config, state, records, poses, gt_poses, parts) -> dict:
    """What the run did: steps, path, refusals, actions, keyframes, tracking, noise, the planner's
    summary, memory and provenance, and the mode's own keys (``parts.metrics``)."""
    metrics = dict(
        seed=config.loop.seed,
        steps=len(records["pose"]),
        trajectory_length_m=trajectories.path_length(gt_poses if parts is None or parts.gt_known else poses),
        gt_refused_moves=int(np.sum(records["refused"])),
        actions={name: int(np.sum(records["action"] == i)) for i, name in enumerate(ACTION_NAMES)},
        final_uncertainty_sum=float(records["uncertainty_sum"][-1]),
        final_loss=final_loss(records),
        keyframes=int(state.mapper.keyframes.count),
        peak_memory_gb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2,
        active_rays=config.mapping.active_rays,
        noise=dataclasses.asdict(config.noise),
        mode="active",
        **tracking_summary(config, records),
        **run_provenance(config.mapping.encoding_backend),  # which sources and hash-encoding kernel produced this run
    )
    summary = getattr(loop.planner, "summary", None)
    if summary is not None:
        metrics["planner"] = summary(state.planner)
    if parts is not None:
        metrics.update(parts.metrics)
    return metrics


def _write_folder(out, loop, config, state, scene, ground_truth, mesh, poses, gt_poses, records, snapshots, metrics, timing, parts) -> None:
    """The run folder's files: mesh.ply, records.npz, uncertainty.npz, the TUM trajectories (with the
    recording's stamps), trajectory.png (with a GT oracle), curves.png, slices.png, metrics.json and timing.json."""
    from narutojax.eval.report import to_json_ready
    from narutojax.mapping import uncertainty_file
    from narutojax.viz.plots import save_curves, save_slices
    from narutojax.viz.preview import floor_plan, save_floor_plan

    steps = len(records["pose"])
    mesh.export(out / "mesh.ply")
    np.savez(out / "records.npz", **records)
    uncertainty_file.save(out / "uncertainty.npz", loop.mapper.field, state.mapper.params)
    stamps = None if parts is None or parts.stamps is None else np.asarray(parts.stamps)
    framed = slice(None) if stamps is None else slice(len(stamps))  # a recording's files: one pose a frame (the replay's last move is a stay)
    trajectories.write_tum(out / "trajectory.txt", poses[framed], stamps)
    trajectories.write_tum(out / "trajectory_est.txt", poses[framed], stamps)
    if parts is None or parts.gt_known:
        trajectories.write_tum(out / "trajectory_gt.txt", gt_poses[framed], stamps)
    name = scene.name if scene is not None else Path(config.scene.spec).name
    if ground_truth is not None:
        image, extent = floor_plan(ground_truth, resolution=0.03)
        title = f"{name}: {steps} steps, {metrics['trajectory_length_m']:.1f} m, ATE {metrics.get('ate_rmse_cm', float('nan')):.1f} cm"
        save_floor_plan(out / "trajectory.png", image, extent, title=title, trajectory=gt_poses[:, :3, 3], estimate=poses[:, :3, 3])
    completion = snapshots if snapshots["steps"] else None
    final = (steps, float(metrics["completion_ratio"])) if completion and "completion_ratio" in metrics else None  # the summary's figure beside the snapshots'
    save_curves(out / "curves.png", np.arange(1, steps + 1), records["uncertainty_sum"], completion, title=name, final=final)
    save_slices(out / "slices.png", np.asarray(state.volumes.sdf), np.asarray(state.volumes.uncertainty), loop.mapper.bound, title=name)
    metrics["completion_curve"] = {"steps": snapshots["steps"], "ratio": snapshots["ratio"]}
    (out / "metrics.json").write_text(json.dumps(to_json_ready(metrics), indent=2) + "\n")
    (out / "timing.json").write_text(json.dumps(to_json_ready(timing), indent=2) + "\n")
