"""The second real-scans round's checks on open, holey and large scenes (issue 37): executed poses
outside the scene, the mesh of only what was observed against the whole extraction, and the done
rule (``loop.stop_when_done``) replayed on each full-budget run's observed-surface curve.

Each job is one full-budget run (``--steps``, completion snapshots every ``--every`` steps). Per run:
``outside_poses``; ``phantom_area_share`` and the Comp ratio of ``mesh.ply`` (observed only) and of
the whole extraction from the final checkpoint (the control); and for the done rule, P (the first
snapshot after which the run gains less than 0.5 points), the step at which the rule (window,
growth) holds on the run's ``observed_surface_curve``, and the points lost by stopping there (the
snapshot at that step against the last one). Stopping there runs the same steps as the full run up
to it (the rule only reads the curve), so the replay is the stopping run; ``--check-stop`` also
runs one job with ``loop.stop_when_done=true`` to show it.

    python experiments/done_rule.py --scenes "procedural:room:0:open_side;procedural:room:0:open_ceiling,holes" --trials 3 --steps 1000
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from common import markdown_table, parser

from narutojax import config as C
from narutojax import runner
from narutojax.stop_rule import surface_stalled

GAIN_POINTS = 0.5  # P: the first snapshot after which the full run gains less than this


def first_saturated(steps, ratio, gain: float = GAIN_POINTS) -> int | None:
    """P: the first snapshot step after which the completion ratio (%) rises by less than ``gain``
    points to any later snapshot (None: no snapshots)."""
    ratio = np.asarray(ratio, np.float64)
    for k in range(len(steps)):
        if np.all(ratio[k:] - ratio[k] < gain):
            return int(steps[k])
    return None


def rule_step(curve: dict, window: int, growth: float, min_cells: float = 0.0) -> int | None:
    """The first chunk end at which the done rule holds on an observed-surface curve (None: never)."""
    steps, cells = curve["steps"], curve["cells"]
    for k in range(1, len(steps)):
        if surface_stalled(steps[: k + 1], cells[: k + 1], window, growth, min_cells):
            return int(steps[k])
    return None


def ratio_at(steps, ratio, step: int) -> float:
    """The snapshot completion ratio at ``step`` (the last snapshot at or before it)."""
    k = int(np.searchsorted(np.asarray(steps), step, side="right")) - 1
    return float(ratio[max(k, 0)])


def control(config: C.Config, out: Path, poses) -> dict:
    """The whole extraction of a finished run (its final checkpoint): Comp ratio and phantom share."""
    import jax

    from narutojax.eval import observed as obs
    from narutojax.eval.evaluate import evaluate
    from narutojax.ground_truth.distance import MeshDistance
    from narutojax.mapping.mesh import extract_mesh, map_queries

    loop = runner._cached_loop(config, None)
    sensor = loop.host.sensor
    first = runner.start_pose(sensor, config.loop.seed, config.loop, config.planning.agent_radius)
    ckpt = runner._Checkpoints(out)
    state, _ = ckpt.restore(ckpt.latest(), loop.state_template(jax.random.PRNGKey(config.loop.seed), first))
    query, sdf_m = map_queries(loop.mapper.field, state.mapper.params, config.mapping.truncation)
    mesh = extract_mesh(query, loop.mapper.bound, voxel=config.mapping.mesh_voxel, sdf_clip=config.mapping.mesh_sdf_clip)
    scene = sensor.scene
    metrics = evaluate(mesh, scene, poses, config.camera, cull=True, sdf_fn=sdf_m, n_points=config.loop.eval_points, seed=config.loop.seed)
    return {"completion_ratio": metrics["completion_ratio"], "accuracy_cm": metrics["accuracy_cm"], "phantom_area_share": obs.phantom_area_share(mesh, MeshDistance(scene.vertices, scene.faces).distance)}


def run_job(args, spec: str, seed: int) -> dict:
    """One full-budget run and its readings (cached in ``<out>/<name>/reading.json``)."""
    name = f"{spec.replace(':', '_').replace(',', '+')}_s{seed}"
    out = Path(args.out) / name
    reading_file = out / "reading.json"
    if reading_file.is_file():
        return json.loads(reading_file.read_text())
    if args.report_only:
        return {}
    config = C.assemble(spec, args.preset, [*args.overrides, f"loop.snapshot_every={args.every}", "loop.stop_when_done=false"], steps=args.steps, seed=seed)
    result = runner.run(config, out, progress=False)
    m = result.metrics
    snaps = json.loads((out / "checkpoints" / "snapshots.json").read_text())
    reading = dict(
        spec=spec, seed=seed, steps=args.steps, completion_ratio=m["completion_ratio"], accuracy_cm=m["accuracy_cm"],
        outside_poses=m["outside_poses"], gt_collisions=m["gt_collisions"], phantom_area_share=m["phantom_area_share"],
        unobserved_surface_share=m["unobserved_surface_share"], observed_surface_curve=m["observed_surface_curve"],
        snapshots={"steps": snaps["steps"], "ratio": snaps["ratio"]}, code_fingerprint=m.get("code_fingerprint"),
        control=control(config, out, result.poses),
    )
    reading_file.write_text(json.dumps(reading, indent=1) + "\n")
    return reading


def table(readings: list[dict], window: int, growth: float, min_cells: float = 0.0) -> str:
    """The per-run table: outside poses, phantom shares, Comp ratio against the control, and the rule."""
    rows = []
    for r in readings:
        snaps = r["snapshots"]
        if snaps["steps"] and snaps["steps"][-1] != r["steps"]:
            snaps = {"steps": [*snaps["steps"], r["steps"]], "ratio": [*snaps["ratio"], snaps["ratio"][-1]]}
        p = first_saturated(snaps["steps"], snaps["ratio"])
        stop = rule_step(r["observed_surface_curve"], window, growth, min_cells)
        end = stop if stop is not None else r["steps"]
        loss = snaps["ratio"][-1] - ratio_at(snaps["steps"], snaps["ratio"], end)
        rows.append([r["spec"], r["seed"], r["outside_poses"], r["gt_collisions"], f"{100 * r['phantom_area_share']:.2f}", f"{100 * r['control']['phantom_area_share']:.2f}",
                     f"{100 * r['unobserved_surface_share']:.1f}", f"{r['completion_ratio']:.2f}", f"{r['control']['completion_ratio']:.2f}", p, stop if stop is not None else "-",
                     "-" if stop is None or p is None else stop - p, f"{loss:.2f}"])
    header = ["scene", "seed", "outside poses", "GT coll.", "phantom % (mesh)", "phantom % (whole)", "unobserved %", "Comp ratio (mesh)", "Comp ratio (whole)", "P", "rule stops", "stop - P", "points lost"]
    return markdown_table(header, rows)


def main(argv=None) -> int:
    p = parser("done_rule", "procedural:room:0:open_side;procedural:room:0:open_ceiling,holes;procedural:apartment:0:open_ceiling", 1000, 3)
    p.add_argument("--every", type=int, default=50, help="completion snapshot every this many steps")
    args = p.parse_args(argv)
    specs = [s for s in args.scenes.split(";") if s]  # ';' between specs: a spec's traits hold commas
    readings = [r for spec in specs for seed in range(args.trials) if (r := run_job(args, spec, seed))]
    base = C.LoopConfig()
    text = table(readings, base.done_window, base.done_growth, base.done_cells)
    notes = (f"done rule: loop.done_window={base.done_window}, loop.done_cells={base.done_cells}, loop.done_growth={base.done_growth}; "
             f"P: the first snapshot after which the full run gains < {GAIN_POINTS} points")
    (Path(args.out) / "table.md").write_text(text + "\n\n" + notes + "\n")
    print(text + "\n\n" + notes)
    return 0


if __name__ == "__main__":
    sys.exit(main())
