"""Orientation of input meshes: unit scale, up axis (x, y, z or gravity from the mesh), rotation.

A scene's world is metres with z up. An input mesh (a file, or a procedural variant such as a
``tilt``-ed "hand-held scan") is brought there by one similarity transform

    v_world = s * R_rot @ R_up @ v_input,      to_world = [[s R_rot R_up, 0], [0, 0, 0, 1]]  (4, 4)

with ``s`` = ``scene.unit_scale``, ``R_up`` from ``scene.up_axis`` ("z": identity, "y" / "x":
the fixed rotations taking that axis to z, "auto": ``estimate_up``) and ``R_rot`` from
``scene.rotation`` (three extrinsic x-y-z Euler angles in degrees, or a 3x3 matrix). The Scene
records ``to_world``; ``to_input_frame`` / ``poses_to_input_frame`` undo it so that meshes and
trajectories can be exported in the input's own frame.

Gravity from the mesh (``estimate_up``): area-weighted face normals are clustered (a cube-map
histogram seeds a mean shift on the sphere); for every cluster direction d the largest plane of
faces facing d within 15 cm of the bottom of the mesh along d is found (a 2 cm height histogram
of those faces, then a weighted plane fit of its faces' centroids). In a closed room the floor,
the ceiling and each wall are all such "bottom planes" (every shell face points into the room),
so the score of d is that plane's area plus twice the net area of the surfaces facing d minus
those facing -d between the bottom and top planes: the tops of things that stand on the floor
face up while their bottoms are hidden, which is what tells the floor from the ceiling and from
a wall. All host numpy, float64.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from narutojax.scenes.base import SceneError

UP_AXES = ("x", "y", "z", "auto")
UP_ROTATIONS = {
    "z": np.eye(3),
    # y up (glTF convention) -> z up: a +90 degree rotation about x.
    "y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
    # x up -> z up: the cyclic permutation (x, y, z) -> (y, z, x).
    "x": np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]),
}
ORTHONORMAL_TOL = 1e-3  # max |R^T R - I| accepted for a rotation given as a matrix
SUPPORT_WEIGHT = 2.0  # weight of the net facing area in the floor score (see the module docstring)
FACING_DEG = 20.0  # a face "faces" a direction when its normal is within this angle of it (scan noise tilts small faces)
_SEED_BINS = 12  # cube-map histogram cells per face side for the normal clusters
_MAX_FACES = 100_000  # larger meshes are thinned (every k-th face) for the estimate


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


def rotation_between(a, b) -> np.ndarray:
    """The smallest rotation taking unit vector a (3,) to unit vector b (3,) -> (3, 3) float64."""
    a = np.asarray(a, np.float64) / np.linalg.norm(a)
    b = np.asarray(b, np.float64) / np.linalg.norm(b)
    v, c = np.cross(a, b), float(a @ b)
    if c < -1.0 + 1e-12:  # opposite: half a turn about any axis perpendicular to a
        axis = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    k = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + k + k @ k / (1.0 + c)


@dataclass(frozen=True)
class GravityEstimate:
    """Result of ``estimate_up`` in the input mesh's frame.

    up: (3,) unit vector, the floor's normal (pointing into the room); floor_height: the floor
    plane's offset along ``up`` (m, input units); floor_area: its area; score: the winning score
    and runner_up: the best score of a direction more than 30 degrees away (0 when none);
    directions: (K, 3) the cluster directions considered, scores: (K,) their scores.
    """

    up: np.ndarray
    floor_height: float
    floor_area: float
    score: float
    runner_up: float
    directions: np.ndarray
    scores: np.ndarray

    @property
    def tilt_deg(self) -> float:
        """Angle between the input's +z and the estimated up, degrees."""
        return float(np.degrees(np.arccos(np.clip(self.up[2], -1.0, 1.0))))


