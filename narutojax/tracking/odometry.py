"""Depth odometry: frame-to-frame projective point-to-plane ICP (ours; the tracker's ``icp`` front end).

Each tracked frame casts a regular grid of depth pixels (every ``icp_stride``-th pixel of the mapper's
camera, both ways). Its camera-frame points are aligned to the previous frame's grid (the reference,
at the previous frame's estimated pose) as KinectFusion aligns a frame to its model (Newcombe et al.
2011): projective association (a point is paired with the reference pixel it projects to), the
point-to-plane residual n . (T p - v) (Chen and Medioni 1992) with the reference's normal n from
central differences, pairs farther apart than ``icp_max_dist`` or on a depth edge dropped, a Huber
weight (``icp_huber``), and ``icp_iters`` Gauss-Newton steps in the pose's tangent space
(``geometry.tangent_update``). The step is degeneracy-aware (``tracking.well_constrained_solve``,
``icp_degenerate``): a view of a wall and the floor fixes neither the slide along both, and there the
step keeps the motion prior instead of fitting noise. Depth alone never walks off an exact prior, as
the young neural map does (docs/HISTORY.md, session 11), so the map tracker can refine from here or
be left out (``tracking.iters = 0``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from narutojax import geometry
from narutojax.mapping.frame import CameraModel
from narutojax.tracking.keyframe_bank import KeyframeBank, empty_bank, overlap, store, world_system


@struct.dataclass
class OdometryReference:
    """What the odometry aligns a frame to: depth: (h, w) the previous frame's grid depths (0 or
    negative: no return), pose: (4, 4) its estimated camera-to-world pose, keyframes: the stored
    keyframes (``keyframe_bank.KeyframeBank``; None: tracking.icp_keyframes = 0)."""

    depth: jax.Array
    pose: jax.Array
    keyframes: KeyframeBank | None = None


def odometry_grid(camera: CameraModel, stride: int) -> tuple[np.ndarray, tuple[int, int]]:
    """The grid of pixels an odometry frame casts: every ``stride``-th pixel both ways, starting at
    stride // 2. -> (pixel indices (h * w,) int32 row-major, (h, w))."""
    if stride < 1:
        raise ValueError(f"config field tracking.icp_stride must be >= 1, got {stride}")
    us = np.arange(stride // 2, camera.width, stride)
    vs = np.arange(stride // 2, camera.height, stride)
    if len(us) < 3 or len(vs) < 3:
        raise ValueError(f"config field tracking.icp_stride={stride} leaves a grid of {len(us)} x {len(vs)} pixels of the {camera.width} x {camera.height} image (at least 3 x 3)")
    return (vs[:, None] * camera.width + us[None, :]).reshape(-1).astype(np.int32), (len(vs), len(us))


def smooth_points(points, depth, half_width: int, edge_jump: float):
    """Edge-aware box filter of a vertex map: each valid pixel's point becomes the mean of the points in
    its (2 half_width + 1)^2 window whose depth is within ``edge_jump`` of its own (a surface is not
    averaged with the one behind it; the mean of points on a plane stays on it, so its normals do too).
    points: (h, w, 3), depth: (h, w) (0: not valid) -> (h, w, 3)."""
    if half_width <= 0:
        return points
    h, w = depth.shape
    k = half_width
    pad_d = jnp.pad(depth, k)
    pad_p = jnp.pad(points, ((k, k), (k, k), (0, 0)))
    total, count = jnp.zeros_like(points), jnp.zeros_like(depth)
    for dv in range(-k, k + 1):
        for du in range(-k, k + 1):
            other = pad_d[k + dv : k + dv + h, k + du : k + du + w]
            near = (other > 0) & (jnp.abs(other - depth) <= edge_jump)
            total = total + jnp.where(near[..., None], pad_p[k + dv : k + dv + h, k + du : k + du + w], 0.0)
            count = count + near
    return jnp.where((depth > 0)[..., None], total / jnp.maximum(count, 1)[..., None], 0.0)


def vertex_normal_map(depth, dirs, radius: int, edge_jump: float, smooth: int = 0, max_bend_deg: float = 180.0, smooth_bend_deg: float = 10.0):
    """Camera-frame points and normals of a depth grid.

    depth: (h, w) z-depths (<= 0 or non-finite: no return), dirs: (h, w, 3) the pixels' directions
    (z = 1); radius: the central differences' half width in grid pixels; edge_jump: metres.
    A pixel's normal is its raw central-difference normal where that is flat (its four one-sided
    normals within ``max_bend_deg`` of it; a crease or corner bends them apart, 180: no test). With
    ``smooth`` > 0, where the raw normal is not flat (depth noise of sigma turns a 2-pixel difference by
    about sigma / baseline) the normal of the edge-aware smoothed points (``smooth_points``, that half
    width) is taken instead if it is flat within the stricter ``smooth_bend_deg`` (smoothing rounds a
    crease, so its blended normals must not pass).
    -> points (h, w, 3) of the unsmoothed depth, normals (h, w, 3) unit, facing the camera, ok (h, w)
    bool: the pixel and its 4 neighbours ``radius`` away have a return, none differs from it by more
    than ``edge_jump``, and its normal is flat."""
    h, w = depth.shape
    max_bend_cos = float(np.cos(np.radians(max_bend_deg))) - 1e-6
    valid = jnp.isfinite(depth) & (depth > 0)
    d = jnp.where(valid, depth, 0.0)
    raw_points = dirs * d[..., None]
    r = radius
    pad_d = jnp.pad(d, r)
    d_r, d_l, d_d, d_u = (pad_d[r + dv : r + dv + h, r + du : r + du + w] for du, dv in ((r, 0), (-r, 0), (0, r), (0, -r)))
    near = [jnp.abs(n - d) <= edge_jump for n in (d_r, d_l, d_d, d_u)]
    ok = valid & (d_r > 0) & (d_l > 0) & (d_d > 0) & (d_u > 0) & near[0] & near[1] & near[2] & near[3]
    normal, flat = _flat_normals(raw_points, r, max_bend_cos)
    if smooth > 0:  # where noise bends the raw normals, those of the smoothed points (if they are flat)
        smooth_normal, smooth_flat = _flat_normals(smooth_points(raw_points, d, smooth, edge_jump), r, float(np.cos(np.radians(smooth_bend_deg))) - 1e-6)
        normal = jnp.where(flat[..., None], normal, smooth_normal)
        flat = flat | smooth_flat
    return raw_points, normal, ok & flat


def _flat_normals(points, r: int, max_bend_cos: float):
    """Central-difference normals of a vertex map (h, w, 3), facing the camera, and whether each pixel
    is flat: its four one-sided normals (each from two neighbours ``r`` away) within the bend of the
    central one (a crease, wall meeting floor, bends them apart: its blended normal is no plane's).
    -> normals (h, w, 3), flat (h, w) bool."""
    h, w = points.shape[:2]
    pad_p = jnp.pad(points, ((r, r), (r, r), (0, 0)))
    right, left, down, up = (pad_p[r + dv : r + dv + h, r + du : r + du + w] for du, dv in ((r, 0), (-r, 0), (0, r), (0, -r)))

    def unit_facing(n):
        length = jnp.linalg.norm(n, axis=-1, keepdims=True)
        n = n / jnp.maximum(length, 1e-12)
        return jnp.where(jnp.sum(n * points, axis=-1, keepdims=True) > 0, -n, n), length[..., 0] > 0

    normal, flat = unit_facing(jnp.cross(right - left, down - up))
    for a, b in ((right, down), (down, left), (left, up), (up, right)):
        side, side_nonzero = unit_facing(jnp.cross(a - points, b - points))
        flat = flat & side_nonzero & (jnp.sum(side * normal, axis=-1) >= max_bend_cos)
    return normal, flat


def point_to_plane_system(rel, src_points, src_valid, ref_points, ref_normals, ref_ok, grid_intrinsics, max_dist: float, huber: float, interpolate: bool = False):
    """One Gauss-Newton linearisation of the projective point-to-plane objective.

    rel: (4, 4) the source camera in the reference camera's frame; src_points: (P, 3) source
    camera-frame points, src_valid: (P,) bool; ref_*: the reference's ``vertex_normal_map``;
    grid_intrinsics: (fx, fy, cx, cy) that project a camera-frame point to grid (column, row).
    Residual r_i = n . (R p_i + t - v) of each source point paired with the reference pixel it projects
    to, its Jacobian with respect to xi = (omega, v) of ``geometry.tangent_update`` (rel R Exp(omega),
    t + v): (p x R^T n, n).
    -> (hess (6, 6), grad (6,), cost (), n_matched () int32): hess = J^T W J, grad = J^T W r, with W the
    Huber weights (1 within ``huber`` metres, huber / |r| beyond); cost = sum W r^2."""
    h, w = ref_ok.shape
    fx, fy, cx, cy = grid_intrinsics
    rot, trans = rel[:3, :3], rel[:3, 3]
    q = src_points @ rot.T + trans[None, :]
    z = jnp.where(q[:, 2] > 1e-3, q[:, 2], 1.0)
    x, y = fx * q[:, 0] / z + cx, fy * q[:, 1] / z + cy
    if interpolate:  # the reference point and normal at the projection itself: on a plane the pair then differs only by noise
        col, row = jnp.floor(x).astype(jnp.int32), jnp.floor(y).astype(jnp.int32)
        inside = (q[:, 2] > 1e-3) & (col >= 0) & (col < w - 1) & (row >= 0) & (row < h - 1)
        col, row = jnp.clip(col, 0, w - 2), jnp.clip(row, 0, h - 2)
        fu, fv = (x - col)[:, None], (y - row)[:, None]
        corners = ((row, col, (1 - fu) * (1 - fv)), (row, col + 1, fu * (1 - fv)), (row + 1, col, (1 - fu) * fv), (row + 1, col + 1, fu * fv))
        v = sum(wt * ref_points[i, j] for i, j, wt in corners)
        n = sum(wt * ref_normals[i, j] for i, j, wt in corners)
        n = n / jnp.maximum(jnp.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
        usable = ref_ok[row, col] & ref_ok[row, col + 1] & ref_ok[row + 1, col] & ref_ok[row + 1, col + 1]
    else:
        col, row = jnp.round(x).astype(jnp.int32), jnp.round(y).astype(jnp.int32)
        inside = (q[:, 2] > 1e-3) & (col >= 0) & (col < w) & (row >= 0) & (row < h)
        col, row = jnp.clip(col, 0, w - 1), jnp.clip(row, 0, h - 1)
        v, n = ref_points[row, col], ref_normals[row, col]
        usable = ref_ok[row, col]
    matched = src_valid & inside & usable & (jnp.linalg.norm(q - v, axis=-1) <= max_dist)
    r = jnp.where(matched, jnp.sum(n * (q - v), axis=-1), 0.0)
    weight = jnp.where(matched, jnp.where(jnp.abs(r) <= huber, 1.0, huber / jnp.maximum(jnp.abs(r), 1e-12)), 0.0)
    jac = jnp.concatenate([jnp.cross(src_points, n @ rot), n], axis=-1)  # (P, 6); n @ rot = R^T n row-wise
    wj = jac * weight[:, None]
    return wj.T @ jac, wj.T @ r, jnp.sum(weight * r * r), jnp.sum(matched).astype(jnp.int32)


@dataclass(frozen=True)
class Odometry:
    """Pure depth-odometry functions of one camera and tracking config (see ``make_odometry``)."""

    pixel_index: np.ndarray  # (h * w,) int32 the grid pixels a frame casts
    shape: tuple[int, int]  # (h, w)
    dirs: jax.Array  # (h, w, 3) the grid pixels' camera-frame directions (z = 1)
    align: Callable  # (rel0 (4, 4), depth (h, w), reference depth (h, w)) -> (rel (4, 4), metrics)
    track: Callable  # (prior (4, 4), depth (h, w), OdometryReference) -> (pose (4, 4), metrics)
    next_reference: Callable  # (OdometryReference, depth (h, w), pose (4, 4), ok () bool) -> the next frame's OdometryReference
    keyframe_capacity: int = 0  # tracking.icp_keyframes

    def blank_reference(self) -> OdometryReference:
        """A reference with no returns and an empty keyframe bank (the first frame's pose is known, so
        it is never aligned to: its grid becomes the reference, ``next_reference`` with ok=True)."""
        bank = empty_bank(self.keyframe_capacity, self.shape) if self.keyframe_capacity > 0 else None
        return OdometryReference(depth=jnp.zeros(self.shape, jnp.float32), pose=jnp.eye(4, dtype=jnp.float32), keyframes=bank)


def grid_camera_intrinsics(intrinsics, stride: int) -> tuple:
    """The pinhole (fx, fy, cx, cy) of the odometry grid: every ``stride``-th pixel both ways, from
    pixel ``stride // 2``, of a camera with ``intrinsics``."""
    fx, fy, cx, cy = intrinsics
    s, off = float(stride), float(stride // 2)
    return (fx / s, fy / s, (cx - off) / s, (cy - off) / s)


PRIOR_FLOOR_M, PRIOR_FLOOR_DEG = 0.01, 1.0  # the motion prior's std without actuation noise (icp_prior_* = 0: from the noise model)


def prior_std(cfg, noise=None, relative=None):
    """The motion prior's per-axis std (rotation radians, translation metres): ``icp_prior_*`` where set
    (> 0); else from the noise model, hypot(``PRIOR_FLOOR_*``, the actuation noise std of the move
    ``relative`` (4, 4), ``actuation.move_std``), constants without actuation noise. -> two floats or two () arrays."""
    rotation = np.radians(cfg.icp_prior_rotation_deg) if cfg.icp_prior_rotation_deg > 0 else None
    translation = cfg.icp_prior_translation if cfg.icp_prior_translation > 0 else None
    if (rotation is None or translation is None) and noise is not None and noise.moves and relative is not None:
        from narutojax.actuation import move_std

        noise_rotation, noise_translation = move_std(noise, relative)
        rotation = jnp.hypot(np.radians(PRIOR_FLOOR_DEG), noise_rotation) if rotation is None else rotation
        translation = jnp.hypot(PRIOR_FLOOR_M, noise_translation) if translation is None else translation
    return (np.radians(PRIOR_FLOOR_DEG) if rotation is None else rotation), (PRIOR_FLOOR_M if translation is None else translation)


def plausible_correction(cfg, offset, std=None) -> jax.Array:
    """Whether a correction (6,) of the prior (rotation rad, translation m) lies within
    ``icp_max_correction`` prior standard deviations (std: ``prior_std``'s pair; None: the config's):
    one far outside the prior's spread is a wrong minimum (a view that fixes little, noise), not a move. -> () bool."""
    rotation, translation = prior_std(cfg) if std is None else std
    return (jnp.linalg.norm(offset[:3]) <= cfg.icp_max_correction * rotation) & (jnp.linalg.norm(offset[3:]) <= cfg.icp_max_correction * translation)


def map_steps(cfg, system, x0, offset0, iters: int, std=None):
    """``iters`` MAP Gauss-Newton steps of ``system(x) -> (hess, grad, cost, n)`` from the pose x0 (4, 4),
    ``offset0`` (6,) the correction of the prior so far. The motion prior is a Gaussian on the
    correction (std: ``prior_std``'s pair, None: the config's; against ``icp_residual_std``): a
    direction the view does not constrain (the slide along a wall) keeps the prior, the others follow
    the depth; a step with fewer than ``icp_min_matches`` pairs is not taken. -> (x, offset)."""
    rotation, translation = prior_std(cfg) if std is None else std
    if isinstance(rotation, float) and isinstance(translation, float):
        prior_info = jnp.asarray([1.0 / rotation**2] * 3 + [1.0 / translation**2] * 3, jnp.float32)
    else:
        prior_info = jnp.concatenate([jnp.full((3,), 1.0 / rotation**2), jnp.full((3,), 1.0 / translation**2)]).astype(jnp.float32)
    data_info = 1.0 / cfg.icp_residual_std**2

    def body(_, carry):
        x, offset = carry
        hess, grad, _, n_matched = system(x)
        delta = -jnp.linalg.solve(data_info * hess + jnp.diag(prior_info), data_info * grad + prior_info * offset)
        ok = (n_matched >= cfg.icp_min_matches) & jnp.all(jnp.isfinite(delta))
        delta = jnp.where(ok, delta, 0.0)
        return geometry.tangent_update(x, delta), offset + delta

    return jax.lax.fori_loop(0, iters, body, (x0, offset0))


def make_odometry(cfg, camera: CameraModel, noise=None) -> Odometry:
    """The ICP odometry of ``cfg`` (a ``TrackingConfig``: icp_stride, icp_iters, icp_max_dist, icp_huber,
    icp_residual_std, icp_prior_translation, icp_prior_rotation_deg, icp_max_correction,
    icp_normal_radius, icp_smooth, icp_max_bend_deg, icp_smooth_bend_deg, edge_jump, icp_min_matches) on the mapper's ``camera``;
    noise: the run's ``NoiseConfig`` (the motion prior follows it where ``icp_prior_*`` is 0, ``prior_std``; None: none).

    metrics: "matched" () share of the grid paired in the last iteration, "rms" () metres, the
    weighted residual, "odometry_ok" () bool (at least ``icp_min_matches`` pairs and a correction within ``icp_max_correction``
    prior standard deviations: else the prior is kept)."""
    pixel_index, shape = odometry_grid(camera, cfg.icp_stride)
    h, w = shape
    uv = np.stack([pixel_index % camera.width, pixel_index // camera.width], axis=-1)
    dirs = geometry.pixel_directions(uv, camera.intrinsics).reshape(h, w, 3)
    grid_intrinsics = grid_camera_intrinsics(camera.intrinsics, cfg.icp_stride)

    def source(depth):
        src_valid = jnp.isfinite(depth) & (depth > 0)
        return dirs * jnp.where(src_valid, depth, 0.0)[..., None], src_valid

    def reference_maps(ref_depth):
        return vertex_normal_map(ref_depth, dirs, cfg.icp_normal_radius, cfg.edge_jump, cfg.icp_smooth, cfg.icp_max_bend_deg, cfg.icp_smooth_bend_deg)

    def pair_system(src, ref_maps):
        """(rel (4, 4)) -> point_to_plane_system of the source points src = (points (P, 3), valid (P,))
        against the reference maps (points, normals, ok)."""
        return lambda rel: point_to_plane_system(rel, *src, *ref_maps, grid_intrinsics, cfg.icp_max_dist, cfg.icp_huber, cfg.icp_interpolate)

    def align_with_offset(rel0, src, ref_maps, std):
        """-> (rel, metrics, the accepted correction of rel0 (6,) in rel0's tangent space; 0 if refused)."""
        system = pair_system(src, ref_maps)
        rel, offset = map_steps(cfg, system, jnp.asarray(rel0, jnp.float32), jnp.zeros((6,), jnp.float32), cfg.icp_iters, std)
        rel = geometry.orthonormal_pose(rel)
        _, _, cost, n_matched = system(rel)
        ok = (n_matched >= cfg.icp_min_matches) & plausible_correction(cfg, offset, std)
        metrics = {"matched": n_matched.astype(jnp.float32) / (h * w), "rms": jnp.sqrt(cost / jnp.maximum(n_matched, 1)), "odometry_ok": ok}
        return jnp.where(ok, rel, rel0), metrics, jnp.where(ok, offset, 0.0)

    def flat(grid_src):
        points, valid = grid_src
        return points.reshape(-1, 3), valid.reshape(-1)

    def align(rel0, depth, ref_depth):
        rel, metrics, _ = align_with_offset(rel0, flat(source(depth)), reference_maps(ref_depth), prior_std(cfg, noise, rel0))
        return rel, metrics

    def refine(pose0, offset0, grid_src, previous_maps, reference: OdometryReference, std):
        """Frame-to-keyframe refinement (``keyframe_bank``): the previous frame (its maps
        ``previous_maps``) and the ``icp_keyframe_refs`` oldest stored keyframes that overlap the frame
        by at least ``icp_keyframe_min_overlap``, one joint Gauss-Newton system in the world
        parameterisation, from pose0 (the frame-to-frame estimate, ``offset0`` (6,) from the prior in
        world terms); grid_src: the frame's (points (h, w, 3), valid (h, w)).
        -> (pose (4, 4), whether it was accepted () bool, keyframes aligned to () int32)."""
        bank = reference.keyframes
        shares = overlap(bank, pose0, *grid_src, grid_intrinsics, cfg.icp_max_dist)
        capacity = bank.used.shape[0]
        # the oldest keyframes that overlap enough (by when they were stored): the older a keyframe the less drift it holds
        priority = jnp.where(shares >= cfg.icp_keyframe_min_overlap, bank.stored + 1 - bank.order, -1)
        top, index = jax.lax.top_k(priority, min(cfg.icp_keyframe_refs, capacity))
        # the previous frame with them (its pairs keep the estimate smooth; measured better than the keyframes alone)
        weights = jnp.concatenate([jnp.ones((1,), jnp.float32), (top > 0).astype(jnp.float32)])
        keyframe_maps = jax.vmap(reference_maps)(bank.depth[index])
        ref_maps = tuple(jnp.concatenate([prev[None], keys]) for prev, keys in zip(previous_maps, keyframe_maps))
        ref_poses = jnp.concatenate([reference.pose[None], bank.pose[index]])
        src = flat(grid_src)

        def joint(pose):
            def one(points, normals, ok, ref_pose):
                return world_system(pair_system(src, (points, normals, ok)), pose, ref_pose)

            hess, grad, cost, n = jax.vmap(one)(*ref_maps, ref_poses)
            return jnp.einsum("k,kij->ij", weights, hess), weights @ grad, weights @ cost, jnp.sum(weights * n)

        pose, offset = map_steps(cfg, joint, pose0, offset0, cfg.icp_keyframe_iters, std)
        pose = geometry.orthonormal_pose(pose)
        n_matched = joint(pose)[3]
        ok = (n_matched >= cfg.icp_min_matches) & plausible_correction(cfg, offset, std)
        return jnp.where(ok, pose, pose0), ok, jnp.sum(top > 0).astype(jnp.int32)

    def track(prior, depth, reference: OdometryReference):
        rel0 = geometry.pose_inverse(reference.pose) @ prior  # the move the prior assumes: the prior's spread follows it
        std = prior_std(cfg, noise, rel0)
        grid_src, previous_maps = source(depth), reference_maps(reference.depth)
        rel, metrics, offset = align_with_offset(rel0, flat(grid_src), previous_maps, std)
        pose = geometry.orthonormal_pose(reference.pose @ rel)
        if reference.keyframes is not None:
            # the frame-to-frame correction in world terms: the same rotation, the translation turned out of the reference's frame
            world_offset = jnp.concatenate([offset[:3], reference.pose[:3, :3] @ offset[3:]])
            pose, refined, n_keyframes = refine(pose, world_offset, grid_src, previous_maps, reference, std)
            metrics = {**metrics, "odometry_ok": metrics["odometry_ok"] | refined, "keyframes_aligned": n_keyframes}
        return pose, metrics

    def next_reference(reference: OdometryReference, depth, pose, ok) -> OdometryReference:
        """The reference the next frame aligns to: this frame's grid at its estimated pose, and the
        keyframe bank with this frame stored if ``ok`` and novel (``keyframe_bank.store``)."""
        bank = reference.keyframes
        if bank is not None:
            bank = store(bank, depth, pose, ok, cfg.icp_keyframe_translation, cfg.icp_keyframe_rotation_deg, cfg.icp_keyframe_replace)
        return OdometryReference(depth=jnp.asarray(depth, jnp.float32), pose=jnp.asarray(pose, jnp.float32), keyframes=bank)

    return Odometry(pixel_index=pixel_index, shape=shape, dirs=dirs, align=align, track=track, next_reference=next_reference, keyframe_capacity=cfg.icp_keyframes)
