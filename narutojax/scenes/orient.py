"""Orientation of input meshes: unit scale, up axis (x, y, z or gravity from the mesh), rotation.

A scene's world is metres with z up. An input mesh (a file, or a procedural variant such as a
``tilt``-ed "hand-held scan") is brought there by one similarity transform

    v_world = s * R_rot @ R_up @ v_input,      to_world = [[s R_rot R_up, 0], [0, 0, 0, 1]]  (4, 4)

with ``s`` = ``scene.unit_scale``, ``R_up`` from ``scene.up_axis`` ("z": identity, "y" / "x":
the fixed rotations taking that axis to z, "auto": ``estimate_up``) and ``R_rot`` from
``scene.rotation`` (three extrinsic x-y-z Euler angles in degrees, or a 3x3 matrix). The Scene
records ``to_world``; ``to_input_frame`` / ``poses_to_input_frame`` undo it so that meshes and
trajectories can be exported in the input's own frame.

Gravity from the mesh (``up_axis="auto"``) is ``narutojax.scenes.gravity``: a floor estimate that
does not trust face winding, then (``align_walls``) a turn about the vertical that lines the walls
up with x and y, so that the axis-aligned bound fits the room.
"""

from __future__ import annotations

import numpy as np

from narutojax.scenes.base import SceneError
from narutojax.scenes.gravity import estimate_up, up_rotation, wall_yaw, yaw_matrix

UP_AXES = ("x", "y", "z", "auto")
UP_ROTATIONS = {
    "z": np.eye(3),
    # y up (glTF convention) -> z up: a +90 degree rotation about x.
    "y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
    # x up -> z up: the cyclic permutation (x, y, z) -> (y, z, x).
    "x": np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]),
}
ORTHONORMAL_TOL = 1e-3  # max |R^T R - I| accepted for a rotation given as a matrix


def euler_matrix(degrees) -> np.ndarray:
    """Extrinsic x-y-z Euler angles (degrees, rotations about the fixed x, then y, then z axes)
    -> (3, 3) float64 ``Rz @ Ry @ Rx``."""
    ax, ay, az = np.radians(np.asarray(degrees, np.float64))
    cx, sx, cy, sy, cz, sz = np.cos(ax), np.sin(ax), np.cos(ay), np.sin(ay), np.cos(az), np.sin(az)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
    ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
    return rz @ ry @ rx