def _face_data(vertices, faces):
    """Centroids (F, 3), unit normals (F, 3) and areas (F,) of non-degenerate faces, float64.

    Meshes over ``_MAX_FACES`` faces are thinned to every k-th face, areas scaled by k."""
    vertices = np.asarray(vertices, np.float64)
    faces = np.asarray(faces)
    stride = int(np.ceil(len(faces) / _MAX_FACES)) if len(faces) > _MAX_FACES else 1
    faces = faces[::stride]
    tri = vertices[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(cross, axis=1)
    ok = norm > 1e-12
    return tri[ok].mean(axis=1), cross[ok] / norm[ok, None], 0.5 * stride * norm[ok]


def _seed_directions(normals, areas, count: int = 24) -> np.ndarray:
    """Area-weighted mean normal of the ``count`` heaviest cube-map histogram cells -> (<=count, 3)."""
    axis = np.abs(normals).argmax(axis=1)
    sign = np.take_along_axis(normals, axis[:, None], 1)[:, 0] > 0
    rows = np.arange(len(normals))
    major = np.abs(normals[rows, axis])
    u = normals[rows, (axis + 1) % 3] / major
    v = normals[rows, (axis + 2) % 3] / major
    iu = np.clip(((u + 1) * 0.5 * _SEED_BINS).astype(np.int64), 0, _SEED_BINS - 1)
    iv = np.clip(((v + 1) * 0.5 * _SEED_BINS).astype(np.int64), 0, _SEED_BINS - 1)
    cell = ((axis * 2 + sign) * _SEED_BINS + iu) * _SEED_BINS + iv
    n_cells = 6 * _SEED_BINS * _SEED_BINS
    weight = np.bincount(cell, weights=areas, minlength=n_cells)
    summed = np.stack([np.bincount(cell, weights=areas * normals[:, k], minlength=n_cells) for k in range(3)], axis=1)
    order = np.argsort(-weight, kind="stable")[:count]
    order = order[weight[order] > 0]
    seeds = summed[order]
    return seeds / np.maximum(np.linalg.norm(seeds, axis=1, keepdims=True), 1e-12)


def _mean_shift(d, normals, areas) -> np.ndarray:
    """Refine a direction (3,) to the area-weighted mean of the normals around it (15 then 5 degrees)."""
    for cos_window, steps in ((np.cos(np.radians(15.0)), 4), (np.cos(np.radians(5.0)), 4)):
        for _ in range(steps):
            near = normals @ d > cos_window
            if not near.any():
                return d
            mean = (areas[near, None] * normals[near]).sum(axis=0)
            d = mean / np.linalg.norm(mean)
    return d


def _weighted_quantile(values, weights, q: float) -> float:
    order = np.argsort(values, kind="stable")
    cum = np.cumsum(weights[order])
    return float(values[order][min(np.searchsorted(cum, q * cum[-1]), len(order) - 1)])


def _bottom_plane(d, centres, normals, areas, window: float = 0.15, bin_size: float = 0.02, half: float = 0.03, tight: float = 0.01):
    """The largest plane facing d near the bottom of the mesh along d.

    The plane is the peak of a ``bin_size`` height histogram of the faces facing d within
    ``window`` of the bottom (a 0.2 % area quantile of all face heights); its direction is
    refitted twice to the centroids of its faces within ``tight`` of the plane (area-weighted
    principal axes). Returns (refined direction (3,), plane offset along it, plane area (faces
    within ``half``), net facing area between the bottom and top planes).
    """
    cos_facing = np.cos(np.radians(FACING_DEG))
    height, facing = centres @ d, normals @ d
    lo = _weighted_quantile(height, areas, 0.002)
    near = (facing > cos_facing) & (height < lo + window)
    if not near.any():
        return d, lo, 0.0, 0.0
    k = np.floor((height[near] - lo) / bin_size).astype(np.int64)
    hist = np.bincount(np.clip(k, 0, None), weights=areas[near])
    level = lo + (int(hist.argmax()) + 0.5) * bin_size
    band = half
    for _ in range(3):  # fit the plane, then refit to the faces close to it
        plane = (facing > cos_facing) & (np.abs(height - level) < band)
        weight = areas[plane]
        centre = (weight[:, None] * centres[plane]).sum(axis=0) / weight.sum()
        offset = centres[plane] - centre
        cov = (weight[:, None, None] * offset[:, :, None] * offset[:, None, :]).sum(axis=0)
        evals, evecs = np.linalg.eigh(cov)
        if evals[1] > 1e-4 * max(evals[2], 1e-12) and weight.sum() > 0.05:  # spans two directions
            fitted = evecs[:, 0] * np.sign(evecs[:, 0] @ d)
            if fitted @ d > np.cos(np.radians(5.0)):
                d = fitted
        height, facing = centres @ d, normals @ d
        level, band = float(centre @ d), tight
    plane = (facing > cos_facing) & (np.abs(height - level) < half)
    top = _weighted_quantile(height, areas, 0.998)
    inner = (height > level + half) & (height < top - half)
    net = float(areas[inner & (facing > cos_facing)].sum() - areas[inner & (facing < -cos_facing)].sum())
    return d, level, float(areas[plane].sum()), net


def estimate_up(vertices, faces, where: str = "scene.up_axis=auto") -> GravityEstimate:
    """Gravity from the mesh: the up direction (floor normal) in the mesh's own frame.

    vertices: (V, 3), faces: (F, 3) with normals pointing into the free space (counter-clockwise
    seen from it, as the procedural scenes, Replica and habitat meshes are). See the module
    docstring for the method. Raises SceneError naming ``where`` when no plane is found.
    """
    centres, normals, areas = _face_data(vertices, faces)
    if len(areas) == 0:
        raise SceneError(f"{where}: the mesh has no non-degenerate faces to estimate gravity from")
    chosen: list[np.ndarray] = []
    for seed in _seed_directions(normals, areas):
        d = _mean_shift(seed, normals, areas)
        if all(d @ c < np.cos(np.radians(10.0)) for c in chosen):
            chosen.append(d)
        if len(chosen) >= 10:
            break
    results = [_bottom_plane(d, centres, normals, areas) for d in chosen]
    scores = np.array([area + SUPPORT_WEIGHT * net for _, _, area, net in results])
    directions = np.array([r[0] for r in results])
    best = int(scores.argmax())
    if results[best][2] <= 0:
        raise SceneError(f"{where}: found no floor plane (no large plane at the bottom of the mesh along its normal)")
    far = directions @ directions[best] < np.cos(np.radians(30.0))
    runner = float(scores[far].max()) if far.any() else 0.0
    d, height, area, _ = results[best]
    return GravityEstimate(
        up=d, floor_height=height, floor_area=area, score=float(scores[best]), runner_up=runner, directions=directions, scores=scores
    )


def orientation(vertices, faces, unit_scale: float = 1.0, up_axis: str = "z", rotation=(), where: str = "scene") -> np.ndarray:
    """The (4, 4) float64 ``to_world`` transform of an input mesh (see the module docstring).

    vertices: (V, 3) in the input's frame and units; faces: (F, 3) (used for up_axis "auto");
    unit_scale > 0; up_axis: x, y, z or auto; rotation: see ``rotation_matrix``. Raises
    SceneError naming ``<where>.up_axis`` / ``.unit_scale`` / ``.rotation``.
    """
    if up_axis not in UP_AXES:
        raise SceneError(f"{where}.up_axis must be one of {', '.join(UP_AXES)}, got {up_axis!r}")
    if not np.isfinite(unit_scale) or unit_scale <= 0:
        raise SceneError(f"{where}.unit_scale must be a positive number, got {unit_scale!r}")
    rot = rotation_matrix(rotation, f"{where}.rotation")
    if up_axis == "auto":
        up = rotation_between(estimate_up(vertices, faces, f"{where}.up_axis=auto").up, [0.0, 0.0, 1.0])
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
