"""One call from a reconstruction to the paper's numbers: culling, Acc / Comp / Comp ratio, MAD.

The reconstruction is culled to what the run's cameras saw (Co-SLAM evaluation, every 2nd pose,
3 cm occlusion slack). The ground truth is the scene mesh as is (procedural scenes hold no
unobservable faces, SPEC section 7), or, with ``gt_cull=True`` (loaded scans), the fair GT: the
points of the GT surface seen within ``camera.far`` from the free space reachable from the run's
start (``eval.fair_gt``); or, with ``free_points`` given instead, the GT mesh culled by Co-SLAM-style
virtual cameras at those points. The result says which GT it used (``gt``).
"""

from __future__ import annotations

import numpy as np
import trimesh

from narutojax.config import CameraConfig
from narutojax.eval.cull import cull_mesh, virtual_cameras
from narutojax.eval.metrics import has_surface, mad, point_metrics, point_to_mesh_metrics, sample_surface, sampling_reference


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
    start=None,
    n_viewpoints: int | None = None,
    agent_radius: float = 0.05,
) -> dict:
    """Metrics of a reconstructed mesh against a scene's GT mesh.

    recon: the reconstruction; scene: the GT Scene; poses: (T, 4, 4) run poses for culling;
    camera: the run camera; sdf_fn: points (N, 3) -> SDF in metres (N,) for MAD, or None;
    free_points: (M, 3) points for Co-SLAM virtual-camera GT culling instead of the fair GT
    (gt_cull=True); start: (3,) the run's start for the fair GT (None: the first pose's position);
    n_viewpoints: fair-GT viewpoints (None: ``fair_gt.DEFAULT_VIEWPOINTS``); agent_radius: its clearance.
    -> dict with accuracy_cm, completion_cm, completion_ratio (the paper's point-to-point protocol),
    reference_swapped, point_to_mesh (the same three from exact point-to-mesh distances, no
    sampling floor), sampling_floor_cm and sampling_ceiling_ratio (a perfect reconstruction's
    point-to-point accuracy and completion ratio at n_points: ``metrics.sampling_reference``), mad_cm (if sdf_fn), and "gt" / "recon" strings saying what was compared (fair GT: also fair_gt_share, the
    percentage of the GT surface that counts).
    """
    camera = camera or CameraConfig()
    gt = scene_mesh(scene)
    gt_label = "scene mesh, uncropped"
    gt_points = None
    extra = {}
    if gt_cull and free_points is not None:
        gt = cull_mesh(gt, virtual_cameras(free_points), camera, every=1)
        gt_label = f"scene mesh culled by {len(free_points)} x 14 virtual cameras"
    elif gt_cull:
        if start is None:
            if poses is None or len(poses) == 0:
                raise ValueError("evaluate: the fair GT (gt_cull=True) needs the run's start (start=(3,) or poses)")
            start = np.asarray(poses)[0, :3, 3]
        gt_points, share, n_views = fair_gt_points(scene, start, camera.far, n_points, seed, n_viewpoints, agent_radius)
        gt_label = f"fair GT: the {share:.1f} % of the GT surface seen within {camera.far:g} m from {n_views} viewpoints reachable from the start"
        extra["fair_gt_share"] = share
    recon_label = "reconstruction, uncropped"
    if cull and poses is not None and has_surface(recon):
        recon = cull_mesh(recon, poses, camera, every=2)
        recon_label = f"reconstruction culled by {len(poses[::2])} run cameras (every 2nd pose, eps 3 cm)"
    recon_points = sample_surface(recon, n_points, seed) if has_surface(recon) else np.zeros((0, 3))
    if not has_surface(gt):
        raise ValueError("evaluate: the ground-truth mesh has no faces with area")
    gt_samples = sample_surface(gt, n_points, seed)
    if gt_points is None:
        gt_points = gt_samples
    metrics = point_metrics(recon_points, gt_points)
    metrics.update(n_points=int(n_points), seed=int(seed))
    metrics["point_to_mesh"] = point_to_mesh_metrics(recon, gt, recon_points, gt_points)
    perfect = sampling_reference(gt, n_points, seed, samples=gt_samples, gt_points=gt_points)
    metrics["sampling_floor_cm"] = perfect["floor_cm"]
    metrics["sampling_ceiling_ratio"] = perfect["ceiling_ratio"]
    if sdf_fn is not None:
        metrics["mad_cm"] = mad(sdf_fn, gt, n_points=n_points, seed=seed)
    metrics.update(extra)
    metrics["gt"] = gt_label
    metrics["recon"] = recon_label
    return metrics


def fair_gt_points(scene, start, far: float, n_points: int, seed: int, n_viewpoints: int | None = None, agent_radius: float = 0.05):
    """The fair GT's points: ``n_points`` seeded samples of the GT surface, kept where a viewpoint
    reachable from ``start`` (3,) sees them within ``far``. -> (points (K, 3), share %, viewpoints used)."""
    from narutojax.eval import fair_gt
    from narutojax.sim import Sensor

    lattice = fair_gt.free_lattice(scene, start, radius=agent_radius)
    views = fair_gt.pick_viewpoints(lattice, n_viewpoints or fair_gt.DEFAULT_VIEWPOINTS, seed)
    points = sample_surface(scene, n_points, seed)
    sensor = Sensor(scene, CameraConfig(max_depth=max(far, 1.0) * 2.0))
    try:
        seen = fair_gt.observed_by(sensor, points, views, far)
    finally:
        sensor.close()
    if not np.any(seen):
        raise ValueError(f"fair GT: no GT point is seen within {far} m from the {len(views)} reachable viewpoints")
    return points[seen], 100.0 * float(np.mean(seen)), len(views)
