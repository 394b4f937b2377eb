"""The end of an active run (``runner.run``): the output mesh of what was observed, the evaluation,
metrics.json and timing.json, and the run folder's files and figures."""

from __future__ import annotations

import dataclasses
import json
import resource
import time

import numpy as np

from narutojax import trajectories
from narutojax.eval.observed import observed_mesh
from narutojax.ground_truth import gt_collisions, outside_poses
from narutojax.planning.protocol import ACTION_NAMES
from narutojax.provenance import run_provenance
from narutojax.run_timing import module_timing


def finish(loop, config, state, scene, sensor, poses, records, snapshots, out, wall_start, init_seconds, loop_seconds, stopped=None, compile_seconds=0.0, gt_poses=None, progress_rule=None):
    """Final mesh, metrics, timing and figures of a finished run of ``config`` (stopped: where
    ``loop.stop_when_done`` ended it early, recorded as ``stopped_early``; loop_seconds: the chunks'
    run time, compile_seconds: their ahead-of-time compile, 0 for a reused loop). poses: the agent's
    (T + 1, 4, 4), the culling's cameras; gt_poses: the true ones (None: the same), on which path
    length, collisions and exploration are measured; progress_rule: the run's ``stop_rule.SurfaceProgress``
    (its marks are the mesh's observed space; required).
    -> (metrics, timing)."""
    from narutojax.eval.evaluate import evaluate
    from narutojax.eval.exploration import exploration_stats
    from narutojax.eval.report import to_json_ready
    from narutojax.eval.trajectory_error import trajectory_metrics
    from narutojax.mapping import uncertainty_file
    from narutojax.mapping.mesh import extract_mesh, map_queries
    from narutojax.viz.plots import save_curves, save_slices
    from narutojax.viz.preview import floor_plan, save_floor_plan

    query, sdf_m = map_queries(loop.mapper.field, state.mapper.params, config.mapping.truncation)
    t0 = time.perf_counter()
    mesh = extract_mesh(query, loop.mapper.bound, voxel=config.mapping.mesh_voxel, sdf_clip=config.mapping.mesh_sdf_clip)
    mesh_seconds = time.perf_counter() - t0
    mesh, observed_metrics = observed_mesh(mesh, progress_rule.marks.space(), config.mapping.mesh_observed_only, scene)
    observed_metrics.update(done_at_step=progress_rule.stalled_at, observed_surface_curve=progress_rule.curve())
    observed_seconds = time.perf_counter() - t0 - mesh_seconds
    t0 = time.perf_counter()
    metrics = evaluate(mesh, scene, poses, config.camera, cull=True, sdf_fn=sdf_m, n_points=config.loop.eval_points, seed=config.loop.seed)
    metrics.update(observed_metrics)
    eval_seconds = time.perf_counter() - t0
    steps = len(records["pose"])
    gt_poses = poses if gt_poses is None else gt_poses
    metrics.update(
        scene=scene.name,
        seed=config.loop.seed,
        steps=steps,
        trajectory_length_m=trajectories.path_length(gt_poses),
        gt_collisions=gt_collisions(sensor, gt_poses, config.planning.agent_radius),
        gt_refused_moves=int(np.sum(records["refused"])),
        actions={name: int(np.sum(records["action"] == i)) for i, name in enumerate(ACTION_NAMES)},
        final_uncertainty_sum=float(records["uncertainty_sum"][-1]),
        keyframes=int(state.mapper.keyframes.count),
        outside_poses=outside_poses(sensor, gt_poses),
        exploration=exploration_stats(sensor, records["action"], gt_poses),
        wall_time_s=time.perf_counter() - wall_start,
        peak_memory_gb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2,
        **run_provenance(config.mapping.encoding_backend),  # which sources and hash-encoding kernel produced this run
    )
    summary = getattr(loop.planner, "summary", None)
    if summary is not None:
        metrics["planner"] = summary(state.planner)
    metrics["stopped_early"] = stopped
    metrics.update(trajectory_metrics(poses, gt_poses))
    metrics.update(tracking=config.tracking.enabled, noise=dataclasses.asdict(config.noise))
    timing = module_timing(loop, state)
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
        mesh.export(out / "mesh.ply")
        np.savez(out / "records.npz", **records)
        uncertainty_file.save(out / "uncertainty.npz", loop.mapper.field, state.mapper.params)
        trajectories.write_tum(out / "trajectory.txt", poses)
        trajectories.write_tum(out / "trajectory_est.txt", poses)
        trajectories.write_tum(out / "trajectory_gt.txt", gt_poses)
        image, extent = floor_plan(sensor, resolution=0.03)
        title = f"{scene.name}: {steps} steps, {metrics['trajectory_length_m']:.1f} m, ATE {metrics['ate_rmse_cm']:.1f} cm"
        save_floor_plan(out / "trajectory.png", image, extent, title=title, trajectory=gt_poses[:, :3, 3], estimate=poses[:, :3, 3])
        completion = snapshots if snapshots["steps"] else None
        final = (steps, float(metrics["completion_ratio"])) if completion else None  # the summary's figure beside the snapshots'
        save_curves(out / "curves.png", np.arange(1, steps + 1), records["uncertainty_sum"], completion, title=scene.name, final=final)
        save_slices(out / "slices.png", np.asarray(state.volumes.sdf), np.asarray(state.volumes.uncertainty), scene.bound, title=scene.name)
        metrics["completion_curve"] = snapshots
        (out / "metrics.json").write_text(json.dumps(to_json_ready(metrics), indent=2) + "\n")
        (out / "timing.json").write_text(json.dumps(to_json_ready(timing), indent=2) + "\n")
    return metrics, timing
