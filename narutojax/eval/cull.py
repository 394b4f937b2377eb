"""Mesh culling as in the Co-SLAM evaluation (SPEC section 7), with MuJoCo ray casting.

A vertex is *in the frustum* of a camera when it projects inside the image (pinhole, pixel
centres 0 .. W-1, 0 .. H-1) at a z-depth in (near, far]; it is *observed* when, in addition, the
mesh being culled, ray-cast from that camera toward the vertex, reads a z-depth D with
z <= D + eps (the reference renders a depth image and reads it at the vertex's pixel; casting
the ray through the vertex itself reads the same surface without pixel rounding). A ray that
reaches the vertex without a hit (a silhouette vertex) counts as observed. A face is kept when
one of its vertices is in the frustum of a run camera and one of its vertices is observed by a
run camera or a virtual camera (the reference's rule, ``th_obs = 0``).

Culling works on vertices, so large triangles (a wall made of two) are judged by their corners;
culling is meant for dense meshes (marching-cubes output, Replica / MP3D scans).
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import numpy as np
import trimesh

from narutojax import geometry
from narutojax.config import CameraConfig
from narutojax.eval.metrics import mesh_arrays
from narutojax.scenes.base import Scene, make_scene

# caster(origin (3,), directions (N, 3)) -> depth (N,) in units of each direction's length, 0 = miss.
Caster = Callable[[np.ndarray, np.ndarray], np.ndarray]


def check_poses(poses, where: str) -> np.ndarray:
    """Validate camera-to-world poses as float64 (N, 4, 4), finite; raises ValueError naming ``where``."""
    arr = np.asarray(poses, np.float64)
    if arr.ndim == 2 and arr.shape == (4, 4):
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[1:] != (4, 4):
        raise ValueError(f"{where}: poses must be (N, 4, 4) camera-to-world matrices, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{where}: poses contain NaN or infinite values")
    return arr


def project(points: np.ndarray, c2w: np.ndarray, camera: CameraConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project world points into a camera. points: (N, 3), c2w: (4, 4)
    -> camera-frame points (N, 3) (OpenCV), pixel u (N,), pixel v (N,) (u, v = nan where z <= 0)."""
    rot, centre = c2w[:3, :3], c2w[:3, 3]
    cam = (points - centre[None, :]) @ rot
    fx, fy, cx, cy = camera.intrinsics
    z = cam[:, 2]
    safe = np.where(z > 0, z, np.nan)
    return cam, fx * cam[:, 0] / safe + cx, fy * cam[:, 1] / safe + cy


def in_frustum(cam: np.ndarray, u: np.ndarray, v: np.ndarray, camera: CameraConfig, near: float, far: float) -> np.ndarray:
    """Frustum test of projected points (from ``project``) -> (N,) bool."""
    w, h = camera.image_width, camera.image_height
    z = cam[:, 2]
    with np.errstate(invalid="ignore"):
        return (z > near) & (z <= far) & (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)


