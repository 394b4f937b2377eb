"""Observed RGB-D pixels and rays (SPEC section 4).

A ``Frame`` is a posed subset of P pixels of the (downsampled) image: the loop renders only the
pixels the mapper will use. Pixel index p is row-major: u = p % width (column), v = p // width.
A ``RayBatch`` is what the losses consume: world rays (direction with camera z = 1, so depth
stays z-depth) with their observed colour and depth.

Depth values: > 0 a return (z-depth, metres); 0 invalid (closer than ``camera.min_depth``, a dropout,
or a sensor that does not tell misses apart: no evidence); ``MISS_DEPTH`` (-1) a miss, no return
within ``camera.max_depth``: evidence of free space along the ray (SPEC section 8).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
from flax import struct

from narutojax import geometry
from narutojax.config import CameraConfig, MappingConfig

MISS_DEPTH = -1.0  # depth of a ray that returned nothing within camera.max_depth (free-space evidence)


@struct.dataclass
class Frame:
    """A posed set of observed pixels."""

    c2w: jax.Array  # (4, 4) camera-to-world pose
    pixel_index: jax.Array  # (P,) int32 row-major index into the downsampled image
    rgb: jax.Array  # (P, 3) float32 colour in [0, 1]
    depth: jax.Array  # (P,) float32 z-depth in metres, 0 = invalid, MISS_DEPTH = no return


@struct.dataclass
class RayBatch:
    """World rays with observations."""

    origins: jax.Array  # (N, 3)
    directions: jax.Array  # (N, 3), camera-frame z = 1 (point at depth D: o + D d)
    rgb: jax.Array  # (N, 3) float32 in [0, 1]
    depth: jax.Array  # (N,) float32, 0 = invalid, MISS_DEPTH = no return


@dataclass(frozen=True)
class CameraModel:
    """Static pinhole model of the downsampled image."""

    width: int  # image width in pixels
    height: int  # image height in pixels
    intrinsics: tuple  # (fx, fy, cx, cy) at this resolution


def make_camera(camera_cfg: CameraConfig) -> CameraModel:
    """The downsampled camera of ``camera_cfg``."""
    if camera_cfg.image_width < 1 or camera_cfg.image_height < 1:
        raise ValueError(f"CameraConfig.downsample={camera_cfg.downsample} leaves an empty image")
    return CameraModel(camera_cfg.image_width, camera_cfg.image_height, tuple(float(v) for v in camera_cfg.intrinsics))


def keyframe_pixel_count(mapping_cfg: MappingConfig, camera: CameraModel) -> int:
    """P = ceil(keyframe_pixel_ratio * H * W), at least the rays one iteration can take from the frame."""
    p = int(math.ceil(mapping_cfg.keyframe_pixel_ratio * camera.width * camera.height))
    return max(p, mapping_cfg.min_current_rays, 1)


def pixel_rays(camera: CameraModel, c2w, pixel_index) -> tuple[jax.Array, jax.Array]:
    """World rays of pixels of one pose. c2w: (4, 4), pixel_index: (N,) int32 -> origins (N, 3), directions (N, 3)."""
    pixel_index = jnp.asarray(pixel_index, jnp.int32)
    uv = jnp.stack([pixel_index % camera.width, pixel_index // camera.width], axis=-1).astype(jnp.float32)
    dirs_cam = geometry.pixel_directions(uv, camera.intrinsics)
    return geometry.rays_to_world(c2w, dirs_cam)


def frame_rays(camera: CameraModel, frame: Frame) -> RayBatch:
    """All P rays of a frame."""
    origins, directions = pixel_rays(camera, frame.c2w, frame.pixel_index)
    return RayBatch(origins, directions, jnp.asarray(frame.rgb, jnp.float32), jnp.asarray(frame.depth, jnp.float32))


def random_pixels(key, camera: CameraModel, n: int) -> jax.Array:
    """n distinct random pixel indices of the image (a keyframe's stored subset). -> (n,) int32."""
    total = camera.width * camera.height
    if n > total:
        raise ValueError(f"cannot take {n} distinct pixels from a {camera.width} x {camera.height} image")
    return jax.random.choice(key, total, (n,), replace=False).astype(jnp.int32)


def take_rays(rays: RayBatch, index) -> RayBatch:
    """Rows of a batch. index: (K,) int32."""
    return jax.tree_util.tree_map(lambda x: x[index], rays)


def select_rays(mask, a: RayBatch, b: RayBatch) -> RayBatch:
    """Per-ray choice: a where mask, else b. mask: (N,) bool."""
    return jax.tree_util.tree_map(lambda x, y: jnp.where(mask.reshape(mask.shape + (1,) * (x.ndim - 1)), x, y), a, b)
