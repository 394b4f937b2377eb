"""Poses, look-at, quaternions and SLERP, pinhole and equirectangular ray directions.

Conventions (used everywhere in narutojax):
- World frame: metres, z up.
- Camera frame: OpenCV, x right, y down, z forward (optical axis).
- A pose ``c2w`` is a 4x4 camera-to-world matrix; its last column is the camera centre.
- Depth is z-depth (distance along the optical axis), as in Replica / Habitat. Camera ray
  directions are ``((u - cx) / fx, (v - cy) / fy, 1)``, NOT unit length, so that the point at
  depth ``D`` on a ray is ``origin + D * direction``.
- Quaternions are (w, x, y, z), unit length.

All functions work on jax arrays (and numpy arrays) and are jit / vmap friendly.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

WORLD_UP = (0.0, 0.0, 1.0)


def look_at(eye, target, up=WORLD_UP):
    """Camera-to-world pose looking from ``eye`` at ``target``.

    eye: (3,), target: (3,), up: (3,) -> c2w (4, 4). The camera's y axis (down in the image)
    points as close to ``-up`` as the view direction allows; straight up/down views fall back
    to the world x axis as image-right hint.
    """
    eye = jnp.asarray(eye, jnp.float32)
    forward = jnp.asarray(target, jnp.float32) - eye
    forward = forward / jnp.maximum(jnp.linalg.norm(forward), 1e-12)
    up = jnp.asarray(up, jnp.float32)
    right = jnp.cross(forward, up)
    norm = jnp.linalg.norm(right)
    fallback = jnp.cross(forward, jnp.array([0.0, 1.0, 0.0], jnp.float32))
    right = jnp.where(norm > 1e-6, right / jnp.maximum(norm, 1e-12), fallback / jnp.maximum(jnp.linalg.norm(fallback), 1e-12))
    down = jnp.cross(forward, right)
    rot = jnp.stack([right, down, forward], axis=1)
    return pose_from(rot, eye)


def pose_from(rotation, translation):
    """Build a 4x4 pose. rotation: (3, 3), translation: (3,) -> (4, 4)."""
    top = jnp.concatenate([jnp.asarray(rotation, jnp.float32), jnp.asarray(translation, jnp.float32)[:, None]], axis=1)
    return jnp.concatenate([top, jnp.array([[0.0, 0.0, 0.0, 1.0]], jnp.float32)], axis=0)


def pixel_directions(pixels, intrinsics):
    """Camera-frame ray directions (z = 1) of pixel coordinates.

    pixels: (..., 2) as (u, v) = (column, row), pixel centres at integers; intrinsics: (fx, fy, cx, cy)
    -> (..., 3).
    """
    fx, fy, cx, cy = intrinsics
    pixels = jnp.asarray(pixels, jnp.float32)
    x = (pixels[..., 0] - cx) / fx
    y = (pixels[..., 1] - cy) / fy
    return jnp.stack([x, y, jnp.ones_like(x)], axis=-1)


def image_pixels(width: int, height: int) -> np.ndarray:
    """All pixel coordinates (u, v) of an image, row-major. -> (height * width, 2) float32."""
    v, u = np.meshgrid(np.arange(height, dtype=np.float32), np.arange(width, dtype=np.float32), indexing="ij")
    return np.stack([u.ravel(), v.ravel()], axis=-1)


def rays_to_world(c2w, directions_cam):
    """World-frame rays of camera-frame directions. c2w: (4, 4), directions_cam: (N, 3)
    -> origins (N, 3), directions (N, 3) (not normalised: depth stays z-depth)."""
    directions = directions_cam @ c2w[:3, :3].T
    origins = jnp.broadcast_to(c2w[:3, 3], directions.shape)
    return origins, directions


def equirect_directions(width: int, height: int) -> np.ndarray:
    """Unit world-frame directions of an equirectangular panorama (z up, longitude along u).

    -> (height * width, 3) float32; row 0 looks up, the last row down.
    """
    lon = (np.arange(width, dtype=np.float64) + 0.5) / width * 2.0 * np.pi - np.pi
    lat = np.pi / 2 - (np.arange(height, dtype=np.float64) + 0.5) / height * np.pi
    lat, lon = np.meshgrid(lat, lon, indexing="ij")
    dirs = np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], axis=-1)
    return dirs.reshape(-1, 3).astype(np.float32)


# ----------------------------------------------------------------------------- rotations


def quat_to_rotmat(q):
    """Unit quaternion (w, x, y, z): (4,) -> rotation matrix (3, 3)."""
    q = q / jnp.linalg.norm(q)
    w, x, y, z = q[0], q[1], q[2], q[3]
    return jnp.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotmat_to_quat(r):
    """Rotation matrix (3, 3) -> unit quaternion (w, x, y, z) (4,), w >= 0.

    Branch-free (Shepperd's method with all four candidates, best-conditioned one chosen).
    """
    r = jnp.asarray(r, jnp.float32)
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    cands = jnp.stack(
        [
            jnp.array([1 + tr, r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]),
            jnp.array([r[2, 1] - r[1, 2], 1 + r[0, 0] - r[1, 1] - r[2, 2], r[0, 1] + r[1, 0], r[0, 2] + r[2, 0]]),
            jnp.array([r[0, 2] - r[2, 0], r[0, 1] + r[1, 0], 1 - r[0, 0] + r[1, 1] - r[2, 2], r[1, 2] + r[2, 1]]),
            jnp.array([r[1, 0] - r[0, 1], r[0, 2] + r[2, 0], r[1, 2] + r[2, 1], 1 - r[0, 0] - r[1, 1] + r[2, 2]]),
        ]
    )
    diag = jnp.array([1 + tr, 1 + r[0, 0] - r[1, 1] - r[2, 2], 1 - r[0, 0] + r[1, 1] - r[2, 2], 1 - r[0, 0] - r[1, 1] + r[2, 2]])
    q = cands[jnp.argmax(diag)]
    q = q / jnp.linalg.norm(q)
    return jnp.where(q[0] < 0, -q, q)


def quat_angle(q0, q1):
    """Rotation angle in radians between two unit quaternions. (4,), (4,) -> ()."""
    dot = jnp.clip(jnp.abs(jnp.dot(q0, q1)), 0.0, 1.0)
    return 2.0 * jnp.arccos(dot)


def rotation_angle(r0, r1):
    """Angle in radians of the relative rotation r0^T r1. (3, 3), (3, 3) -> ()."""
    cos = (jnp.trace(r0.T @ r1) - 1.0) / 2.0
    return jnp.arccos(jnp.clip(cos, -1.0, 1.0))


def slerp(q0, q1, t):
    """Spherical linear interpolation along the short arc. q0, q1: (4,), t: () -> (4,)."""
    dot = jnp.dot(q0, q1)
    q1 = jnp.where(dot < 0, -q1, q1)
    dot = jnp.abs(dot)
    theta = jnp.arccos(jnp.clip(dot, -1.0, 1.0))
    sin_theta = jnp.sin(theta)
    small = sin_theta < 1e-6
    safe_sin = jnp.where(small, 1.0, sin_theta)
    a = jnp.where(small, 1.0 - t, jnp.sin((1.0 - t) * theta) / safe_sin)
    b = jnp.where(small, t, jnp.sin(t * theta) / safe_sin)
    q = a * q0 + b * q1
    return q / jnp.linalg.norm(q)


def rotate_toward(r_from, r_to, max_angle):
    """Rotate from ``r_from`` toward ``r_to`` by at most ``max_angle`` radians (SLERP).

    r_from, r_to: (3, 3), max_angle: () -> rotation (3, 3).
    """
    q0 = rotmat_to_quat(r_from)
    q1 = rotmat_to_quat(r_to)
    angle = quat_angle(q0, q1)
    t = jnp.where(angle > max_angle, max_angle / jnp.maximum(angle, 1e-12), 1.0)
    return quat_to_rotmat(slerp(q0, q1, t))


# ----------------------------------------------------------------------------- tangent space


def so3_exp(omega):
    """Rotation matrix of an axis-angle vector (Rodrigues). omega: (3,) radians -> (3, 3).

    Exact gradients at omega = 0 (second-order Taylor terms below 1e-8 rad^2)."""
    omega = jnp.asarray(omega, jnp.float32)
    theta2 = jnp.dot(omega, omega)
    small = theta2 < 1e-8
    safe2 = jnp.where(small, 1.0, theta2)
    theta = jnp.sqrt(safe2)
    a = jnp.where(small, 1.0 - theta2 / 6.0, jnp.sin(theta) / theta)
    b = jnp.where(small, 0.5 - theta2 / 24.0, (1.0 - jnp.cos(theta)) / safe2)
    wx, wy, wz = omega[0], omega[1], omega[2]
    k = jnp.array([[0.0, -wz, wy], [wz, 0.0, -wx], [-wy, wx, 0.0]], jnp.float32)
    return jnp.eye(3, dtype=jnp.float32) + a * k + b * (k @ k)


def so3_log(r):
    """Axis-angle vector of a rotation matrix. r: (3, 3) -> (3,) radians (angle in [0, pi])."""
    q = rotmat_to_quat(r)
    w = jnp.clip(q[0], -1.0, 1.0)
    v = q[1:]
    s = jnp.linalg.norm(v)
    angle = 2.0 * jnp.arctan2(s, w)
    scale = jnp.where(s < 1e-8, 2.0, angle / jnp.maximum(s, 1e-12))
    return scale * v


def pose_inverse(pose):
    """Inverse of a rigid pose. pose: (4, 4) -> (4, 4)."""
    rot = pose[:3, :3]
    return pose_from(rot.T, -rot.T @ pose[:3, 3])


def orthonormal_pose(pose):
    """The pose with its rotation re-orthonormalised (through its quaternion). (4, 4) -> (4, 4)."""
    return pose_from(quat_to_rotmat(rotmat_to_quat(pose[:3, :3])), pose[:3, 3])


def tangent_update(pose, xi, pivot=None):
    """A pose moved in its tangent space: rotation R Exp(omega) (camera-frame axis-angle) about the
    world point ``pivot`` (None: the camera centre), then translation + v (world).

    pose: (4, 4), xi: (6,) = (omega (3,) rad, v (3,) m), pivot: (3,) or None -> (4, 4).
    With a pivot p the centre moves to p + R Exp(omega) R^T (t - p) + v (the same rotation)."""
    rot = pose[:3, :3]
    turn = so3_exp(xi[:3])
    centre = pose[:3, 3] if pivot is None else pivot + rot @ (turn @ (rot.T @ (pose[:3, 3] - pivot)))
    return pose_from(rot @ turn, centre + xi[3:])
