"""Fixed-capacity keyframe ray database (paper section 3.1 "Bundle Adjustment", SPEC section 4).

Each keyframe stores P observed pixels: colour as uint8, depth as float32 (exact; float16 would
quantise 5 m depths to 4 mm), the pixel index as int32, and one pose; the pose index of a ray is
its keyframe row. Slots fill in order; adding to a full database stores nothing and raises the
``overflow`` flag (the host should size ``capacity`` as steps // keyframe_every + 1).
Memory: capacity * (P * 11 + 64) bytes (``memory_bytes``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from narutojax.mapping.frame import CameraModel, Frame, RayBatch, pixel_rays


@struct.dataclass
class KeyframeDB:
    """Keyframe rays, K slots of P pixels."""

    poses: jax.Array  # (K, 4, 4) float32 camera-to-world
    pixel_index: jax.Array  # (K, P) int32 row-major pixel index
    rgb: jax.Array  # (K, P, 3) uint8 colour (round(255 c))
    depth: jax.Array  # (K, P) float32 z-depth, 0 = invalid
    valid: jax.Array  # (K,) bool slot holds a keyframe
    count: jax.Array  # () int32 keyframes stored
    overflow: jax.Array  # () bool a keyframe arrived when the database was full
    camera: CameraModel = struct.field(pytree_node=False)  # pinhole model of the pixel indices

    @property
    def capacity(self) -> int:
        """K."""
        return self.poses.shape[0]

    @property
    def pixels_per_keyframe(self) -> int:
        """P."""
        return self.pixel_index.shape[1]


def init_keyframes(capacity: int, n_pixels: int, camera: CameraModel) -> KeyframeDB:
    """An empty database of ``capacity`` keyframes of ``n_pixels`` pixels."""
    if capacity < 1 or n_pixels < 1:
        raise ValueError(f"keyframe database needs capacity >= 1 and n_pixels >= 1, got {capacity} and {n_pixels}")
    return KeyframeDB(
        poses=jnp.tile(jnp.eye(4, dtype=jnp.float32)[None], (capacity, 1, 1)),
        pixel_index=jnp.zeros((capacity, n_pixels), jnp.int32),
        rgb=jnp.zeros((capacity, n_pixels, 3), jnp.uint8),
        depth=jnp.zeros((capacity, n_pixels), jnp.float32),
        valid=jnp.zeros((capacity,), bool),
        count=jnp.zeros((), jnp.int32),
        overflow=jnp.zeros((), bool),
        camera=camera,
    )


def memory_bytes(capacity: int, n_pixels: int) -> int:
    """Bytes held by a database of ``capacity`` keyframes of ``n_pixels`` pixels."""
    per_ray = 4 + 3 + 4  # pixel index, uint8 colour, float32 depth
    return capacity * (n_pixels * per_ray + 16 * 4 + 1) + 4 + 1


def quantise_rgb(rgb) -> jax.Array:
    """Colour in [0, 1] (..., 3) -> uint8 (..., 3)."""
    return jnp.round(jnp.clip(rgb, 0.0, 1.0) * 255.0).astype(jnp.uint8)


def add(db: KeyframeDB, frame: Frame) -> KeyframeDB:
    """Store a frame's pixels in the next free slot (or raise ``overflow`` when full).

    frame.pixel_index must have P entries (the database's ``pixels_per_keyframe``).
    """
    if frame.pixel_index.shape != (db.pixels_per_keyframe,):
        raise ValueError(f"keyframes.add: frame has {frame.pixel_index.shape} pixels, the database stores ({db.pixels_per_keyframe},)")
    has_space = db.count < db.capacity
    slot = jnp.minimum(db.count, db.capacity - 1)

    def put(stack, value):
        value = jnp.where(has_space, value.astype(stack.dtype), stack[slot])
        return jax.lax.dynamic_update_index_in_dim(stack, value, slot, axis=0)

    return db.replace(
        poses=put(db.poses, jnp.asarray(frame.c2w, jnp.float32)),
        pixel_index=put(db.pixel_index, jnp.asarray(frame.pixel_index, jnp.int32)),
        rgb=put(db.rgb, quantise_rgb(frame.rgb)),
        depth=put(db.depth, jnp.asarray(frame.depth, jnp.float32)),
        valid=put(db.valid, jnp.ones((), bool)),
        count=db.count + has_space.astype(jnp.int32),
        overflow=db.overflow | ~has_space,
    )


def sample_slots(db: KeyframeDB, key, n: int) -> tuple[jax.Array, jax.Array]:
    """n (keyframe, pixel) slots uniform over the stored rays (with replacement). -> (n,), (n,) int32.

    Every stored keyframe holds P rays, so a uniform keyframe then a uniform pixel is uniform over
    rays. An empty database yields slot (0, *) (the mapper always adds a keyframe first).
    """
    k_frame, k_pixel = jax.random.split(key)
    n_stored = jnp.maximum(db.count, 1)
    frame_idx = jax.random.randint(k_frame, (n,), 0, n_stored, jnp.int32)
    pixel_idx = jax.random.randint(k_pixel, (n,), 0, db.pixels_per_keyframe, jnp.int32)
    return frame_idx, pixel_idx


def gather_rays(db: KeyframeDB, frame_idx, pixel_idx) -> RayBatch:
    """World rays of stored slots. frame_idx, pixel_idx: (n,) int32 -> RayBatch of n rays."""
    pose = db.poses[frame_idx]  # (n, 4, 4)
    pix = db.pixel_index[frame_idx, pixel_idx]
    origins, directions = jax.vmap(lambda c2w, p: pixel_rays(db.camera, c2w, p[None]))(pose, pix)
    rgb = db.rgb[frame_idx, pixel_idx].astype(jnp.float32) / 255.0
    return RayBatch(origins[:, 0], directions[:, 0], rgb, db.depth[frame_idx, pixel_idx])


def sample(db: KeyframeDB, key, n: int) -> RayBatch:
    """n rays uniform over the stored rays (with replacement)."""
    return gather_rays(db, *sample_slots(db, key, n))
