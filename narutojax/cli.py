"""Command line: ``narutojax run|demo|map|eval|scene|bench|view``.

Every command prints one clear line and exits non-zero on bad input (a missing dataset, a bad
``--set``), never a deep traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _add_common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data-root", default="", help="dataset root (default: $NARUTOJAX_DATA or ./data)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help="config override, e.g. camera.downsample=4 (repeatable)")


def build_parser() -> argparse.ArgumentParser:
    """The argparse parser of every sub-command."""
    parser = argparse.ArgumentParser(prog="narutojax", description="NARUTO neural active reconstruction in JAX")
    sub = parser.add_subparsers(dest="command", required=True)

    scene = sub.add_parser("scene", help="write a scene's mesh, a top-down preview and one RGB-D pair")
    scene.add_argument("spec", help="procedural:<preset>[:<seed>[:<trait>,...]], replica:<scene>, mp3d:<scene> or a mesh path")
    scene.add_argument("--out", required=True, help="output folder")
    _add_common(scene)

    bench = sub.add_parser("bench", help="print named speed figures")
    bench.add_argument("--json", action="store_true", help="print one JSON object")
    bench.add_argument("--only", default="", help="comma list of groups: render, map, plan (default: all)")

    view = sub.add_parser("view", help="serve an interactive 3D view of a run folder (the viewer extra)")
    view.add_argument("run_dir", help="run folder (config.json, trajectory.txt; mesh.ply, snapshots/, records.npz, uncertainty.npz, metrics.json when present)")
    view.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    view.add_argument("--port", type=int, default=8080, help="port (default 8080; taken: the next free one)")
    view.add_argument("--step", type=int, default=None, help="the step slider's first position (default: the last step)")

    from narutojax import commands

    commands.register(sub, _add_common)
    return parser


def cmd_scene(args) -> int:
    """narutojax scene: write a scene's mesh, top-down preview and one RGB-D pair."""
    import numpy as np

    from narutojax import geometry, scenes
    from narutojax.commands import config_from_args
    from narutojax.scenes.orient import describe
    from narutojax.sim import Sensor
    from narutojax.sim.free_space import sample_free_points
    from narutojax.viz.preview import floor_plan, save_floor_plan, save_rgbd

    cfg = config_from_args(args, args.spec, "demo")
    scene = scenes.load(cfg.scene.spec, cfg.scene)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_scene_mesh(scene, out / "mesh.ply")
    sensor = Sensor(scene, cfg.camera)
    image, extent = floor_plan(sensor)
    save_floor_plan(out / "preview.png", image, extent, title=scene.name)
    try:
        start = sample_free_points(sensor, 1, seed=0)[0]
    except ValueError:  # an open variant (open_ceiling, open_side): any clear point serves for the preview
        start = sample_free_points(sensor, 1, seed=0, min_hit_ratio=0.4)[0]
    centre = np.asarray(scene.bound, np.float64).mean(axis=1)
    target = np.array([centre[0], centre[1], start[2]]) if np.linalg.norm(centre[:2] - start[:2]) > 0.5 else start + np.array([1.0, 0.0, 0.0])
    rgb, depth = sensor.render(np.asarray(geometry.look_at(start, target)))
    save_rgbd(out / "rgbd.png", rgb, depth, title=f"{scene.name} from {np.round(start, 2).tolist()}")
    bound = np.round(np.asarray(scene.bound, np.float64), 3).tolist()
    up = describe(scene.to_world, cfg.scene.up_axis)
    print(f"{scene.name}: {len(scene.vertices)} vertices, {scene.n_faces} faces, colour {scene.color_source}, {up}, bound {bound} -> {out}")
    if cfg.scene.up_axis == "auto":  # the evidence for the applied up, in the input's axes (metres)
        from narutojax.scenes.gravity import estimate_up
        from narutojax.scenes.orient import to_input_frame

        scale = float(np.cbrt(np.linalg.det(np.asarray(scene.to_world, np.float64)[:3, :3])))
        print(estimate_up(to_input_frame(scene.vertices, scene.to_world) * scale, scene.faces).describe())
    return 0


def write_scene_mesh(scene, path) -> None:
    """Write a Scene as a PLY with vertex colours (face / texture colours sampled per vertex)."""
    import numpy as np
    import trimesh

    mesh = trimesh.Trimesh(scene.vertices, scene.faces, process=False)
    if scene.color_source == "vertex":
        mesh.visual.vertex_colors = (np.clip(scene.vertex_colors, 0, 1) * 255).astype(np.uint8)
    elif scene.color_source == "face":
        mesh.visual.face_colors = (np.clip(scene.face_colors, 0, 1) * 255).astype(np.uint8)
    mesh.export(path)


def cmd_view(args) -> int:
    """narutojax view: serve a run folder's 3D view until Ctrl-C."""
    from narutojax.viz.viewer import view_run

    view_run(args.run_dir, host=args.host, port=args.port, step=args.step)
    return 0


def cmd_bench(args) -> int:
    """narutojax bench: print the named speed figures (JSON with --json)."""
    from narutojax import bench

    groups = [g for g in args.only.split(",") if g] or list(bench.GROUPS)
    unknown = [g for g in groups if g not in bench.GROUPS]
    if unknown:
        raise ValueError(f"--only: unknown group(s) {', '.join(unknown)}; known: {', '.join(bench.GROUPS)}")
    figures = bench.run(groups)
    if args.json:
        print(json.dumps(figures, indent=2, sort_keys=True))
    else:
        for key, value in sorted(figures.items()):
            print(f"{key:28s} {value}")
    return 0


def main(argv=None) -> int:
    """Entry point of the ``narutojax`` console script. -> exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    from narutojax import commands
    from narutojax.scenes import SceneError
    from narutojax.viz.run_data import ViewerMissing

    handlers = {"scene": cmd_scene, "bench": cmd_bench, "view": cmd_view, **commands.HANDLERS}
    try:
        if args.command != "bench":  # bench measures compile times
            from narutojax import compile_cache

            compile_cache.enable()
        return int(handlers[args.command](args) or 0)
    except (SceneError, ValueError, FileNotFoundError, ViewerMissing) as err:
        print(f"narutojax {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"narutojax {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
