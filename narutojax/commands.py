"""The run / demo / map / eval commands of the CLI (registered by ``narutojax.cli``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

HANDLERS: dict = {}


def register(sub, add_common) -> None:
    """Add this module's sub-commands to the CLI's sub-parser set."""
    passive = sub.add_parser("map", help="passive mapping along a trajectory (the tracking-disabled baseline), or of a recorded RGB-D sequence")
    passive.add_argument("spec", nargs="?", default=None, help="scene spec (not with --sequence)")
    passive.add_argument("--sequence", default=None, metavar="DIR", help="map a recorded RGB-D sequence instead of a scene: a TUM RGB-D folder or NICE-SLAM Replica frames (narutojax.sequences)")
    passive.add_argument("--trajectory", default=None, help="orbit (default), closed_orbit (whole laps and turns: ends where and as it began), lawnmower, or a TUM / 4x4 pose file (not with --sequence)")
    passive.add_argument("--steps", type=int, default=None, help="frames to map (default: 400; a sequence's: all)")
    passive.add_argument("--out", required=True, help="output folder")
    passive.add_argument("--preset", default="demo", choices=["replica", "mp3d", "demo", "debug"], help="config preset")
    passive.add_argument("--active-rays", dest="active_rays", action="store_true", default=None, help="active ray sampling on")
    passive.add_argument("--no-active-rays", dest="active_rays", action="store_false", help="active ray sampling off")
    passive.add_argument("--tracking", action="store_true", help="Neural SLAM: track every frame's pose with the map frozen (tracking.enabled=true)")
    add_common(passive)
    HANDLERS["map"] = cmd_map
    _add_run_parser(sub, add_common)


def config_from_args(args, spec: str | None, preset: str | None, **loop_fields):
    """A command's Config: ``config.assemble`` of the spec and preset, the ``loop_fields`` flags and
    the ``--set`` overrides, after ``--data-root`` (as ``scene.data_root``, so an explicit
    ``--set scene.data_root=...`` wins)."""
    from narutojax.config import assemble

    return assemble(spec, preset, command_overrides(args), **loop_fields)


def command_overrides(args) -> list[str]:
    """A command's config overrides: ``--data-root`` as ``scene.data_root``, then the ``--set`` ones."""
    data_root = getattr(args, "data_root", "")
    return [*([f"scene.data_root={data_root}"] if data_root else []), *getattr(args, "overrides", [])]


def run_folder_config(args, run_dir):
    """A finished run folder's Config: its config.json with the command's ``--data-root`` and ``--set``
    overrides (``narutojax eval RUN --set loop.eval_points=...``). ValueError names a bad override."""
    from narutojax import config as C

    return C.override(C.load(Path(run_dir) / "config.json"), command_overrides(args))


def parse_start(text: str) -> tuple:
    """--start 'x,y,z[,yaw_deg]' -> a tuple of 3 or 4 floats (argparse reports a bad value with this message)."""
    import argparse

    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) not in (3, 4):
        raise argparse.ArgumentTypeError(f"--start must be x,y,z or x,y,z,yaw_deg (metres, degrees), got {text!r}")
    return values


def cmd_map(args) -> int:
    """narutojax map: passive mapping along a trajectory, or of a recorded sequence; prints the metrics."""
    from narutojax.passive import run_passive, run_sequence

    if args.steps is not None and args.steps < 1:
        raise ValueError(f"--steps must be >= 1, got {args.steps}")
    if (args.spec is None) == (args.sequence is None):
        raise ValueError("give a scene spec or --sequence DIR (one of them)")
    if args.sequence is not None and args.trajectory is not None:
        raise ValueError("--trajectory is for a scene; a sequence brings its own poses")
    cfg = config_from_args(args, args.spec, args.preset)
    if args.tracking:
        from narutojax.config import override

        cfg = override(cfg, ["tracking.enabled=true"])
    if args.sequence is not None:
        metrics = run_sequence(cfg, args.sequence, args.out, steps=args.steps, active_rays=args.active_rays)
        keys = ("ate_rmse_cm", "ate_rmse_aligned_cm", "rpe_trans_cm", "rpe_rot_deg", "trajectory_length_m", "mapping_wall_s", "steps", "mesh_metrics")
    else:
        metrics = run_passive(cfg, args.trajectory or "orbit", 400 if args.steps is None else args.steps, args.out, active_rays=args.active_rays)
        keys = ("accuracy_cm", "completion_cm", "completion_ratio", "mad_cm", "ate_rmse_cm", "ate_rmse_aligned_cm", "trajectory_length_m", "mapping_wall_s")
    print(json.dumps({k: metrics.get(k) for k in keys}, indent=2))
    return 0