def rotation_matrix(value, where: str = "scene.rotation") -> np.ndarray:
    """Parse a rotation setting -> (3, 3) float64 proper rotation.

    value: () or None (identity), three Euler angles in degrees (extrinsic x-y-z, ``euler_matrix``)
    or a 3x3 matrix as nested sequences (orthonormal within ``ORTHONORMAL_TOL``, det +1; it is
    projected onto the nearest rotation). Raises SceneError naming ``where`` otherwise.
    """
    if value is None or (isinstance(value, (tuple, list)) and len(value) == 0):
        return np.eye(3)
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise SceneError(f"{where}: expected 3 Euler angles in degrees or a 3x3 matrix, got {value!r}") from None
    if arr.shape not in ((3,), (3, 3)):
        raise SceneError(f"{where}: expected 3 Euler angles in degrees (extrinsic x-y-z) or a 3x3 matrix, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise SceneError(f"{where}: non-finite values {arr.tolist()}")
    if arr.shape == (3,):
        return euler_matrix(arr)
    error = float(np.abs(arr.T @ arr - np.eye(3)).max())
    if error > ORTHONORMAL_TOL:
        raise SceneError(f"{where}: the 3x3 matrix is not orthonormal (max |R^T R - I| = {error:.3g} > {ORTHONORMAL_TOL})")
    if np.linalg.det(arr) < 0:
        raise SceneError(f"{where}: the 3x3 matrix is a reflection (det -1); expected a rotation")
    u, _, vt = np.linalg.svd(arr)
    return u @ vt


def orientation(vertices, faces, unit_scale: float = 1.0, up_axis: str = "z", rotation=(), where: str = "scene", align_walls: bool = True) -> np.ndarray:
    """The (4, 4) float64 ``to_world`` transform of an input mesh (see the module docstring).

    vertices: (V, 3) in the input's frame and units; faces: (F, 3) (used for up_axis "auto");
    unit_scale > 0; up_axis: x, y, z or auto; rotation: see ``rotation_matrix``; align_walls: with
    up_axis auto, also turn about the vertical so the walls line up with x and y. Raises
    SceneError naming ``<where>.up_axis`` / ``.unit_scale`` / ``.rotation``.
    """
    if up_axis not in UP_AXES:
        raise SceneError(f"{where}.up_axis must be one of {', '.join(UP_AXES)}, got {up_axis!r}")
    if not np.isfinite(unit_scale) or unit_scale <= 0:
        raise SceneError(f"{where}.unit_scale must be a positive number, got {unit_scale!r}")
    rot = rotation_matrix(rotation, f"{where}.rotation")
    if up_axis == "auto":
        up = up_rotation(estimate_up(vertices, faces, f"{where}.up_axis=auto").up)
        if align_walls:
            up = yaw_matrix(wall_yaw(np.asarray(vertices, np.float64) @ up.T, faces)) @ up
    else:
        up = UP_ROTATIONS[up_axis]
    out = np.eye(4)
    out[:3, :3] = float(unit_scale) * (rot @ up)
    return out


def apply_transform(points, transform) -> np.ndarray:
    """Points (N, 3) mapped by a (4, 4) affine transform -> (N, 3) float64."""
    points = np.asarray(points, np.float64)
    transform = np.asarray(transform, np.float64)
    return points @ transform[:3, :3].T + transform[:3, 3]


def is_identity(transform, tol: float = 1e-12) -> bool:
    """Whether a (4, 4) transform is the identity (within ``tol``)."""
    return bool(np.abs(np.asarray(transform, np.float64) - np.eye(4)).max() <= tol)


def to_input_frame(points, to_world) -> np.ndarray:
    """World points (N, 3) (e.g. a reconstructed mesh's vertices) back in the input mesh's frame
    and units: the inverse of ``to_world`` (4, 4). -> (N, 3) float64."""
    return apply_transform(points, np.linalg.inv(np.asarray(to_world, np.float64)))


def poses_to_input_frame(c2w, to_world) -> np.ndarray:
    """Camera-to-world poses (N, 4, 4) or (4, 4) in the input mesh's frame -> same shape float64.

    The camera centre goes through the inverse of ``to_world`` (units included); the rotation
    is that of ``to_world`` without its scale, so the result stays a rigid pose.
    """
    c2w = np.asarray(c2w, np.float64)
    to_world = np.asarray(to_world, np.float64)
    scale = np.cbrt(np.linalg.det(to_world[:3, :3]))
    rot = to_world[:3, :3] / scale
    out = np.array(c2w, copy=True)
    out[..., :3, :3] = np.einsum("ji,...jk->...ik", rot, c2w[..., :3, :3])
    out[..., :3, 3] = to_input_frame(c2w[..., :3, 3].reshape(-1, 3), to_world).reshape(c2w[..., :3, 3].shape)
    return out


def up_in_input(to_world) -> np.ndarray:
    """The world's +z expressed in the input's frame, (3,) unit: the up axis the transform applied."""
    rot = np.asarray(to_world, np.float64)[:3, :3]
    up = np.linalg.solve(rot, [0.0, 0.0, 1.0])
    return up / np.linalg.norm(up)


def describe(to_world, up_axis: str = "z") -> str:
    """One phrase for summaries: the up axis setting and the angle between input +z and the applied up."""
    up = up_in_input(to_world)
    angle = float(np.degrees(np.arccos(np.clip(up[2], -1.0, 1.0))))
    return f"up {up_axis} (input up {np.round(up, 3).tolist()}, {angle:.1f} deg from input +z)"


def scene_record(scene) -> dict:
    """What a run folder's config.json records of its loaded scene (under ``derived``):
    ``scene_to_world``, the 4x4 applied to the input mesh (unit scale, up axis, rotation), and
    ``scene_bound`` (3, 2), the bound used."""
    to_world = getattr(scene, "to_world", None)
    return {
        "scene_to_world": np.asarray(np.eye(4) if to_world is None else to_world, np.float64).tolist(),
        "scene_bound": np.asarray(scene.bound, np.float64).tolist(),
    }
