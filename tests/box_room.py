"""An analytic box room with one obstacle, and poses in it: the odometry tests' scene (a plain slab test per ray)."""

import jax.numpy as jnp
import numpy as np
from scipy.spatial.transform import Rotation

from narutojax import geometry
from narutojax.mapping.frame import CameraModel

CAMERA = CameraModel(64, 48, (40.0, 40.0, 31.5, 23.5))
ROOM = (np.array([0.0, 0.0, 0.0]), np.array([4.0, 3.0, 2.5]))
OBSTACLE = (np.array([1.6, 1.9, 0.0]), np.array([2.2, 2.6, 0.9]))


def pose(rotvec, t):
    """A pose (4, 4) from a rotation vector (radians) and a translation."""
    out = np.eye(4)
    out[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    out[:3, 3] = t
    return out


def looking(position, target):
    """The camera-to-world pose (4, 4) at ``position`` looking at ``target``."""
    return np.asarray(geometry.look_at(jnp.asarray(position, jnp.float32), jnp.asarray(target, jnp.float32)), np.float64)


def box_room_depth(c2w, pixel_index, camera=CAMERA):
    """z-depth of pixels inside ROOM with the OBSTACLE on its floor, by a plain slab test per ray. -> (P,)."""
    index = np.asarray(pixel_index)
    fx, fy, cx, cy = camera.intrinsics
    cam = np.stack([(index % camera.width - cx) / fx, (index // camera.width - cy) / fy, np.ones(len(index))], axis=-1)
    d = cam @ c2w[:3, :3].T
    o = c2w[:3, 3]
    safe = np.where(np.abs(d) > 1e-12, d, 1e-12)
    t = np.min((np.where(d > 0, ROOM[1], ROOM[0]) - o) / safe, axis=1)
    lo, hi = (OBSTACLE[0] - o) / safe, (OBSTACLE[1] - o) / safe
    t_in, t_out = np.max(np.minimum(lo, hi), axis=1), np.min(np.maximum(lo, hi), axis=1)
    hit = (t_out >= t_in) & (t_in > 0)
    return np.where(hit, np.minimum(t, t_in), t).astype(np.float32)  # the direction's camera z is 1, so t is the z-depth
