"""The odometry's keyframe bank: frame-to-keyframe ICP that bounds frame-to-frame drift (ours).

Frame-to-frame ICP integrates every frame's error for good. A view of one wall at a metre fixes only
3 of the 6 pose directions; the other 3 follow the noisy motion prior, and that drift stays in the
estimate after the view turns to a corner again. KinectFusion (Newcombe et al. 2011) aligns each
frame to its fused model instead; keyframe-based dense odometry (Kerl, Sturm and Cremers 2013, DVO
SLAM) to stored keyframes. Here each frame, after its frame-to-frame alignment, is refined against the
previous frame and the ``icp_keyframe_refs`` oldest stored keyframes that overlap it enough (the
older, the less drift they hold), in one joint Gauss-Newton system with the same motion prior: a keyframe stored before the drift pulls the estimate back once the view constrains the drifted
directions again. A keyframe's own error lies mostly in the
directions its view did not fix, which are the directions its depth cannot pull.

The bank holds ``icp_keyframes`` depth grids with their estimated poses. A tracked frame (and the first,
known, one) is stored when no stored keyframe lies within ``icp_keyframe_translation`` metres and
``icp_keyframe_rotation_deg`` degrees of it, in the first free slot. A full bank stores no more (the
oldest keyframes, the least drifted, are kept), or with ``tracking.icp_keyframe_replace`` the new
keyframe takes the slot of the most redundant one: the keyframe nearest to another (in translation
over ``icp_keyframe_translation`` plus rotation over ``icp_keyframe_rotation_deg``), never the first
(the known start), so a long run keeps keyframes spread over where it went. ``order`` records when
each was stored: "oldest" is by it, not by slot.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from narutojax import geometry

OVERLAP_STRIDE = 4  # every 4th grid point both ways estimates a keyframe's overlap with the frame


@struct.dataclass
class KeyframeBank:
    """Stored odometry keyframes: depth (K, h, w) grid depths, pose (K, 4, 4) estimated camera-to-world
    poses, used (K,) bool which slots hold one, order (K,) int32 when each was stored (0, 1, ...;
    the bank's count of stores is ``stored``, () int32)."""

    depth: jax.Array
    pose: jax.Array
    used: jax.Array
    order: jax.Array
    stored: jax.Array


def empty_bank(capacity: int, shape: tuple[int, int]) -> KeyframeBank:
    """A bank of ``capacity`` free slots for grids of ``shape`` (h, w)."""
    return KeyframeBank(
        depth=jnp.zeros((capacity, *shape), jnp.float32),
        pose=jnp.tile(jnp.eye(4, dtype=jnp.float32), (capacity, 1, 1)),
        used=jnp.zeros((capacity,), bool),
        order=jnp.zeros((capacity,), jnp.int32),
        stored=jnp.int32(0),
    )


def pose_distance(poses_a, poses_b, translation_scale: float, rotation_scale_deg: float):
    """Translation over ``translation_scale`` plus rotation over ``rotation_scale_deg`` between each
    pose of (A, 4, 4) and each of (B, 4, 4). -> (A, B)."""
    distance = jnp.linalg.norm(poses_a[:, None, :3, 3] - poses_b[None, :, :3, 3], axis=-1)
    angle = jax.vmap(lambda r: jax.vmap(lambda q: geometry.rotation_angle(r, q))(poses_b[:, :3, :3]))(poses_a[:, :3, :3])
    return distance / max(translation_scale, 1e-9) + jnp.degrees(angle) / max(rotation_scale_deg, 1e-9)


def redundant_slot(bank: KeyframeBank, min_translation: float, min_rotation_deg: float) -> jax.Array:
    """The slot of the keyframe nearest to another one (``pose_distance``), never slot 0 (the first
    keyframe, the known start). -> () int32."""
    d = pose_distance(bank.pose, bank.pose, min_translation, min_rotation_deg)
    capacity = bank.used.shape[0]
    d = jnp.where(jnp.eye(capacity, dtype=bool) | ~bank.used[None, :], jnp.inf, d)
    nearest = jnp.where(bank.used & (jnp.arange(capacity) > 0), jnp.min(d, axis=1), jnp.inf)
    return jnp.argmin(nearest).astype(jnp.int32)


def store(bank: KeyframeBank, depth, pose, ok, min_translation: float, min_rotation_deg: float, replace: bool = False) -> KeyframeBank:
    """The bank with the frame (depth (h, w), pose (4, 4)) stored if ``ok`` () bool and no stored
    keyframe is within both ``min_translation`` metres and ``min_rotation_deg`` degrees of it, in the
    first free slot; a full bank is returned unchanged, or with ``replace`` the frame takes the most
    redundant keyframe's slot (``redundant_slot``)."""
    distance = jnp.linalg.norm(bank.pose[:, :3, 3] - pose[None, :3, 3], axis=-1)
    angle = jax.vmap(lambda r: geometry.rotation_angle(r, pose[:3, :3]))(bank.pose[:, :3, :3])
    near = bank.used & (distance < min_translation) & (angle < np.radians(min_rotation_deg))
    free = jnp.argmin(bank.used)  # the first free slot (0 when every slot is used)
    full = bank.used[free]
    if replace:
        slot = jnp.where(full, redundant_slot(bank, min_translation, min_rotation_deg), free)
        do = ok & ~jnp.any(near) & (~full | (bank.used.shape[0] > 1))
    else:
        slot, do = free, ok & ~jnp.any(near) & ~full
    return KeyframeBank(
        depth=jnp.where(do, bank.depth.at[slot].set(depth), bank.depth),
        pose=jnp.where(do, bank.pose.at[slot].set(pose), bank.pose),
        used=bank.used.at[slot].set(bank.used[slot] | do),
        order=jnp.where(do, bank.order.at[slot].set(bank.stored), bank.order),
        stored=bank.stored + do.astype(jnp.int32),
    )


def overlap(bank: KeyframeBank, pose, src_points, src_valid, grid_intrinsics, max_dist: float) -> jax.Array:
    """How much of a frame each keyframe sees: the share of the frame's sampled points (every
    ``OVERLAP_STRIDE``-th grid point both ways) that, placed by ``pose``, project into the keyframe's grid
    onto a return within ``max_dist`` of their depth there.

    pose: (4, 4), src_points: (h, w, 3) camera-frame points, src_valid: (h, w) bool -> (K,) in [0, 1]
    (-1 for a free slot)."""
    h, w = src_valid.shape
    points = src_points[OVERLAP_STRIDE // 2 :: OVERLAP_STRIDE, OVERLAP_STRIDE // 2 :: OVERLAP_STRIDE].reshape(-1, 3)
    valid = src_valid[OVERLAP_STRIDE // 2 :: OVERLAP_STRIDE, OVERLAP_STRIDE // 2 :: OVERLAP_STRIDE].reshape(-1)
    fx, fy, cx, cy = grid_intrinsics

    def share(key_depth, key_pose):
        rel = geometry.pose_inverse(key_pose) @ pose
        q = points @ rel[:3, :3].T + rel[:3, 3][None, :]
        z = jnp.where(q[:, 2] > 1e-3, q[:, 2], 1.0)
        col, row = jnp.round(fx * q[:, 0] / z + cx).astype(jnp.int32), jnp.round(fy * q[:, 1] / z + cy).astype(jnp.int32)
        inside = (q[:, 2] > 1e-3) & (col >= 0) & (col < w) & (row >= 0) & (row < h)
        there = key_depth[jnp.clip(row, 0, h - 1), jnp.clip(col, 0, w - 1)]
        seen = valid & inside & (there > 0) & (jnp.abs(there - q[:, 2]) <= max_dist)
        return jnp.sum(seen) / jnp.maximum(jnp.sum(valid), 1)

    shares = jax.vmap(share)(bank.depth, bank.pose)
    return jnp.where(bank.used, shares, -1.0)


def world_system(system, pose, ref_pose):
    """A reference's point-to-plane system in the world parameterisation of the frame's pose.

    ``system(rel) -> (hess, grad, cost, n)`` linearises in the reference's frame, where the update
    (omega, v) of ``geometry.tangent_update`` moves rel = inv(ref_pose) pose; the same rotation and the
    world translation dt = R_ref v move the pose itself, so v = R_ref^T dt.
    pose, ref_pose: (4, 4) -> (hess (6, 6), grad (6,), cost (), n ()) with respect to (omega, dt)."""
    hess, grad, cost, n = system(geometry.pose_inverse(ref_pose) @ pose)
    to_ref = jnp.zeros((6, 6), jnp.float32).at[:3, :3].set(jnp.eye(3)).at[3:, 3:].set(ref_pose[:3, :3].T)
    return to_ref.T @ hess @ to_ref, to_ref.T @ grad, cost, n
