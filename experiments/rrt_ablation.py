"""The paper's E-RRT runtime table (supplementary, "RRT Runtime Analysis"): RRT, w/o direct line,
w/o fast tree, E-RRT -- time per plan, nodes, iterations, success rate -- over seeded start/goal
pairs in the free space of procedural presets, planned on their ground-truth SDF volume (0.1 m).

    python experiments/rrt_ablation.py --presets room,apartment --pairs 50
    python experiments/rrt_ablation.py --variants E-RRT --pairs 100 --name errt_validation   # path checks

Every variant gets the same budget (--max-iters, --max-nodes). Time, nodes and iterations are
means over the successful plans (as the paper's evaluation records only valid plans), the time
median over all plans is given too. Every returned path is checked: each segment at 1 cm
against the SDF it was planned on (clearance must exceed the agent radius) and against the exact
distance to the GT mesh (the "GT" columns: segments closer than the agent radius, and the
smallest clearance). Writes Markdown + CSV under experiments/results/rrt_ablation/.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT.parent))

from common import RESULTS, write_table  # noqa: E402

from narutojax import scenes  # noqa: E402
from narutojax.config import PlanningConfig  # noqa: E402
from narutojax.ground_truth.distance import MeshSDF, gt_volumes  # noqa: E402
from narutojax.planning import rrt  # noqa: E402
from narutojax.planning.volumes import sdf_at  # noqa: E402
from narutojax.scenes.layout_space import sample_free_points  # noqa: E402
from narutojax.sim import Sensor  # noqa: E402

VARIANTS = {
    "RRT": dict(rrt_direct_line=False, rrt_fast_tree=False),
    "w/o direct line": dict(rrt_direct_line=False, rrt_fast_tree=True),
    "w/o fast tree": dict(rrt_direct_line=True, rrt_fast_tree=False),
    "E-RRT": dict(rrt_direct_line=True, rrt_fast_tree=True),
}
PAPER = {
    "RRT": (19e3, 19e3, 28e3),
    "w/o direct line": (17e3, 20e3, 21e3),
    "w/o fast tree": (16.00, 44.17, 2.56),
    "E-RRT": (5.77, 16.70, 1.19),
}


@jax.jit
def _sdf_values(vol, points):
    return jax.vmap(lambda p: sdf_at(vol, p))(points)


def path_samples(path: np.ndarray, spacing: float = 0.01) -> list[np.ndarray]:
    """Points every ``spacing`` (or closer) along each segment of a path (K, 3)."""
    out = []
    for a, b in zip(path[:-1], path[1:]):
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / spacing)) + 1)
        out.append(a[None] + np.linspace(0.0, 1.0, n)[:, None] * (b - a)[None])
    return out


def check_path(vol, mesh: MeshSDF, sensor, path: np.ndarray, radius: float) -> tuple[int, int, int, int, float]:
    """(segments, segments colliding on the map, segments closer than radius to the GT mesh, of
    those the ones the simulator's segment_free also refuses, min GT clearance) of one path."""
    segs = path_samples(path)
    pts = np.concatenate(segs).astype(np.float32)
    pad = -len(pts) % 4096
    values = np.asarray(_sdf_values(vol, jnp.asarray(np.concatenate([pts, np.repeat(pts[:1], pad, axis=0)]))))[: len(pts)]
    gt = mesh.distance(pts)
    bounds = np.cumsum([0] + [len(s) for s in segs])
    map_bad = sum(int(values[a:b].min() <= radius) for a, b in zip(bounds[:-1], bounds[1:]))
    gt_bad = [k for k, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])) if gt[a:b].min() < radius]
    refused = sum(int(not sensor.segment_free(path[k], path[k + 1], radius=radius)) for k in gt_bad)
    return len(segs), map_bad, len(gt_bad), refused, float(gt.min())