def observe_vertices(
    vertices: np.ndarray,
    poses: np.ndarray,
    camera: CameraConfig,
    caster: Caster,
    eps: float = 0.03,
    near: float = 0.01,
    far: float | None = None,
    observed: np.ndarray | None = None,
    track_frustum: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Frustum and depth tests of every vertex against every pose.

    vertices: (V, 3); poses: (N, 4, 4) c2w; camera: intrinsics and image size; caster: ray caster
    of the mesh; eps: depth tolerance in metres; near / far: z range (far None: camera.max_depth);
    observed: (V,) bool already observed (not re-tested); track_frustum: compute the frustum mask
    -> (in_frustum_any (V,) bool, observed (V,) bool). Only vertices not yet observed are tested,
    so the work per pose shrinks as the run's views cover the mesh.
    """
    far = camera.max_depth if far is None else far
    n = len(vertices)
    frustum_any = np.zeros(n, bool)
    observed = np.zeros(n, bool) if observed is None else observed.copy()
    for c2w in poses:
        todo = np.nonzero(~observed | (track_frustum & ~frustum_any))[0]
        if len(todo) == 0:
            break
        cam, u, v = project(vertices[todo], c2w, camera)
        inside = in_frustum(cam, u, v, camera, near, far)
        frustum_any[todo[inside]] = True
        test = inside & ~observed[todo]
        if not np.any(test):
            continue
        z = cam[test, 2]
        directions = (cam[test] / z[:, None]) @ c2w[:3, :3].T  # camera rays with direction z = 1
        depth = np.asarray(caster(c2w[:3, 3], directions), np.float64).reshape(-1)
        if depth.shape[0] != len(z):
            raise ValueError(f"cull_mesh: the caster returned {depth.shape[0]} depths for {len(z)} rays")
        seen = (depth <= 0) | (z <= depth + eps)
        observed[todo[test][seen]] = True
    return frustum_any, observed


def cull_face_mask(
    vertices: np.ndarray,
    faces: np.ndarray,
    poses: np.ndarray,
    camera: CameraConfig,
    caster: Caster,
    eps: float = 0.03,
    virtual_poses: np.ndarray | None = None,
    near: float = 0.01,
    far: float | None = None,
) -> np.ndarray:
    """Which faces survive culling. vertices: (V, 3), faces: (F, 3), poses: (N, 4, 4) run cameras
    (already thinned), virtual_poses: (M, 4, 4) or None (add observations only) -> (F,) bool."""
    frustum, observed = observe_vertices(vertices, poses, camera, caster, eps, near, far)
    if virtual_poses is not None and len(virtual_poses):
        _, observed = observe_vertices(vertices, virtual_poses, camera, caster, eps, near, far, observed, track_frustum=False)
    return frustum[faces].any(axis=1) & observed[faces].any(axis=1)


def sensor_caster(vertices: np.ndarray, faces: np.ndarray, camera: CameraConfig, threads: int = 2):
    """A MuJoCo ray caster of a mesh (narutojax.sim.Sensor) -> (caster, close function)."""
    from narutojax.sim import Sensor

    sensor = Sensor(make_scene(vertices, faces, name="cull"), camera, threads=threads)
    caster = lambda origin, directions: sensor.cast(origin, directions, with_color=False).depth
    return caster, sensor.close


def cull_mesh(
    mesh,
    poses,
    camera_cfg: CameraConfig,
    eps: float = 0.03,
    every: int = 2,
    virtual_poses=None,
    near: float = 0.01,
    far: float | None = None,
    caster: Caster | None = None,
    threads: int = 2,
):
    """Keep the faces that the run's cameras saw (Co-SLAM culling: frustum + occlusion).

    mesh: trimesh.Trimesh or Scene (metres); poses: (N, 4, 4) c2w of the run; camera_cfg:
    intrinsics, image size (after downsample) and range; eps: depth tolerance in metres; every:
    use every ``every``-th pose (the evaluation uses every 2nd); virtual_poses: (M, 4, 4) extra
    cameras that may observe vertices but do not widen the frustum mask (Co-SLAM's virtual
    cameras; for GT culling by virtual cameras alone pass them as ``poses`` with every=1);
    near / far: z range (far None: camera_cfg.max_depth); caster: ray caster
    ``(origin (3,), directions (N, 3)) -> depth (N,)`` (0 = miss), None: MuJoCo ray casting
    through ``narutojax.sim.Sensor`` on a Scene of this mesh; threads: casting threads.
    -> the same kind of mesh with the unseen faces removed (a Trimesh keeps its vertex colours and
    loses unreferenced vertices; a Scene keeps its vertices and its per-face colours / UVs).
    """
    if every < 1:
        raise ValueError(f"cull_mesh: every must be >= 1, got {every}")
    if not eps >= 0:
        raise ValueError(f"cull_mesh: eps must be >= 0, got {eps}")
    vertices, faces = mesh_arrays(mesh, "cull_mesh")
    poses = check_poses(poses, "cull_mesh")[::every]
    virtual = None if virtual_poses is None else check_poses(virtual_poses, "cull_mesh virtual_poses")
    if len(faces) == 0:
        return mesh
    close = None
    if caster is None:
        caster, close = sensor_caster(vertices, faces, camera_cfg, threads)
    try:
        keep = cull_face_mask(vertices, faces, poses, camera_cfg, caster, eps, virtual, near, far)
    finally:
        if close is not None:
            close()
    return select_faces(mesh, keep)


def select_faces(mesh, keep: np.ndarray):
    """A copy of a Trimesh or Scene with only the faces where ``keep`` (F,) is True."""
    if isinstance(mesh, Scene):
        sub = {"faces": mesh.faces[keep]}
        if mesh.face_colors is not None:
            sub["face_colors"] = mesh.face_colors[keep]
        if mesh.face_uvs is not None:
            sub["face_uvs"] = mesh.face_uvs[keep]
        return dataclasses.replace(mesh, **sub)
    if isinstance(mesh, trimesh.Trimesh):
        out = trimesh.Trimesh(mesh.vertices.copy(), mesh.faces[keep], process=False)
        if mesh.visual.kind == "vertex":
            out.visual.vertex_colors = mesh.visual.vertex_colors.copy()
        out.remove_unreferenced_vertices()
        return out
    vertices, faces = mesh_arrays(mesh, "cull_mesh")
    return vertices, faces[keep]


def fibonacci_directions(n: int) -> np.ndarray:
    """n unit vectors spread evenly over the sphere (Fibonacci lattice). -> (n, 3) float64."""
    if n < 1:
        raise ValueError(f"virtual_cameras: n_dirs must be >= 1, got {n}")
    i = np.arange(n, dtype=np.float64) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = i * np.pi * (3.0 - np.sqrt(5.0))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def virtual_cameras(free_points, n_dirs: int = 14, directions=None) -> np.ndarray:
    """Virtual camera poses for GT culling: every free point looks along every direction.

    free_points: (M, 3) camera centres in free space; n_dirs: directions spread over the sphere
    (Fibonacci lattice; 14 covers the sphere with the Replica camera's 90 x 59 deg view);
    directions: optional (K, 3) view directions instead -> c2w (M * K, 4, 4) float64, point-major.
    """
    points = np.asarray(free_points, np.float64).reshape(-1, 3)
    if len(points) == 0 or not np.all(np.isfinite(points)):
        raise ValueError(f"virtual_cameras: free_points must be finite (M, 3) with M >= 1, got shape {points.shape}")
    dirs = fibonacci_directions(n_dirs) if directions is None else np.asarray(directions, np.float64).reshape(-1, 3)
    norms = np.linalg.norm(dirs, axis=1)
    if len(dirs) == 0 or np.any(norms <= 0):
        raise ValueError("virtual_cameras: directions must be non-zero (K, 3) vectors")
    dirs = dirs / norms[:, None]
    eyes = np.repeat(points, len(dirs), axis=0)
    targets = eyes + np.tile(dirs, (len(points), 1))
    return np.asarray(jax.vmap(geometry.look_at)(eyes.astype(np.float32), targets.astype(np.float32)), np.float64)
