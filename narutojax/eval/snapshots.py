"""Completion snapshots during a run: a coarse mesh of the current map and its completion ratio
(the paper's Grid-vs-Net curve; timing.json's snapshot row), shared by active and passive runs."""

from __future__ import annotations

import time
from pathlib import Path


def snapshot_mesh_path(run_dir, step: int) -> Path:
    """Where a run folder keeps the snapshot mesh of ``step``: snapshots/mesh_NNNNN.ply."""
    return Path(run_dir) / "snapshots" / f"mesh_{step:05d}.ply"


def save_snapshot_mesh(mesh, run_dir, step: int) -> Path:
    """Write a snapshot mesh (trimesh) to ``snapshot_mesh_path(run_dir, step)``. -> that path."""
    path = snapshot_mesh_path(run_dir, step)
    path.parent.mkdir(exist_ok=True)
    mesh.export(path)
    return path


def snapshot(field, params, bound, mapping_cfg, scene, n_points: int, seed: int, voxel: float = 0.05):
    """A coarse mesh (marching cubes at ``voxel``) of the map and its completion ratio (%) against the
    uncropped GT. Uses as many points as the final evaluation: with few, the sample spacing alone
    (about 0.5 sqrt(area / n)) approaches the 5 cm threshold and the ratio reads low.
    -> (mesh, ratio, seconds)."""
    from narutojax.eval.evaluate import scene_mesh
    from narutojax.eval.metrics import evaluate_meshes
    from narutojax.mapping.mesh import extract_mesh, map_queries

    start = time.perf_counter()
    query, _ = map_queries(field, params, mapping_cfg.truncation)
    mesh = extract_mesh(query, bound, voxel=voxel, sdf_clip=mapping_cfg.mesh_sdf_clip)
    metrics = evaluate_meshes(mesh, scene_mesh(scene), n_points=n_points, seed=seed)
    return mesh, float(metrics["completion_ratio"]), time.perf_counter() - start
