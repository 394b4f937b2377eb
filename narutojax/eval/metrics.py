"""Reconstruction metrics: Accuracy, Completion, Completion ratio, MAD (SPEC section 7).

Both meshes are sampled uniformly by area (``n_points`` each, seeded, the same seed for both so
that identical meshes give identical samples), and distances are nearest-neighbour distances
between the two point sets (scipy cKDTree):
- Accuracy (cm): mean distance from reconstruction points to GT points;
- Completion (cm): mean distance from GT points to reconstruction points;
- Completion ratio (%): share of GT points within ``threshold`` of the reconstruction.
The reference evaluation passes GT and reconstruction in swapped order, so its printed tables
hold our Completion as "Acc", our Accuracy as "Comp" and the share of reconstruction points
within the threshold of GT as "Comp ratio"; those are returned under ``reference_swapped``.

Point-to-point distances have a sampling floor of about 0.5 * sqrt(area / n_points) for two
different meshes of the same surface, as in the reference evaluation: at 200,000 points a
perfect reconstruction of the procedural room (142 m^2) scores 1.33 cm accuracy, of the
apartment (372 m^2) 2.13 cm and 98.7 % completion ratio. ``point_to_mesh_metrics`` gives the
same three numbers without that floor: each sample's exact distance to the other *mesh*
(point-triangle distances, ``planning.gt_sdf.MeshDistance``), so a perfect reconstruction
scores 0 cm and 100 %; ``sampling_floor_cm`` gives the floor itself for a GT and ``n_points``.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from scipy.spatial import cKDTree


def mesh_arrays(mesh, where: str = "mesh") -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) float64 and faces (F, 3) int64 of a trimesh, a Scene or a (vertices, faces) pair."""
    if isinstance(mesh, (tuple, list)) and len(mesh) == 2:
        vertices, faces = mesh
    elif hasattr(mesh, "vertices") and hasattr(mesh, "faces"):
        vertices, faces = mesh.vertices, mesh.faces
    else:
        raise TypeError(f"{where}: expected a mesh with .vertices and .faces or a (vertices, faces) pair, got {type(mesh).__name__}")
    vertices = np.asarray(vertices, np.float64).reshape(-1, 3)
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise ValueError(f"{where}: face indices out of range [0, {len(vertices)})")
    return vertices, faces


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Triangle areas. vertices: (V, 3), faces: (F, 3) -> (F,)."""
    tri = vertices[faces]
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)


def sample_surface(mesh, n_points: int, seed: int = 0) -> np.ndarray:
    """Points uniform by area on a triangle mesh, deterministic for a given seed.

    mesh: trimesh / Scene / (vertices, faces); n_points: how many; seed: numpy default_rng seed
    -> (n_points, 3) float64. Faces are drawn with probability proportional to area (inverse CDF),
    then a uniform point in the face: (1 - sqrt(r1), sqrt(r1)(1 - r2), sqrt(r1) r2) barycentric.
    Raises ValueError for a mesh without area.
    """
    vertices, faces = mesh_arrays(mesh)
    if n_points < 1:
        raise ValueError(f"sample_surface: n_points must be >= 1, got {n_points}")
    areas = face_areas(vertices, faces) if len(faces) else np.zeros((0,))
    total = float(areas.sum())
    if not total > 0:
        raise ValueError(f"sample_surface: the mesh has no surface area ({len(faces)} faces)")
    rng = np.random.default_rng(seed)
    cdf = np.cumsum(areas) / total
    face = np.minimum(np.searchsorted(cdf, rng.random(n_points), side="right"), len(faces) - 1)
    r1 = np.sqrt(rng.random(n_points))
    r2 = rng.random(n_points)
    bary = np.stack([1.0 - r1, r1 * (1.0 - r2), r1 * r2], axis=1)
    return np.einsum("nk,nkc->nc", bary, vertices[faces[face]])


def has_surface(mesh) -> bool:
    """True when the mesh has at least one face of positive area."""
    vertices, faces = mesh_arrays(mesh)
    return bool(len(faces)) and bool(face_areas(vertices, faces).sum() > 0)


def nearest_distances(queries: np.ndarray, targets: np.ndarray, workers: int = 1) -> np.ndarray:
    """Distance from each query point to its nearest target point. (N, 3), (M, 3) -> (N,)."""
    distances, _ = cKDTree(targets).query(queries, k=1, workers=workers)
    return np.asarray(distances, np.float64)


def point_metrics(recon_points: np.ndarray, gt_points: np.ndarray, threshold: float = 0.05, workers: int = 1) -> dict:
    """Accuracy / Completion / Completion ratio between two point sets (metres in, cm and % out).

    recon_points: (N, 3), may be empty; gt_points: (M, 3), M >= 1; threshold: metres.
    -> dict (see ``evaluate_meshes``). An empty reconstruction gives inf distances and 0 %.
    """
    recon_points = np.asarray(recon_points, np.float64).reshape(-1, 3)
    gt_points = np.asarray(gt_points, np.float64).reshape(-1, 3)
    if len(gt_points) == 0:
        raise ValueError("point_metrics: the ground truth has no points")
    if len(recon_points) == 0:
        acc = comp = float("inf")
        ratio = recon_ratio = 0.0
    else:
        recon_to_gt = nearest_distances(recon_points, gt_points, workers)
        gt_to_recon = nearest_distances(gt_points, recon_points, workers)
        acc = float(recon_to_gt.mean() * 100.0)
        comp = float(gt_to_recon.mean() * 100.0)
        ratio = float(np.mean(gt_to_recon < threshold) * 100.0)
        recon_ratio = float(np.mean(recon_to_gt < threshold) * 100.0)
    return {
        "accuracy_cm": acc,
        "completion_cm": comp,
        "completion_ratio": ratio,
        "recon_empty": len(recon_points) == 0,
        "threshold_cm": float(threshold * 100.0),
        # The reference evaluation's printed figures (its GT / reconstruction order is swapped).
        "reference_swapped": {"acc_cm": comp, "comp_cm": acc, "comp_ratio": recon_ratio},
    }


def evaluate_meshes(recon, gt, n_points: int = 200_000, seed: int = 0, threshold: float = 0.05, workers: int = 1) -> dict:
    """Accuracy, Completion (cm) and Completion ratio (%) of a reconstruction against GT.

    recon, gt: trimesh / Scene / (vertices, faces) in metres; n_points: points sampled on each
    mesh; seed: sampling seed (used for both meshes); threshold: completion-ratio distance in
    metres; workers: KD-tree query threads.
    -> {"accuracy_cm", "completion_cm", "completion_ratio", "recon_empty", "threshold_cm",
        "n_points", "seed", "reference_swapped": {"acc_cm", "comp_cm", "comp_ratio"}}.
    A reconstruction without faces gives inf distances and 0 %; a GT without area raises ValueError.
    """
    if not has_surface(gt):
        raise ValueError("evaluate_meshes: the ground-truth mesh has no faces with area")
    gt_points = sample_surface(gt, n_points, seed)
    recon_points = sample_surface(recon, n_points, seed) if has_surface(recon) else np.zeros((0, 3))
    out = point_metrics(recon_points, gt_points, threshold, workers)
    out.update(n_points=int(n_points), seed=int(seed))
    return out


def point_to_mesh_metrics(recon, gt, recon_points: np.ndarray, gt_points: np.ndarray, threshold: float = 0.05) -> dict:
    """Accuracy / Completion / Completion ratio from exact point-to-mesh distances (no sampling floor).

    recon, gt: trimesh / Scene / (vertices, faces) in metres (recon may be empty); recon_points:
    (N, 3) samples of the reconstruction; gt_points: (M, 3) GT samples (M >= 1; the fair GT's
    points where it is used); threshold: metres.
    Accuracy = mean distance of recon_points to the GT mesh; Completion = mean distance of
    gt_points to the reconstruction mesh; Completion ratio = % of gt_points within ``threshold``
    of it. Distances are exact below 0.5 m and upper bounds >= 0.5 m beyond (``MeshDistance``).
    -> {"accuracy_cm", "completion_cm", "completion_ratio"}; an empty reconstruction gives inf and 0 %.
    """
    from narutojax.ground_truth.distance import MeshDistance

    gt_points = np.asarray(gt_points, np.float64).reshape(-1, 3)
    recon_points = np.asarray(recon_points, np.float64).reshape(-1, 3)
    if len(gt_points) == 0:
        raise ValueError("point_to_mesh_metrics: the ground truth has no points")
    if not has_surface(recon) or len(recon_points) == 0:
        return {"accuracy_cm": float("inf"), "completion_cm": float("inf"), "completion_ratio": 0.0}
    recon_to_gt = MeshDistance(*faces_with_area(gt, "GT mesh")).distance(recon_points)
    gt_to_recon = MeshDistance(*faces_with_area(recon, "reconstruction")).distance(gt_points)
    if not (np.all(np.isfinite(recon_to_gt)) and np.all(np.isfinite(gt_to_recon))):
        raise FloatingPointError("point_to_mesh_metrics: a point-to-mesh distance is not finite (non-finite mesh vertices or samples?)")
    return {
        "accuracy_cm": float(recon_to_gt.mean() * 100.0),
        "completion_cm": float(gt_to_recon.mean() * 100.0),
        "completion_ratio": float(np.mean(gt_to_recon < threshold) * 100.0),
    }


def faces_with_area(mesh, where: str) -> tuple[np.ndarray, np.ndarray]:
    """The mesh's vertices and its faces of non-zero area (marching cubes emits slivers); ``where``
    names the mesh in errors. -> vertices (V, 3), faces (F, 3)."""
    vertices, faces = mesh_arrays(mesh, where)
    return vertices, faces[face_areas(vertices, faces) > 0.0]


def sampling_reference(gt, n_points: int = 200_000, seed: int = 0, threshold: float = 0.05, workers: int = 1, samples: np.ndarray | None = None, gt_points: np.ndarray | None = None) -> dict:
    """What a perfect reconstruction scores point-to-point against ``gt`` at ``n_points``: an
    independent sampling of the GT itself (seed ``seed + 1``) is the reconstruction.
    gt: trimesh / Scene / (vertices, faces); samples: the seed's sampling of ``gt`` when the caller has
    it (``sample_surface(gt, n_points, seed)``, (n_points, 3)); gt_points: the GT points in use (the
    fair GT's, (M, 3)), None: ``samples``; threshold: metres.
    -> {"floor_cm": its Accuracy (mean distance to the GT samples, cm), "ceiling_ratio": its
    Completion ratio (% of gt_points within ``threshold`` of it)}. Both depend on the GT's area per
    point: on a large scene the ceiling is below 100 %, so no run can score above it."""
    a = sample_surface(gt, n_points, seed) if samples is None else samples
    b = sample_surface(gt, n_points, seed + 1)
    points = a if gt_points is None else np.asarray(gt_points, np.float64).reshape(-1, 3)
    return {
        "floor_cm": float(nearest_distances(b, a, workers).mean() * 100.0),
        "ceiling_ratio": float(np.mean(nearest_distances(points, b, workers) < threshold) * 100.0),
    }


def sampling_floor_cm(gt, n_points: int = 200_000, seed: int = 0, workers: int = 1, samples: np.ndarray | None = None) -> float:
    """What a perfect reconstruction scores as point-to-point Accuracy (cm) against ``gt`` at
    ``n_points``: the mean nearest-neighbour distance between two independent samplings of the GT
    (seeds ``seed`` and ``seed + 1``). gt: trimesh / Scene / (vertices, faces); samples: the seed's
    sampling when the caller has it (``sample_surface(gt, n_points, seed)``, (n_points, 3)) -> float cm."""
    return sampling_reference(gt, n_points, seed, workers=workers, samples=samples)["floor_cm"]


def mad(sdf_fn_metres: Callable, gt, n_points: int = 200_000, seed: int = 0, chunk: int = 65536) -> float:
    """Mean absolute predicted SDF (cm) at points sampled on the GT surface (the paper's MAD).

    sdf_fn_metres: points (chunk, 3) float32 -> SDF (chunk,) in metres (may be jitted; always
    called with exactly ``chunk`` points, the last chunk padded); gt: the GT mesh; n_points,
    seed: as ``evaluate_meshes`` (the same seed samples the same GT points) -> float cm.
    """
    if chunk < 1:
        raise ValueError(f"mad: chunk must be >= 1, got {chunk}")
    points = sample_surface(gt, n_points, seed).astype(np.float32)
    total = 0.0
    for start in range(0, n_points, chunk):
        block = points[start : start + chunk]
        m = block.shape[0]
        if m < chunk:
            block = np.concatenate([block, np.repeat(block[-1:], chunk - m, axis=0)], axis=0)
        values = np.asarray(sdf_fn_metres(block), np.float64).reshape(-1)
        if values.shape[0] != chunk:
            raise ValueError(f"mad: sdf_fn_metres returned {values.shape[0]} values for {chunk} points")
        total += float(np.abs(values[:m]).sum())
    return total / n_points * 100.0
