"""A MuJoCo model of a Scene: the mesh as static, non-colliding mesh geoms for ray casting."""

from __future__ import annotations

import mujoco
import numpy as np

from narutojax.scenes.base import Scene


def split_faces(vertices: np.ndarray, faces: np.ndarray, max_faces: int) -> list[np.ndarray]:
    """Split face indices into spatially compact groups of at most ``max_faces`` faces
    (recursive median split of face centroids along the longest axis).

    vertices: (V, 3), faces: (F, 3) -> list of face-index arrays covering 0..F-1 once.
    """
    centroids = vertices[faces].mean(axis=1)
    groups, stack = [], [np.arange(len(faces))]
    while stack:
        ids = stack.pop()
        if len(ids) <= max_faces:
            groups.append(ids)
            continue
        pts = centroids[ids]
        axis = int(np.argmax(pts.max(axis=0) - pts.min(axis=0)))
        order = ids[np.argsort(pts[:, axis], kind="stable")]
        half = len(order) // 2
        stack += [order[half:], order[:half]]
    return groups


def build_model(scene: Scene, max_faces_per_geom: int = 1_000_000) -> mujoco.MjModel:
    """Compile an MjModel holding the scene as static mesh geoms (world body, no contacts).

    Meshes above ``max_faces_per_geom`` are split into spatially compact geoms. MuJoCo's mesh
    ray test walks a per-mesh BVH, so one geom is fastest: on ``procedural:office`` (90k faces)
    1 geom cast 0.26 M rays/s against 0.22 (8 geoms) and 0.13 (32 geoms) on the 2-core machine.
    """
    spec = mujoco.MjSpec()
    spec.modelname = "narutojax_scene"
    for index, ids in enumerate(split_faces(scene.vertices, scene.faces, max_faces_per_geom)):
        sub = scene.faces[ids]
        used, local = np.unique(sub, return_inverse=True)
        mesh = spec.add_mesh()
        mesh.name = f"part{index}"
        mesh.uservert = scene.vertices[used].astype(np.float64).ravel()
        mesh.userface = local.reshape(-1, 3).astype(np.int32).ravel()
        mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
        geom = spec.worldbody.add_geom()
        geom.name = f"part{index}"
        geom.type = mujoco.mjtGeom.mjGEOM_MESH
        geom.meshname = mesh.name
        geom.contype = 0
        geom.conaffinity = 0
    try:
        return spec.compile()
    except Exception as err:
        raise ValueError(f"{scene.name}: MuJoCo could not compile the scene mesh ({err})") from err