def _add_run_parser(sub, add_common) -> None:
    run = sub.add_parser("run", help="active reconstruction of a scene")
    run.add_argument("spec", help="scene spec, e.g. replica:office0, procedural:office")
    run.add_argument("--preset", default=None, choices=["replica", "mp3d", "demo", "debug"], help="config preset (default: from the spec)")
    run.add_argument("--steps", type=int, default=None, help="active steps (default: the preset's)")
    run.add_argument("--seed", type=int, default=None, help="seed of the first trial")
    run.add_argument("--trials", type=int, default=None, help="trials, seeds seed .. seed + trials - 1")
    run.add_argument("--ablation", default=None, choices=["", "no-active-rays", "uncertainty-net"], help="the paper's ablations")
    run.add_argument("--out", default=None, help="run folder (default: runs/<scene>)")
    run.add_argument("--resume", action="store_true", help="continue the run in --out from its latest checkpoint")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    run.add_argument("--start", default=None, type=parse_start, metavar="X,Y,Z[,YAW]", help="start pose in metres (yaw in degrees about +z from +x); default: sampled from the seed")
    _add_viewer_args(run)
    add_common(run)
    demo = sub.add_parser("demo", help="the demo preset on a built-in scene, then a summary")
    demo.add_argument("--out", default="runs/demo", help="run folder")
    demo.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_viewer_args(demo)
    add_common(demo)
    ev = sub.add_parser("eval", help="evaluate a finished run folder against its GT mesh")
    ev.add_argument("run_dir", help="run folder with mesh.ply, trajectory.txt and config.json")
    ev.add_argument("--gt", default=None, help="GT mesh file (default: the run's scene)")
    ev.add_argument("--cull", dest="cull", action="store_true", default=True, help="cull the reconstruction by the run's cameras (default)")
    ev.add_argument("--no-cull", dest="cull", action="store_false", help="evaluate the uncropped reconstruction")
    ev.add_argument("--gt-cull", action="store_true", help="fair GT (loaded scans): only the GT surface seen within camera.far from the free space reachable from the run's start")
    ev.add_argument("--export-frame", default=None, choices=["input"], help="also write mesh_input.ply and trajectory_input.txt in the input mesh's own frame and units")
    add_common(ev)
    HANDLERS.update(run=cmd_run, demo=cmd_demo, eval=cmd_eval)


def _add_viewer_args(parser) -> None:
    parser.add_argument("--viewer", action="store_true", help="serve a live 3D view of the run, updated after each chunk (the viewer extra)")
    parser.add_argument("--viewer-port", type=int, default=8080, help="port of the live view on 127.0.0.1 (default 8080; taken: the next free one)")


def live_viewer(args):
    """The LiveViewer that ``--viewer`` asks for (None without it); a clear error without the extra."""
    if not getattr(args, "viewer", False):
        return None
    from narutojax.viz.viewer import LiveViewer

    return LiveViewer(port=args.viewer_port)


def keep_serving(viewer) -> None:
    """After a ``--viewer`` run: keep the view up until Ctrl-C (nothing without a viewer)."""
    if viewer is None:
        return
    from narutojax.viz.viewer import serve_until_interrupt

    serve_until_interrupt(f"narutojax: the run is done; its view stays at {viewer.viewer.url} (Ctrl-C to stop)", viewer.close)


def export_input_frame(run_dir, recon, poses, to_world) -> None:
    """Write the run's mesh and trajectory in the input mesh's frame and units (the inverse of the
    scene's applied ``to_world`` (4, 4)): ``mesh_input.ply``, ``trajectory_input.txt`` (TUM)."""
    import trimesh

    from narutojax import trajectories
    from narutojax.scenes import orient

    mesh = trimesh.Trimesh(orient.to_input_frame(np.asarray(recon.vertices), to_world), np.asarray(recon.faces), process=False)
    if getattr(recon.visual, "kind", None) == "vertex":
        mesh.visual.vertex_colors = recon.visual.vertex_colors
    mesh.export(Path(run_dir) / "mesh_input.ply")
    trajectories.write_tum(Path(run_dir) / "trajectory_input.txt", orient.poses_to_input_frame(poses, to_world))


