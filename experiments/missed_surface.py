"""Where a run's completion goes: the GT surface the reconstruction misses, split by cause.

    python experiments/missed_surface.py RUN [RUN ...] [--points 100000] [--step N] [--distance p2m|p2p]

For each finished run folder: GT surface samples farther than the threshold (5 cm) from the culled
reconstruction (the protocol of ``narutojax eval``: culled by every 2nd pose of trajectory.txt
against the reconstruction's own depth, eps 3 cm) are split into
- never seen: no run camera saw the sample (GT ray cast from every true pose, trajectory_gt.txt
  where the run has one, within ``camera.far``):
  exploration;
- seen, culled: a camera saw it and the uncropped reconstruction lies within the threshold, but
  the culling removed that part (the reconstruction occludes itself there, e.g. a table top a few
  cm too wide hides the chair under it): the evaluation's occlusion test;
- seen, missed: seen, and the reconstruction is off by more than the threshold: mapping.
Each is broken down by surface orientation and by height. Distances from a GT sample to the
reconstruction are exact point-to-mesh distances by default (``--distance p2m``, the ``p2m`` columns
of ``eval``); ``--distance p2p`` measures them to random samples of the reconstruction as the paper's
Comp ratio does, where on a large scene the gaps between those samples (the evaluation's sampling
ceiling) land in "culled" and "seen, missed" as noise. Writes missed_surface.json and
missed_surface.png (top and side views: never seen red, seen-missed blue, culled green) into the
run folder and prints a table.

With ``--step N`` it splits the run's completion snapshot at step N instead (snapshots/mesh_N.ply,
the 5 cm mesh that the completion curve scores uncropped, so nothing is culled) against the poses of
steps 0-N; the files are then missed_surface_N.json / .png. That tells exploration from mapping lag at
a point of the curve.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import trimesh

from narutojax import config as C
from narutojax import scenes, trajectories
from narutojax.eval.cull import cull_mesh, observe_vertices, sensor_caster
from narutojax.eval.metrics import faces_with_area, nearest_distances, sample_surface
from narutojax.eval.snapshots import snapshot_mesh_path
from narutojax.ground_truth.distance import MeshDistance

DISTANCES = ("p2m", "p2p")


def distances_to(points: np.ndarray, mesh, distance: str, n_samples: int, seed: int) -> np.ndarray:
    """Distance of each point (N, 3) to ``mesh`` (trimesh): exact to its faces (p2m; exact below
    0.5 m, an upper bound beyond, ``MeshDistance``) or to ``n_samples`` random samples of its surface
    (p2p). A mesh without faces of area gives inf. -> (N,) metres."""
    if distance not in DISTANCES:
        raise ValueError(f"missed_surface: distance must be one of {DISTANCES}, got {distance!r}")
    vertices, faces = faces_with_area(mesh, "missed_surface reconstruction")
    if len(faces) == 0:
        return np.full(len(points), np.inf)
    if distance == "p2m":
        return MeshDistance(vertices, faces).distance(points)
    return nearest_distances(points, sample_surface(mesh, n_samples, seed))


def split_missed(run_dir: Path, n_points: int, threshold: float = 0.05, seed: int = 0, step: int | None = None, distance: str = "p2m") -> tuple[dict, dict]:
    """step: None for the final mesh (culled as eval does), or a snapshot's step (its uncropped
    mesh, the poses of steps 0..step); distance: p2m (exact) or p2p (to 2 * n_points samples of the
    reconstruction, the paper's way).
    -> (summary dict of shares in % of the GT surface, arrays: points (N, 3), normals (N, 3) and
    the never_seen / culled / mapping (N,) bool masks)."""
    cfg = C.load(run_dir / "config.json")
    scene = scenes.load(cfg.scene.spec, cfg.scene)
    poses = trajectories.read_poses(run_dir / "trajectory.txt")  # what narutojax eval culls with (estimated where tracked)
    true_poses = trajectories.read_poses(run_dir / "trajectory_gt.txt") if (run_dir / "trajectory_gt.txt").is_file() else poses
    mesh_path = run_dir / "mesh.ply" if step is None else snapshot_mesh_path(run_dir, step)
    if not mesh_path.is_file():
        raise SystemExit(f"{run_dir}: no mesh.ply; expected a finished run folder" if step is None else f"{mesh_path}: not found (snapshots are written with --set loop.snapshot_every=K)")
    if step is not None:  # an active run observes its start pose before step 1; a passive map's step k is its k-th frame
        true_poses = true_poses[: step + 1 if (run_dir / "records.npz").is_file() else step]
    recon = trimesh.load(mesh_path, force="mesh", process=False)
    gt = trimesh.Trimesh(np.asarray(scene.vertices), np.asarray(scene.faces), process=False)
    points, face = trimesh.sample.sample_surface(gt, n_points, seed=seed)
    normals = gt.face_normals[face]
    d_whole = distances_to(points, recon, distance, 2 * n_points, seed)
    if step is None:
        d_culled = distances_to(points, cull_mesh(recon, poses, cfg.camera, every=2), distance, 2 * n_points, seed)
    else:
        d_culled = d_whole  # the curve scores snapshots uncropped
    caster, close = sensor_caster(np.asarray(scene.vertices), np.asarray(scene.faces), cfg.camera)
    try:
        _, seen = observe_vertices(points, true_poses, cfg.camera, caster, eps=0.03, far=cfg.camera.far)  # what the camera really saw
    finally:
        close()
    missed = d_culled > threshold
    masks = {"never_seen": missed & ~seen, "culled": missed & seen & (d_whole <= threshold), "mapping": missed & seen & (d_whole > threshold)}
    share = lambda m: round(100.0 * float(np.mean(m)), 2)
    up = normals[:, 2]
    groups = {"up-facing": up > 0.7, "down-facing": up < -0.7, "vertical": np.abs(up) <= 0.7}
    z = points[:, 2] - points[:, 2].min()
    for lo in np.arange(0.0, z.max() + 1e-9, 0.5):
        groups[f"height {lo:.1f}-{lo + 0.5:.1f} m"] = (z >= lo) & (z < lo + 0.5)
    summary = {
        "run": str(run_dir), "step": step, "points": int(n_points), "distance": distance, "threshold_cm": 100 * threshold,
        "completion_ratio": share(~missed), "seen_by_run_cameras": share(seen), "uncropped_recon_completion": share(d_whole <= threshold),
        **{k: share(m) for k, m in masks.items()},
        "by_group": {g: {"share_of_gt": share(gm), **{k: share(m & gm) for k, m in masks.items()}} for g, gm in groups.items()},
    }
    return summary, {"points": points, "normals": normals, **masks}


def plot(path: Path, arrays: dict) -> None:
    """Top (x, y) and side (x, z) views of the GT samples with the three kinds of missed surface."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 5))
    points = arrays["points"]
    for ax, (i, j) in zip(fig.subplots(1, 2), ((0, 1), (0, 2))):
        ax.scatter(points[::5, i], points[::5, j], s=0.2, c="lightgray")
        for key, colour in (("never_seen", "red"), ("mapping", "blue"), ("culled", "green")):
            m = arrays[key]
            ax.scatter(points[m, i], points[m, j], s=1, c=colour, label=key.replace("_", " "))
        ax.set_aspect("equal")
        ax.set_xlabel("xyz"[i] + " (m)")
        ax.set_ylabel("xyz"[j] + " (m)")
    ax.legend(loc="upper right", markerscale=6)
    fig.savefig(path, dpi=90, bbox_inches="tight")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", help="finished run folders")
    p.add_argument("--points", type=int, default=100_000, help="GT surface samples")
    p.add_argument("--step", type=int, default=None, help="split the completion snapshot of this step (uncropped) instead of the final mesh")
    p.add_argument("--distance", choices=DISTANCES, default="p2m", help="GT sample to reconstruction: exact point-to-mesh (p2m) or to its random samples (p2p, the paper's)")
    args = p.parse_args()
    print(f"| run | Comp ratio (%, {args.distance}) | never seen (%) | seen, culled (%) | seen, missed (%) | uncropped recon (%) |")
    print("|---|---|---|---|---|---|")
    for run in args.runs:
        run_dir = Path(run)
        summary, arrays = split_missed(run_dir, args.points, step=args.step, distance=args.distance)
        stem = "missed_surface" if args.step is None else f"missed_surface_{args.step}"
        (run_dir / f"{stem}.json").write_text(json.dumps(summary, indent=1))
        plot(run_dir / f"{stem}.png", arrays)
        s = summary
        print(f"| {run} | {s['completion_ratio']} | {s['never_seen']} | {s['culled']} | {s['mapping']} | {s['uncropped_recon_completion']} |")


if __name__ == "__main__":
    main()
