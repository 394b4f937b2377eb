"""The RGB-D sensor: MuJoCo ray casting on the scene mesh, colour from the mesh at the hit.

Depth is z-depth along the optical axis for camera renders (directions with z = 1, see
``narutojax.geometry``); a ray that hits nothing, or hits beyond ``camera.max_depth``, reads 0
(invalid), as in Habitat. Casting runs on several threads (``mj_multiRay`` releases the GIL).
"""

from __future__ import annotations

import functools
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import mujoco
import numpy as np

from narutojax import geometry
from narutojax.config import CameraConfig
from narutojax.scenes.base import Scene
from narutojax.sim.model import build_model
from narutojax.sim.surface import FaceLocator

_CUTOFF = 1e4  # MuJoCo's geom distance cutoff, metres (the depth range is applied afterwards)


@dataclass(frozen=True)
class RayHits:
    """Result of casting N rays: depth (N,) in units of each direction's length (0 = miss),
    face_id (N,) int32 (-1 = miss), rgb (N, 3) in [0, 1] (0 on a miss), point (N, 3) world hit."""

    depth: np.ndarray
    face_id: np.ndarray
    rgb: np.ndarray
    point: np.ndarray


class Sensor:
    """Posed RGB-D camera and ground-truth queries on a Scene.

    scene: the mesh; camera: intrinsics, image size (after ``downsample``) and range;
    threads: ray-casting threads (one MjData each); depth_noise: (std m, std per m of depth) of the
    returns' Gaussian noise (None: ``camera.depth_noise_std``, the deprecated alias).
    """

    def __init__(self, scene: Scene, camera: CameraConfig | None = None, threads: int = 2, max_faces_per_geom: int = 1_000_000, depth_noise: tuple | None = None):
        self.scene = scene
        self.camera = camera or CameraConfig()
        # (std in metres, extra std per metre of depth) of the returns' Gaussian noise (``config.depth_noise``);
        # None: the camera's deprecated ``depth_noise_std``
        self.depth_noise = (float(self.camera.depth_noise_std), 0.0) if depth_noise is None else tuple(float(v) for v in depth_noise)
        self.model = build_model(scene, max_faces_per_geom)
        self.threads = max(1, int(threads))
        self._datas = [mujoco.MjData(self.model) for _ in range(self.threads)]
        for data in self._datas:
            mujoco.mj_forward(self.model, data)
        self._pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None
        self.intrinsics = self.camera.intrinsics
        self.width, self.height = self.camera.image_width, self.camera.image_height
        self._camera_dirs = np.asarray(geometry.pixel_directions(geometry.image_pixels(self.width, self.height), self.intrinsics))

    @functools.cached_property
    def locator(self) -> FaceLocator:
        """The faces' lookup grid (colours of hits, exact distances, segment checks), built on first use:
        a caster of depth only (``cast(with_color=False)``: the evaluation's culling) never needs it
        (1.9 s for a demo reconstruction's mesh)."""
        return FaceLocator(self.scene.vertices, self.scene.faces)

    # ------------------------------------------------------------------ ray casting

    def _multi_ray(self, data, origin: np.ndarray, unit_dirs: np.ndarray) -> np.ndarray:
        n = len(unit_dirs)
        geomid = np.empty(n, np.int32)
        dist = np.empty(n, np.float64)
        mujoco.mj_multiRay(self.model, data, origin, np.ascontiguousarray(unit_dirs, np.float64).ravel(), None, 1, -1, geomid, dist, None, n, _CUTOFF)
        return dist

    def _cast_from(self, origin: np.ndarray, unit_dirs: np.ndarray) -> np.ndarray:
        """Distances (N,) along unit directions from one origin, -1 on a miss; threaded."""
        origin = np.asarray(origin, np.float64)
        if self._pool is None or len(unit_dirs) < 2048:
            return self._multi_ray(self._datas[0], origin, unit_dirs)
        chunks = np.array_split(unit_dirs, self.threads)
        parts = self._pool.map(lambda i: self._multi_ray(self._datas[i], origin, chunks[i]), range(self.threads))
        return np.concatenate(list(parts))

    def cast(self, origins: np.ndarray, directions: np.ndarray, with_color: bool = True) -> RayHits:
        """Cast rays. origins: (N, 3) or (3,) shared; directions: (N, 3), any non-zero length
        -> RayHits with depth in units of each direction's length (z-depth for z = 1 camera rays)."""
        directions = np.asarray(directions, np.float64).reshape(-1, 3)
        origins = np.asarray(origins, np.float64)
        lengths = np.linalg.norm(directions, axis=1)
        if np.any(~np.isfinite(lengths)) or np.any(lengths <= 0):
            raise ValueError("Sensor.cast: every direction must be finite and non-zero")
        unit = directions / lengths[:, None]
        if origins.shape == (3,):
            dist = self._cast_from(origins, unit)
        else:
            origins = np.broadcast_to(origins, directions.shape)
            dist = np.empty(len(unit))
            uniq, inverse = np.unique(origins, axis=0, return_inverse=True)
            inverse = inverse.ravel()
            for index, origin in enumerate(uniq):
                sel = np.nonzero(inverse == index)[0]
                dist[sel] = self._cast_from(origin, unit[sel])
        depth = np.where(dist >= 0, dist / lengths, 0.0)
        depth = np.where(depth > self.camera.max_depth, 0.0, depth)
        hit = depth > 0
        point = origins + directions * depth[:, None]
        face_id = np.full(len(depth), -1, np.int32)
        rgb = np.zeros((len(depth), 3), np.float32)
        if with_color and np.any(hit):
            face, bary = self._locate(point[hit])
            face_id[hit] = face
            color = self.scene.color_at(face, bary)
            if self.camera.shading:
                color = color * self._lambert(face, unit[hit])[:, None]
            rgb[hit] = np.clip(color, 0.0, 1.0)
        return RayHits(depth=depth.astype(np.float32), face_id=face_id, rgb=rgb, point=point.astype(np.float32))

    def _locate(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Face and barycentrics of hit points (N, 3), split over the casting threads."""
        if self._pool is None or len(points) < 8192:
            face, bary, _ = self.locator.locate(points)
            return face, bary
        parts = list(self._pool.map(self.locator.locate, np.array_split(points, self.threads)))
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])

    def _lambert(self, face: np.ndarray, unit_dirs: np.ndarray) -> np.ndarray:
        """Headlight shading 0.3 + 0.7 |cos| between the face normal and the ray. -> (N,)."""
        tri = self.locator.triangles[face]
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
        return (0.3 + 0.7 * np.abs(np.einsum("ij,ij->i", normal, unit_dirs))).astype(np.float32)

    # ------------------------------------------------------------------ camera

    def render_pixels(self, c2w, pixel_index: np.ndarray, noise_seed: int | None = None, miss_depth: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Render a subset of pixels. c2w: (4, 4); pixel_index: (P,) row-major indices into the
        (height, width) image -> rgb (P, 3) float32 in [0, 1], depth (P,) float32 metres.

        Depth 0: invalid (a return closer than ``camera.min_depth``); ``miss_depth`` (default 0, as in
        Habitat; the mapper asks for ``mapping.frame.MISS_DEPTH``): no return within ``camera.max_depth``.
        ``noise_seed`` seeds the optional depth noise of the returns (same seed, same noise)."""
        c2w = np.asarray(c2w, np.float64)
        if c2w.shape != (4, 4) or not np.all(np.isfinite(c2w)):
            raise ValueError(f"Sensor.render: c2w must be a finite 4x4 pose, got shape {c2w.shape}")
        pixel_index = np.asarray(pixel_index).ravel()
        if pixel_index.size and (pixel_index.min() < 0 or pixel_index.max() >= self.width * self.height):
            raise ValueError(f"Sensor.render: pixel index out of range [0, {self.width * self.height})")
        dirs_cam = self._camera_dirs[pixel_index]
        hits = self.cast(c2w[:3, 3], dirs_cam @ c2w[:3, :3].T)
        depth = hits.depth
        miss = depth <= 0
        std, per_m = self.depth_noise
        if std > 0 or per_m > 0:
            rng = np.random.default_rng(noise_seed)
            draw = rng.normal(0.0, std, depth.shape) if per_m == 0 else rng.normal(0.0, 1.0, depth.shape) * (std + per_m * depth)
            noisy = depth + draw.astype(np.float32)
            depth = np.where(depth > 0, np.maximum(noisy, 1e-3), 0.0).astype(np.float32)
        depth = np.where(~miss & (depth < self.camera.min_depth), 0.0, depth)
        depth = np.where(miss, np.float32(miss_depth), depth).astype(np.float32)
        return hits.rgb, depth

    def render(self, c2w, noise_seed: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Render a full frame. c2w: (4, 4) -> rgb (H, W, 3) float32 in [0, 1], depth (H, W) float32."""
        rgb, depth = self.render_pixels(c2w, np.arange(self.width * self.height), noise_seed)
        return rgb.reshape(self.height, self.width, 3), depth.reshape(self.height, self.width)

    def equirect_depth(self, position, width: int = 256, height: int = 128) -> np.ndarray:
        """Panoramic distance (not z-depth) from a point; 0 where no geometry is hit within range.

        position: (3,) -> (height, width) float32. An open scan has zeros in some directions
        (the "leaving the building" check)."""
        dirs = geometry.equirect_directions(width, height)
        return self.cast(np.asarray(position, np.float64), dirs, with_color=False).depth.reshape(height, width)

    # ------------------------------------------------------------------ ground truth

    def distance_to_surface(self, points: np.ndarray, radius: float) -> np.ndarray:
        """Exact distance to the mesh for points within ``radius`` of it, else inf. (N, 3) -> (N,)."""
        points = np.asarray(points, np.float64).reshape(-1, 3)
        return np.array([self.locator.min_distance(p[None], radius)[0] for p in points])

    def segment_free(self, p0, p1, radius: float = 0.05, spacing: float = 0.01) -> bool:
        """Whether a sphere of ``radius`` moves from p0 to p1 without entering the mesh.

        Exact point-triangle distances at samples ``spacing`` apart, tested against
        sqrt(radius^2 + (spacing/2)^2), so no point between two samples comes closer than radius.
        p0, p1: (3,) -> bool.
        """
        p0, p1 = np.asarray(p0, np.float64), np.asarray(p1, np.float64)
        length = float(np.linalg.norm(p1 - p0))
        n = max(2, int(np.ceil(length / spacing)) + 1)
        samples = p0[None] + np.linspace(0.0, 1.0, n)[:, None] * (p1 - p0)[None]
        limit = float(np.sqrt(radius**2 + (length / (n - 1) / 2.0) ** 2))
        for start in range(0, n, 64):
            if np.any(self.locator.min_distance(samples[start : start + 64], limit) <= limit):
                return False
        return True

    def close(self) -> None:
        """Stop the casting threads."""
        if self._pool is not None:
            self._pool.shutdown(wait=False)
            self._pool = None