def cmd_run(args) -> int:
    """narutojax run: active reconstruction, one run per trial; prints a summary table."""
    cfg = config_from_args(args, args.spec, args.preset, ablation=args.ablation, steps=args.steps, seed=args.seed, trials=args.trials, start=args.start)
    out = args.out or f"runs/{args.spec.replace(':', '_').replace('/', '_')}"
    viewer = live_viewer(args)
    results = run_trials(cfg, out, resume=args.resume, progress=not args.no_progress, viewer=viewer)
    print(summary_table(results))
    keep_serving(viewer)
    return 0


def run_trials(cfg, out: str, resume: bool = False, progress: bool = True, viewer=None) -> list:
    """One run per trial (seeds seed .. seed + trials - 1), one after another (viewer: a live viewer
    each shows in turn, or None); -> RunResults."""
    import dataclasses
    from pathlib import Path

    from narutojax.runner import run

    trials = max(1, cfg.loop.trials)
    results = []
    for trial in range(trials):
        trial_cfg = dataclasses.replace(cfg, loop=dataclasses.replace(cfg.loop, seed=cfg.loop.seed + trial, trials=1))
        folder = Path(out) if trials == 1 else Path(out) / f"trial_{trial}"
        results.append(run(trial_cfg, folder, resume=resume, progress=progress, viewer=viewer))
    return results


def summary_table(results) -> str:
    """A Markdown summary of runs: the paper's metrics, trajectory, collisions and time."""
    lines = [
        "| run | Acc (cm) | Comp (cm) | Comp ratio (%) | MAD (cm) | path (m) | GT collisions | refused moves | wall (s) | peak mem (GB) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for res in results:
        m = res.metrics
        lines.append(
            f"| {res.out_dir} | {m.get('accuracy_cm', float('nan')):.2f} | {m.get('completion_cm', float('nan')):.2f} | "
            f"{m.get('completion_ratio', float('nan')):.2f} | {m.get('mad_cm', float('nan')):.2f} | {m.get('trajectory_length_m', 0):.1f} | "
            f"{m.get('gt_collisions', 0)} | {m.get('gt_refused_moves', 0)} | {m.get('wall_time_s', 0):.0f} | {m.get('peak_memory_gb', 0):.2f} |"
        )
    return "\n".join(lines)


def cmd_demo(args) -> int:
    """narutojax demo: the demo preset on its built-in scene; prints the summary and timing."""
    from narutojax.runner import run

    cfg = config_from_args(args, None, "demo")
    viewer = live_viewer(args)
    result = run(cfg, args.out, progress=not args.no_progress, viewer=viewer)
    print(summary_table([result]))
    timing = result.timing
    keys = ("sim_ms_per_frame", "mapping_update_ms", "planning_step_ms", "goal_search_ms", "rrt_plan_ms", "gt_collision_ms", "loop_ms_per_step")
    print("timing (ms): " + ", ".join(f"{k}={timing[k]:.1f}" for k in keys if k in timing))
    if "viewer_s" in timing:
        print(f"live viewer: {timing['viewer_s']:.2f} s of host time, {100 * timing['viewer_share']:.2f} % of the wall time")
    print(f"outputs in {args.out}: config.json mesh.ply uncertainty.npz trajectory.txt trajectory.png curves.png slices.png metrics.json timing.json records.npz")
    keep_serving(viewer)
    return 0


def cmd_eval(args) -> int:
    """narutojax eval: evaluate a finished run folder; writes eval.json and prints a table."""
    from pathlib import Path

    import trimesh

    from narutojax import scenes, trajectories
    from narutojax.eval.evaluate import evaluate
    from narutojax.eval.report import markdown_table, write_metrics_json

    run_dir = Path(args.run_dir)
    for name in ("config.json", "mesh.ply", "trajectory.txt"):
        if not (run_dir / name).is_file():
            raise FileNotFoundError(f"{run_dir}: no {name}; expected a finished run folder")
    cfg = run_folder_config(args, run_dir)
    scene = scenes.load(args.gt, cfg.scene) if args.gt else scenes.load(cfg.scene.spec, cfg.scene)
    recon = trimesh.load(run_dir / "mesh.ply", force="mesh", process=False)
    poses = trajectories.read_poses(run_dir / "trajectory.txt")
    metrics = evaluate(recon, scene, poses, cfg.camera, cull=args.cull, gt_cull=args.gt_cull, n_points=cfg.loop.eval_points, agent_radius=cfg.planning.agent_radius)
    write_metrics_json(metrics, run_dir / "eval.json")
    if args.export_frame == "input":
        export_input_frame(run_dir, recon, poses, scene.to_world)
    print(markdown_table([(str(run_dir), metrics)], gt_label=metrics["gt"]))
    return 0