def run_preset(preset: str, n_pairs: int, seed: int, base: PlanningConfig, variants: list[str]) -> list[list]:
    scene = scenes.load(f"procedural:{preset}")
    t0 = time.perf_counter()
    vol = gt_volumes(scene, base.voxel)
    mesh = MeshSDF(scene.vertices, scene.faces)
    sensor = Sensor(scene, threads=1)
    print(f"{preset}: GT volume {vol.shape} in {time.perf_counter() - t0:.1f} s", flush=True)
    points = sample_free_points(scene, 2 * n_pairs, seed=seed, clearance=0.3)
    starts, goals = points[:n_pairs], points[n_pairs:]
    rows = []
    for name in variants:
        cfg = dataclasses.replace(base, **VARIANTS[name])
        jax.block_until_ready(rrt.plan(jax.random.PRNGKey(0), vol, starts[0], goals[0], cfg))  # compile
        ms, nodes, iters, ok = [], [], [], []
        n_seg, map_bad, gt_bad, refused, clear = 0, 0, 0, 0, np.inf
        for i in range(n_pairs):
            t = time.perf_counter()
            res = jax.block_until_ready(rrt.plan(jax.random.PRNGKey(seed * 1000 + i), vol, starts[i], goals[i], cfg))
            ms.append((time.perf_counter() - t) * 1e3)
            ok.append(bool(res.success))
            nodes.append(int(res.n_nodes))
            iters.append(int(res.iterations))
            if ok[-1]:
                n, m, g, r, c = check_path(vol, mesh, sensor, np.asarray(res.path)[: int(res.path_length)], cfg.agent_radius)
                n_seg, map_bad, gt_bad, refused, clear = n_seg + n, map_bad + m, gt_bad + g, refused + r, min(clear, c)
        ok_a = np.array(ok)
        mean = lambda v, m=ok_a: float(np.mean(np.asarray(v)[m])) if m.any() else float("nan")
        rows.append(
            [
                preset,
                name,
                mean(ms),
                float(np.median(ms)),
                mean(nodes),
                mean(iters),
                float(100.0 * ok_a.mean()),
                n_seg,
                map_bad,
                f"{gt_bad} ({refused})",
                100.0 * clear,
            ]
        )
        print(f"  {name}: {rows[-1][2:]}", flush=True)
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description="E-RRT runtime ablation (the paper's supplementary table)")
    p.add_argument("--presets", default="room,apartment", help="comma list of procedural presets")
    p.add_argument("--pairs", type=int, default=50, help="start/goal pairs per preset")
    p.add_argument("--seed", type=int, default=0, help="pair sampling / planning seed")
    p.add_argument("--max-iters", type=int, default=20000, help="iteration budget of every variant")
    p.add_argument("--max-nodes", type=int, default=32768, help="node capacity of every variant")
    p.add_argument("--variants", default=",".join(VARIANTS), help="comma list of: " + ", ".join(VARIANTS))
    p.add_argument("--margin", type=float, default=PlanningConfig().collision_margin, help="planning.collision_margin (metres)")
    p.add_argument("--name", default="rrt_ablation", help="table file name")
    p.add_argument("--out", default=str(RESULTS / "rrt_ablation"), help="output folder")
    args = p.parse_args()
    variants = [v for v in args.variants.split(",") if v]
    for v in variants:
        if v not in VARIANTS:
            raise SystemExit(f"unknown variant {v!r}; choose from {', '.join(VARIANTS)}")
    base = dataclasses.replace(
        PlanningConfig(), collision_margin=args.margin, rrt_max_iters=args.max_iters, rrt_max_nodes=args.max_nodes, max_path_len=4096)
    rows = []
    for preset in [s for s in args.presets.split(",") if s]:
        rows += run_preset(preset, args.pairs, args.seed, base, variants)
    for name in variants:
        t, n, s = PAPER[name]
        rows.append(["paper (Replica room0, V100)", name, t, "", n, s, "", "", "", "", ""])
    header = [
        "scene",
        "method",
        "time ms (mean, ok)",
        "time ms (median, all)",
        "nodes",
        "iterations",
        "success %",
        "segments",
        "map-colliding segments (1 cm)",
        "GT segments < radius (simulator agrees)",
        "min GT clearance cm",
    ]
    notes = (
        f"{args.pairs} seeded start/goal pairs per preset (procedural sample_free_points, >= 0.3 m from geometry, seed {args.seed}); "
        f"collision margin {args.margin * 100:g} cm over the {base.agent_radius * 100:g} cm agent radius; budget {args.max_iters} iterations, {args.max_nodes} nodes for every variant; the GT SDF volume at 0.1 m; "
        "one CPU run on 2 shared cores (jitted, after compile). Paths checked at 1 cm against the planning SDF and the exact GT mesh "
        "distance; segments closer than the agent radius to the mesh are re-checked with the simulator's Sensor.segment_free."
    )
    write_table(Path(args.out), args.name, header, rows, notes)


if __name__ == "__main__":
    main()
