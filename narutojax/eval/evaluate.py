"""One call from a reconstruction to the paper's numbers: culling, Acc / Comp / Comp ratio, MAD.

The reconstruction is culled to what the run's cameras saw (Co-SLAM evaluation, every 2nd pose,
3 cm occlusion slack). The ground truth is the scene mesh as is (procedural scenes hold no
unobservable faces, SPEC section 7), or, with ``gt_cull=True``, culled by virtual cameras spread
over the free space (for loaded scans). The result says which GT it used.
"""

from __future__ import annotations

import numpy as np
import trimesh

from narutojax.config import CameraConfig
from narutojax.eval.cull import cull_mesh, virtual_cameras
from narutojax.eval.metrics import evaluate_meshes, has_surface, mad


def scene_mesh(scene) -> trimesh.Trimesh:
    """The GT Scene as a trimesh (no processing, face order kept)."""
    return trimesh.Trimesh(np.asarray(scene.vertices), np.asarray(scene.faces), process=False)


def evaluate(
    recon: trimesh.Trimesh,
    scene,
    poses: np.ndarray | None = None,
    camera: CameraConfig | None = None,
    cull: bool = True,
    gt_cull: bool = False,
    sdf_fn=None,
    n_points: int = 200_000,
    seed: int = 0,
    free_points: np.ndarray | None = None,
) -> dict:
    """Metrics of a reconstructed mesh against a scene's GT mesh.

    recon: the reconstruction; scene: the GT Scene; poses: (T, 4, 4) run poses for culling;
    camera: the run camera; sdf_fn: points (N, 3) -> SDF in metres (N,) for MAD, or None;
    free_points: (M, 3) free points for GT virtual-camera culling (gt_cull=True).
    -> dict with accuracy_cm, completion_cm, completion_ratio, reference_swapped, mad_cm (if
    sdf_fn), and "gt" / "recon" strings saying what was compared.
    """
    camera = camera or CameraConfig()
    gt = scene_mesh(scene)
    gt_label = "scene mesh, uncropped"
    if gt_cull:
        if free_points is None or len(free_points) == 0:
            raise ValueError("evaluate: gt_cull=True needs free_points (M, 3) for the virtual cameras")
        gt = cull_mesh(gt, virtual_cameras(free_points), camera, every=1)
        gt_label = f"scene mesh culled by {len(free_points)} x 14 virtual cameras"
    recon_label = "reconstruction, uncropped"
    if cull and poses is not None and has_surface(recon):
        recon = cull_mesh(recon, poses, camera, every=2)
        recon_label = f"reconstruction culled by {len(poses[::2])} run cameras (every 2nd pose, eps 3 cm)"
    metrics = evaluate_meshes(recon, gt, n_points=n_points, seed=seed)
    if sdf_fn is not None:
        metrics["mad_cm"] = mad(sdf_fn, gt, n_points=n_points, seed=seed)
    metrics["gt"] = gt_label
    metrics["recon"] = recon_label
    return metrics
