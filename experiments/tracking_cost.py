"""What tracking costs an active run, split into pose error and path change (the active-SLAM issue's
first item).

Per scene and seed, three runs of the same config:
- ``tracked``: the active run with tracking on (``tracking.enabled=true``; any ``--set`` noise applies);
- ``replayed``: the tracked run's TRUE path replayed through the same loop step with tracking and noise
  off (``planning.replay``), so its frames are the tracked run's, taken at the same poses, drawn with
  the same keys, and stored at the true poses: tracked - replayed is the cost of the pose error;
- ``true_poses``: the active run with tracking and noise off: replayed - true_poses is the cost of the
  different path the tracked agent flew (its plans were made on a map built at estimated poses).

Each run's Comp ratio, Acc and ATE go to ``<out>/<scene>_s<seed>/<run>.json``; a rerun resumes from
them. The table gives the means with 95 % intervals over the seeds and the paired differences.

    python experiments/tracking_cost.py --scenes procedural:office --trials 5 --steps 300
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
from common import markdown_table, parser, summarise

from narutojax import config as C
from narutojax import runner, scenes
from narutojax.planning.replay import replay_factory
from narutojax.run_parts import RunParts
from narutojax.sim.simulator import scene_simulator

RUNS = ("tracked", "replayed", "true_poses")
KEYS = ("completion_ratio", "accuracy_cm", "ate_rmse_cm", "gt_collisions", "trajectory_length_m")


def untracked(config: C.Config) -> C.Config:
    """``config`` with tracking and actuation noise off (the true poses are the agent's)."""
    noise = dataclasses.replace(config.noise, translation_std=0.0, rotation_std_deg=0.0, translation_std_per_m=0.0, rotation_std_per_deg=0.0)
    return dataclasses.replace(config, tracking=dataclasses.replace(config.tracking, enabled=False), noise=noise)


def replay_true_path(config: C.Config, gt_poses: np.ndarray, out: Path) -> dict:
    """The replay of a run's true poses (T + 1, 4, 4; T steps take frames at the first T) with tracking
    and noise off. -> its metrics."""
    cfg = untracked(config)
    scene = scenes.load(cfg.scene.spec, cfg.scene)
    simulator = scene_simulator(cfg, scene)
    try:
        path = np.asarray(gt_poses, np.float32)[: cfg.loop.steps]
        parts = RunParts(simulator=simulator, planner_factory=replay_factory(path), first_pose=path[0], scene=scene, metrics={"mode": "replayed_true_path"})
        return runner.run(cfg, out, progress=False, parts=parts).metrics
    finally:
        simulator.close()


def run_job(args, spec: str, seed: int) -> dict:
    """The three runs of one scene and seed (each cached as ``<run>.json``). -> {run: readings}."""
    folder = Path(args.out) / f"{spec.replace(':', '_').replace(',', '+')}_s{seed}"
    cached = {name: json.loads((folder / f"{name}.json").read_text()) for name in RUNS if (folder / f"{name}.json").is_file()}
    if len(cached) == len(RUNS) or args.report_only:
        return cached
    base = C.assemble(spec, args.preset, [*args.overrides, "loop.stop_when_done=false"], steps=args.steps, seed=seed)
    tracked_cfg = C.override(base, ["tracking.enabled=true"])
    readings = dict(cached)
    if "tracked" not in readings or "replayed" not in readings:
        result = runner.run(tracked_cfg, folder / "tracked", progress=False)
        readings["tracked"] = {k: result.metrics.get(k) for k in KEYS}
        replayed = replay_true_path(tracked_cfg, result.gt_poses, folder / "replayed")  # once: a comprehension over KEYS would run it per key
        readings["replayed"] = {k: replayed.get(k) for k in KEYS}
    if "true_poses" not in readings:
        true_poses = runner.run(untracked(base), folder / "true_poses", progress=False).metrics
        readings["true_poses"] = {k: true_poses.get(k) for k in KEYS}
    for name in RUNS:
        (folder / f"{name}.json").write_text(json.dumps(readings[name], indent=1) + "\n")
    return readings


def table(results: dict) -> str:
    """Per scene: each run's Comp ratio and ATE over the seeds, and the paired differences."""
    rows = []
    for spec, by_seed in results.items():
        seeds = sorted(s for s, r in by_seed.items() if len(r) == len(RUNS))
        comp = {name: np.array([by_seed[s][name]["completion_ratio"] for s in seeds]) for name in RUNS}
        ate = {name: np.array([by_seed[s][name]["ate_rmse_cm"] or 0.0 for s in seeds]) for name in RUNS}
        for name in RUNS:
            rows.append([spec, name, len(seeds), summarise(comp[name]).cell(), summarise(ate[name]).cell()])
        rows.append([spec, "pose error: tracked - replayed", len(seeds), summarise(comp["tracked"] - comp["replayed"]).cell(), ""])
        rows.append([spec, "path change: replayed - true_poses", len(seeds), summarise(comp["replayed"] - comp["true_poses"]).cell(), ""])
        rows.append([spec, "tracking: tracked - true_poses", len(seeds), summarise(comp["tracked"] - comp["true_poses"]).cell(), ""])
    return markdown_table(["scene", "run", "seeds", "Comp ratio (%)", "ATE (cm)"], rows)


def main(argv=None) -> int:
    args = parser("tracking_cost", "procedural:office", 300, 5).parse_args(argv)
    specs = [s for s in args.scenes.split(",") if s]
    results = {spec: {seed: run_job(args, spec, seed) for seed in range(args.trials)} for spec in specs}
    text = table(results)
    Path(args.out).mkdir(parents=True, exist_ok=True)
    (Path(args.out) / "table.md").write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
