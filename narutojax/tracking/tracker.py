"""Camera tracking with the map frozen (Co-SLAM's tracker; the Neural SLAM rows of the paper's Table 2).

The pose of a new frame is optimised against the frozen map: an update xi = (omega, v) in the pose's
tangent space (``geometry.tangent_update``: rotation R Exp(omega) about the camera centre, camera-frame
axis-angle in radians; translation t + v in metres), starting at 0 from the prior pose (the motion
prior: ``motion_prior``). Each of ``iters`` iterations renders ``n_pixels`` rays drawn from the frame's
usable pixels, sums Co-SLAM's tracking losses (its training terms without smoothness: rgb, depth, sdf
band and free space with ``w_rgb`` / ``w_depth`` / ``w_sdf`` / ``w_free``), takes the gradient with
respect to xi only and steps two Adams (``lr_rot`` on omega, ``lr_trans`` on v; torch's default betas
(0.9, 0.999) and eps 1e-8, as Co-SLAM's torch.optim.Adam). With ``optimizer="gauss_newton"`` (ours)
each iteration instead takes a Levenberg-Marquardt step on the same losses written as residuals
(``tracking_residuals``; their Jacobian with respect to xi by 6 forward-mode derivatives): Adam's
steps are at most about its learning rate (1 mm, 0.06 deg), so 10 of them cannot undo a 1 cm prior
error; on a converged map Gauss-Newton does in a few, but on a young map it follows the map's errors
(Adam's small steps hold the prior better there), so Adam stays the default. With ``keep_best`` the evaluated pose of
lowest loss is returned (Co-SLAM's ``tracking.best``); an iteration with a non-finite loss or gradient
is skipped.

Pixels: a tracked frame casts ``pool_pixels`` random pixels at least ``border`` (full-resolution)
pixels inside the image, each with its 4-neighbour stencil ``edge_radius`` pixels away (5 pool rays;
``pixels``). ``frame_from`` keeps a pixel only when it and its neighbours have a return and no
neighbour's depth differs by more than ``edge_jump`` (pixels near depth edges and with invalid depth
are left out: their depth becomes 0). With ``max_depth_residual`` > 0 the tracker also leaves out the
pixels whose depth, rendered at the prior pose, differs from the measured one by more than that
(ours; as KinectFusion's ICP drops correspondences beyond a distance): on a young map those rays see
space the map has not learnt, and fitting them pulls the pose off. With ``max_sigma2`` > 0 (ours) the
pixels whose measured surface point, placed by the prior pose, has a map uncertainty sigma^2 above it
are left out: sigma^2 changes only where rays observed (paper section 3.2), so a surface no keyframe
saw keeps the initial value, whatever the young SDF guesses there. A frame with fewer than ``min_pixels`` usable pixels keeps the
prior pose.

Objectives: ``render`` (Co-SLAM's losses of rays rendered through the map, above) or ``surface``
(ours; ``surface_residuals``): each usable pixel's measured point, placed by the pose, should sit on the
map's zero level set, the residual its SDF in metres, Huber-weighted. One SDF query a pixel instead of
a rendered ray's 43 samples, so every usable pool pixel is used every iteration; the zero level set is
what every view trains to the same place, where the SDF band's targets (distances along the training
rays) differ from view to view. With ``gn_degenerate`` > 0 a Gauss-Newton step leaves out the
directions the frame does not constrain (``well_constrained_solve``): a view of one wall fixes neither
the slide along it nor the turn about its normal, and there the step would follow the map's errors.

The hash encoding is differentiated with respect to the points here: Adam uses the mapper's encoding
backend (the native CPU kernel has a points' gradient), Gauss-Newton the ``xla_autodiff`` path (its
Jacobian is forward-mode).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Callable

import jax
import jax.numpy as jnp
import optax

from narutojax import geometry
from narutojax.config import CameraConfig, TrackingConfig
from narutojax.mapping import losses
from narutojax.mapping.field import Field
from narutojax.mapping.frame import Frame, RayBatch, make_camera
from narutojax.mapping.render import render_rays
from narutojax.tracking.odometry import Odometry, make_odometry

STENCIL = ((0, 0), (1, 0), (-1, 0), (0, 1), (0, -1))  # (du, dv) of a pixel's depth-edge stencil, centre first
MOTION_PRIORS = ("command", "velocity", "previous")
OBJECTIVES = ("render", "surface")
FRONTENDS = ("none", "icp")
BACKENDS = ("map", "none")
METRIC_KEYS = ("loss_init", "loss", "usable", "tracked")


def check_tracking(cfg: TrackingConfig, camera_cfg: CameraConfig) -> int:
    """Validate ``cfg`` for the camera; -> the border in downsampled pixels. ValueError names the field."""
    if cfg.frontend not in FRONTENDS:
        raise ValueError(f"config field tracking.frontend must be one of {', '.join(FRONTENDS)}, got {cfg.frontend!r}")
    if cfg.backend not in BACKENDS:
        raise ValueError(f"config field tracking.backend must be one of {', '.join(BACKENDS)}, got {cfg.backend!r}")
    if cfg.frontend == "none" and cfg.backend == "none":
        raise ValueError("config fields tracking.frontend and tracking.backend are both 'none': nothing would track (Co-SLAM: frontend=none, backend=map; ours: frontend=icp)")
    for name in ("iters", "n_pixels", "pool_pixels", "edge_radius") + (("icp_stride", "icp_iters", "icp_min_matches") if cfg.frontend == "icp" else ()):
        if getattr(cfg, name) < 1:
            raise ValueError(f"config field tracking.{name} must be >= 1, got {getattr(cfg, name)}")
    if cfg.frontend == "icp":
        for name in ("icp_max_dist", "icp_huber", "icp_residual_std", "icp_max_correction"):  # icp_prior_*: 0 is the noise model's (odometry.prior_std)
            value = getattr(cfg, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"config field tracking.{name} must be a finite number > 0, got {value!r}")
        if cfg.icp_keyframes < 0:
            raise ValueError(f"config field tracking.icp_keyframes must be >= 0 (0: frame-to-frame only), got {cfg.icp_keyframes}")
        if cfg.icp_keyframes > 0:
            for name in ("icp_keyframe_refs", "icp_keyframe_iters"):
                if getattr(cfg, name) < 1:
                    raise ValueError(f"config field tracking.{name} must be >= 1 with tracking.icp_keyframes > 0, got {getattr(cfg, name)}")
            for name in ("icp_keyframe_min_overlap", "icp_keyframe_translation", "icp_keyframe_rotation_deg"):
                value = getattr(cfg, name)
                if not (math.isfinite(value) and value >= 0):
                    raise ValueError(f"config field tracking.{name} must be a finite number >= 0, got {value!r}")
        for name in ("icp_normal_radius", "icp_smooth"):
            if getattr(cfg, name) < (1 if name == "icp_normal_radius" else 0):
                raise ValueError(f"config field tracking.{name} must be >= {1 if name == 'icp_normal_radius' else 0}, got {getattr(cfg, name)}")
    if cfg.n_pixels > cfg.pool_pixels:
        raise ValueError(f"config field tracking.n_pixels ({cfg.n_pixels}) must be <= tracking.pool_pixels ({cfg.pool_pixels})")
    if cfg.optimizer not in ("adam", "gauss_newton"):
        raise ValueError(f"config field tracking.optimizer must be 'adam' or 'gauss_newton', got {cfg.optimizer!r}")
    for name in ("lr_rot", "lr_trans", "w_rgb", "w_depth", "w_sdf", "w_free", "edge_jump", "gn_damping", "gn_max_step", "gn_degenerate", "max_depth_residual", "max_sigma2"):
        value = getattr(cfg, name)
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"config field tracking.{name} must be a finite number >= 0, got {value!r}")
    if cfg.objective not in OBJECTIVES:
        raise ValueError(f"config field tracking.objective must be one of {', '.join(OBJECTIVES)}, got {cfg.objective!r}")
    if not (math.isfinite(cfg.huber) and cfg.huber > 0):
        raise ValueError(f"config field tracking.huber must be a finite number > 0, got {cfg.huber!r}")
    if cfg.motion_prior not in MOTION_PRIORS:
        raise ValueError(f"config field tracking.motion_prior must be one of {', '.join(MOTION_PRIORS)}, got {cfg.motion_prior!r}")
    border = max(int(math.ceil(max(cfg.border, 0) / camera_cfg.downsample)), cfg.edge_radius)
    camera = make_camera(camera_cfg)
    if camera.width <= 2 * border or camera.height <= 2 * border:
        raise ValueError(f"config field tracking.border ({cfg.border} px at full resolution) leaves no pixels of the {camera.width} x {camera.height} image")
    return border


@dataclass(frozen=True)
class Tracker:
    """Pure tracking functions of one configuration, camera and field (see ``make_tracker``)."""

    cfg: TrackingConfig
    field: Field  # the mapper's field (on the xla_autodiff encoding for Gauss-Newton)
    far: float  # sampling range (metres)
    n_cast: int  # rays cast per tracked frame: 5 pool_pixels
    pixels: Callable  # (key) -> (n_cast,) int32 stencil pixel indices, pool-major: [centres, +u, -u, +v, -v]
    frame_from: Callable  # (pixel_index (n_cast,), rgb (n_cast, 3), depth (n_cast,)) -> Frame of pool_pixels (depth 0: left out)
    track_fn: Callable  # (params, frame, init_pose, key, odometry=None) -> (pose, metrics)  [pure, not jitted]
    track: Callable  # the same, jitted
    odometry: Odometry | None = None  # frontend=icp: the depth odometry (its grid pixels are cast with each tracked frame)
    blank_frame: Callable | None = None  # () -> a Frame with no usable pixel (backend=none: the pool is not cast)

    @property
    def casts_pool(self) -> bool:
        """Whether a tracked frame casts the map tracker's pixel pool (backend=map)."""
        return self.cfg.backend == "map"


def gauss_newton_step(cfg: TrackingConfig, residual_fn, xi, *args):
    """One damped Gauss-Newton (Levenberg-Marquardt) step on ``residual_fn(xi, *args) -> (R,)`` at xi
    (6,), its Jacobian by 6 forward-mode derivatives; with ``gn_degenerate`` the directions the
    residuals barely constrain are left out (``well_constrained_solve``). -> (loss r.r at xi, the
    step (6,) clipped to ``gn_max_step``)."""
    r, jvp = jax.linearize(lambda x: residual_fn(x, *args), xi)
    jac = jax.vmap(jvp, out_axes=1)(jnp.eye(6, dtype=xi.dtype))  # (R, 6)
    hess = jac.T @ jac
    grad = jac.T @ r
    if cfg.gn_degenerate > 0:
        delta = -well_constrained_solve(hess, grad, cfg.gn_damping, cfg.gn_degenerate)
    else:
        damped = hess + cfg.gn_damping * jnp.diag(jnp.diag(hess)) + 1e-12 * jnp.eye(6)
        delta = -jnp.linalg.solve(damped, grad)
    longest = jnp.maximum(jnp.linalg.norm(delta[:3]), jnp.linalg.norm(delta[3:]))
    return r @ r, delta * jnp.minimum(1.0, cfg.gn_max_step / jnp.maximum(longest, 1e-12))


def usable_pixels(cfg: TrackingConfig, field: Field, params, depth, dirs_cam, prior_pose, depth_at_prior) -> jax.Array:
    """The frame's pixels the tracker uses: a valid depth, and with ``max_depth_residual`` a rendered
    depth at the prior pose (``depth_at_prior() -> (P,)``, called only then) within it (the map does
    not explain new or unmapped space), and with ``max_sigma2`` a measured surface point whose map
    sigma^2 is at most it (paper section 3.2: the map has learnt it). depth: (P,), dirs_cam: (P, 3),
    prior_pose: (4, 4). -> (P,) bool."""
    usable = losses.valid_depth(depth)
    if cfg.max_depth_residual > 0:
        usable = usable & (jnp.abs(depth_at_prior() - depth) <= cfg.max_depth_residual)
    if cfg.max_sigma2 > 0:
        surface = prior_pose[:3, :3] @ (dirs_cam * depth[:, None]).T + prior_pose[:3, 3:4]  # (3, P)
        usable = usable & (field.uncertainty_batch(params, surface.T) <= cfg.max_sigma2)
    return usable


def make_tracker(cfg: TrackingConfig, camera_cfg: CameraConfig, field: Field, far: float, noise=None) -> Tracker:
    """Build the tracker of ``cfg`` for frames of ``camera_cfg`` on the mapper's ``field`` (far: metres);
    noise: the run's ``NoiseConfig``, which the odometry's motion prior follows (``odometry.prior_std``)."""
    border = check_tracking(cfg, camera_cfg)
    camera = make_camera(camera_cfg)
    if cfg.optimizer == "gauss_newton":  # its Jacobian is forward-mode, which no custom VJP has
        field = dataclasses.replace(field, hash_spec=dataclasses.replace(field.hash_spec, backend="xla_autodiff"))
    far = float(far)
    pool = cfg.pool_pixels
    width, height = camera.width, camera.height

    def pixels(key) -> jax.Array:
        k_u, k_v = jax.random.split(key)
        u = jax.random.randint(k_u, (pool,), border, width - border, jnp.int32)
        v = jax.random.randint(k_v, (pool,), border, height - border, jnp.int32)
        r = cfg.edge_radius
        return jnp.concatenate([(v + dv * r) * width + (u + du * r) for du, dv in STENCIL])

    def frame_from(pixel_index, rgb, depth) -> Frame:
        depth = jnp.asarray(depth, jnp.float32).reshape(len(STENCIL), pool)
        centre = depth[0]
        ok = jnp.all(jnp.isfinite(depth) & (depth > 0), axis=0) & jnp.all(jnp.abs(depth[1:] - centre[None]) <= cfg.edge_jump, axis=0)
        return Frame(
            c2w=jnp.eye(4, dtype=jnp.float32),
            pixel_index=jnp.asarray(pixel_index, jnp.int32)[:pool],
            rgb=jnp.asarray(rgb, jnp.float32)[:pool],
            depth=jnp.where(ok, centre, 0.0),
        )

    def blank_frame() -> Frame:
        """The frame of a tracker that renders nothing (backend=none): no usable pixel, so no cast."""
        return frame_from(jnp.zeros((len(STENCIL) * pool,), jnp.int32), jnp.zeros((len(STENCIL) * pool, 3), jnp.float32), jnp.zeros((len(STENCIL) * pool,), jnp.float32))

    render_at, loss_fn, residual_fn = pose_objectives(cfg, field, far)
    odometry = make_odometry(cfg, camera, noise) if cfg.frontend == "icp" else None

    def track_fn(params, frame: Frame, init_pose, key, odometry_input=None):
        """odometry_input (frontend=icp): (grid depth (h, w) of this frame, OdometryReference of the
        previous one); the ICP pose from ``init_pose`` is where the map iterations (backend=map) start."""
        params = jax.lax.stop_gradient(params)
        init_pose = jnp.asarray(init_pose, jnp.float32)
        odo_metrics = {}
        if odometry is not None:
            if odometry_input is None:
                raise ValueError("track: tracking.frontend='icp' needs odometry_input=(grid depth, OdometryReference)")
            init_pose, odo_metrics = odometry.track(init_pose, *odometry_input)
        uv = jnp.stack([frame.pixel_index % width, frame.pixel_index // width], axis=-1).astype(jnp.float32)
        dirs_all = geometry.pixel_directions(uv, camera.intrinsics)  # (pool, 3)
        at_prior = lambda: render_at(init_pose, params, jax.random.fold_in(key, 1 << 20), dirs_all, frame.rgb, frame.depth).depth
        usable = usable_pixels(cfg, field, params, frame.depth, dirs_all, init_pose, at_prior)
        depth_all = jnp.where(usable, frame.depth, 0.0)
        n_usable = jnp.sum(usable)
        p = jnp.where(n_usable > 0, usable / jnp.maximum(n_usable, 1), 1.0 / pool)
        pivot = None
        if cfg.pivot:  # the centroid of the usable pixels' points at the prior pose
            cam_points = dirs_all * frame.depth[:, None]
            centroid = jnp.sum(jnp.where(usable[:, None], cam_points, 0.0), axis=0) / jnp.maximum(n_usable, 1)
            pivot = init_pose[:3, :3] @ centroid + init_pose[:3, 3]
        xi, best_xi, best_loss, first_loss = refine_pose(cfg, loss_fn, residual_fn, key, (params, init_pose, pivot, dirs_all, frame.rgb, depth_all), p)
        chosen = best_xi if cfg.keep_best else xi
        tracked = n_usable >= cfg.min_pixels
        if cfg.backend == "none":  # the front end's pose alone
            best_loss, tracked = jnp.float32(0.0), jnp.bool_(False)
        pose = jnp.where(tracked, orthonormal(geometry.tangent_update(init_pose, chosen, pivot)), init_pose)
        metrics = {"loss_init": first_loss, "loss": best_loss, "usable": n_usable.astype(jnp.float32) / pool, "tracked": tracked}
        if odometry is not None:
            metrics["tracked"] = tracked | odo_metrics["odometry_ok"]
            metrics.update(odo_metrics)
        return pose, metrics

    return Tracker(
        cfg=cfg, field=field, far=far, n_cast=len(STENCIL) * pool, pixels=pixels, frame_from=frame_from, track_fn=track_fn, track=jax.jit(track_fn), odometry=odometry,
        blank_frame=blank_frame,
    )


def pose_objectives(cfg: TrackingConfig, field: Field, far: float):
    """The pose objective of ``cfg.objective`` on ``field``. -> (render_at (pose (4, 4), params, key,
    dirs_cam (N, 3), rgb (N, 3), depth (N,)) -> rendered rays; loss_fn; residual_fn), the last two
    (xi (6,), params, key, init_pose (4, 4), pivot (3,) or None, dirs_cam (N, 3), rgb (N, 3), depth (N,))
    -> loss () / residuals (R,)."""

    def render_at(pose, params, key, dirs_cam, rgb, depth):
        origins, directions = geometry.rays_to_world(pose, dirs_cam)
        return render_rays(field, params, key, RayBatch(origins, directions, rgb, depth), far, geometry_in_sigma2=False)

    def render_loss_fn(xi, params, key, init_pose, pivot, dirs_cam, rgb, depth):
        rendered = render_at(geometry.tangent_update(init_pose, xi, pivot), params, key, dirs_cam, rgb, depth)
        return tracking_loss(cfg, field.cfg.truncation, rendered, rgb, depth)

    def render_residual_fn(xi, params, key, init_pose, pivot, dirs_cam, rgb, depth):
        rendered = render_at(geometry.tangent_update(init_pose, xi, pivot), params, key, dirs_cam, rgb, depth)
        return tracking_residuals(cfg, field.cfg.truncation, rendered, rgb, depth)

    def surface_residual_fn(xi, params, key, init_pose, pivot, dirs_cam, rgb, depth):
        del key, rgb
        pose = geometry.tangent_update(init_pose, xi, pivot)
        return surface_residuals(field, params, pose, dirs_cam * depth[:, None], losses.valid_depth(depth), cfg.huber)

    def surface_loss_fn(*args):
        r = surface_residual_fn(*args)
        return r @ r

    if cfg.objective == "surface":
        return render_at, surface_loss_fn, surface_residual_fn
    return render_at, render_loss_fn, render_residual_fn


def refine_pose(cfg: TrackingConfig, loss_fn, residual_fn, key, inputs, p) -> tuple:
    """The map tracker's iterations (``cfg.iters`` with backend=map, else none) on the pose update xi
    from 0: Adam on ``loss_fn`` or Gauss-Newton on ``residual_fn`` (``pose_objectives``), each
    iteration on ``n_pixels`` of the pool drawn with probabilities p (P,) (all P with the surface
    objective); a non-finite iteration is skipped. inputs: (params, init_pose (4, 4), pivot (3,) or
    None, dirs_cam (P, 3), rgb (P, 3), depth (P,) with 0 where unusable). -> (last xi (6,), lowest-loss
    xi (6,), its loss (), the first iteration's loss ())."""
    params, init_pose, pivot, dirs_all, rgb_all, depth_all = inputs
    pool, n = dirs_all.shape[0], cfg.n_pixels
    rot_tx, trans_tx = optax.adam(cfg.lr_rot), optax.adam(cfg.lr_trans)
    value_and_grad = jax.value_and_grad(loss_fn)
    every_pixel = n == pool or cfg.objective == "surface"  # surface: one SDF query a pixel, so all pool pixels every iteration

    def body(i, carry):
        xi, rot_opt, trans_opt, best_xi, best_loss, first_loss = carry
        k_sel, k_render = jax.random.split(jax.random.fold_in(key, i))
        idx = jnp.arange(pool) if every_pixel else jax.random.choice(k_sel, pool, (n,), replace=False, p=p)
        args = (params, k_render, init_pose, pivot, dirs_all[idx], rgb_all[idx], depth_all[idx])
        if cfg.optimizer == "gauss_newton":
            loss, step = gauss_newton_step(cfg, residual_fn, xi, *args)
            finite = jnp.isfinite(loss) & jnp.all(jnp.isfinite(step))
            new_xi, new_rot, new_trans = xi + jnp.where(finite, step, 0.0), rot_opt, trans_opt
        else:
            loss, grad = value_and_grad(xi, *args)
            finite = jnp.isfinite(loss) & jnp.all(jnp.isfinite(grad))
            grad = jnp.where(finite, grad, 0.0)
            up_rot, new_rot = rot_tx.update(grad[:3], rot_opt)
            up_trans, new_trans = trans_tx.update(grad[3:], trans_opt)
            new_xi = jnp.concatenate([xi[:3] + up_rot, xi[3:] + up_trans])
        better = finite & (loss < best_loss)
        best_xi = jnp.where(better, xi, best_xi)
        best_loss = jnp.where(better, loss, best_loss)
        first_loss = jnp.where(i == 0, loss, first_loss)
        keep = lambda new, old: jax.tree_util.tree_map(lambda a, b: jnp.where(finite, a, b), new, old)
        return keep(new_xi, xi), keep(new_rot, rot_opt), keep(new_trans, trans_opt), best_xi, best_loss, first_loss

    zero = jnp.zeros((6,), jnp.float32)
    carry = (zero, rot_tx.init(zero[:3]), trans_tx.init(zero[3:]), zero, jnp.float32(jnp.inf), jnp.float32(jnp.nan))
    xi, _, _, best_xi, best_loss, first_loss = jax.lax.fori_loop(0, cfg.iters if cfg.backend == "map" else 0, body, carry)
    return xi, best_xi, best_loss, first_loss


def tracking_loss(cfg: TrackingConfig, truncation, rendered, rgb, depth) -> jax.Array:
    """Co-SLAM's tracking loss of a ray batch whose rays all count where depth is valid (the others: 0).

    rendered: ``render.Rendered`` of N rays, rgb: (N, 3), depth: (N,) (0: left out) -> ()."""
    valid = losses.valid_depth(depth)
    n_valid = jnp.maximum(jnp.sum(valid), 1)
    rgb_term = jnp.sum(jnp.where(valid[:, None], (rendered.rgb - rgb) ** 2, 0.0)) / (3 * n_valid)
    depth_term = losses.depth_loss(rendered.depth, depth)
    sdf_term, free_term = losses.sdf_losses(rendered.z, rendered.sdf, depth, truncation)
    return cfg.w_rgb * rgb_term + cfg.w_depth * depth_term + cfg.w_sdf * sdf_term + cfg.w_free * free_term


def tracking_residuals(cfg: TrackingConfig, truncation, rendered, rgb, depth) -> jax.Array:
    """The residuals whose sum of squares is ``tracking_loss`` (each scaled by the square root of its
    term's weight; the Gauss-Newton tracker's). -> (N (3 + 1 + 2 M),)."""
    valid = losses.valid_depth(depth)
    n_valid = jnp.maximum(jnp.sum(valid), 1).astype(jnp.float32)
    safe = jnp.where(valid, depth, 0.0)
    rgb_res = jnp.where(valid[:, None], rendered.rgb - rgb, 0.0) * jnp.sqrt(cfg.w_rgb / (3 * n_valid))
    depth_res = jnp.where(valid, rendered.depth - safe, 0.0) * jnp.sqrt(cfg.w_depth / n_valid)
    front, band, d, free_balance, band_balance = losses.sdf_masks(rendered.z, depth, truncation)
    n_all = rendered.z.size
    free_res = jnp.where(front, rendered.sdf - 1.0, 0.0) * jnp.sqrt(cfg.w_free * free_balance / n_all)
    band_res = jnp.where(band, rendered.z + rendered.sdf * truncation - d, 0.0) * jnp.sqrt(cfg.w_sdf * band_balance / n_all)
    return jnp.concatenate([rgb_res.reshape(-1), depth_res, band_res.reshape(-1), free_res.reshape(-1)])


def well_constrained_solve(hess, grad, damping: float, degenerate: float) -> jax.Array:
    """The damped Gauss-Newton solution of hess x = grad restricted to the well-constrained directions
    (Zhang, Kaess and Singh 2016, "On degeneracy of optimization-based state estimation problems").

    The normal matrix is first scaled to unit diagonal (D hess D, D = diag(hess)^-1/2: radians and
    metres, and a near and a far view, become comparable); in its eigenbasis, directions whose
    eigenvalue is below ``degenerate`` times the largest get no step (a view of one wall fixes neither
    the slide along it nor the turn about its normal, and there the step would follow the map's
    errors), the others the Levenberg-Marquardt step g_i / (lambda_i (1 + damping)).
    hess: (6, 6), grad: (6,) -> (6,)."""
    diag = jnp.diag(hess)
    scale = jax.lax.rsqrt(jnp.maximum(diag, 1e-6 * jnp.max(diag) + 1e-30))  # an unconstrained column stays near 0
    lam, vec = jnp.linalg.eigh(hess * scale[:, None] * scale[None, :])
    keep = lam > degenerate * lam[-1]
    g = vec.T @ (grad * scale)
    return scale * (vec @ jnp.where(keep, g / jnp.maximum(lam * (1.0 + damping), 1e-30), 0.0))


def surface_residuals(field: Field, params, pose, cam_points, valid, huber: float) -> jax.Array:
    """Point-to-SDF residuals (the ``surface`` objective; as Bylow et al.'s SDF tracking): each measured
    point, placed in the world by ``pose``, should lie on the map's zero level set.

    pose: (4, 4) camera-to-world, cam_points: (N, 3) camera-frame points (pixel direction times depth),
    valid: (N,) bool -> (N,) residuals: the SDF at the point in metres, scaled by the square root of its
    Huber weight (1 within ``huber`` metres, huber / |r| beyond; held fixed in the derivative, as in
    iteratively reweighted least squares) and by 1 / sqrt(number valid), 0 where not valid; their sum
    of squares is the objective."""
    world = cam_points @ pose[:3, :3].T + pose[:3, 3][None, :]
    sdf = field.sdf_and_color_batch(params, world)[0] * field.cfg.truncation
    magnitude = jax.lax.stop_gradient(jnp.abs(sdf))
    weight = jnp.sqrt(jnp.where(magnitude <= huber, 1.0, huber / jnp.maximum(magnitude, 1e-12)))
    n_valid = jnp.maximum(jnp.sum(valid), 1).astype(jnp.float32)
    return jnp.where(valid, sdf * weight, 0.0) / jnp.sqrt(n_valid)


orthonormal = geometry.orthonormal_pose  # the name tracking callers use


def motion_prior(kind: str, estimate, previous, commanded_from, commanded_to) -> jax.Array:
    """The initial pose of the next frame's tracking (4, 4).

    estimate: (4, 4) the latest estimate (tracked, or the prior when untracked), previous: (4, 4) the
    estimate one frame before; commanded_from / commanded_to: (4, 4) the commanded poses of the move.
    command: estimate inv(commanded_from) commanded_to (the commanded relative move, odometry);
    velocity: (estimate inv(previous)) estimate (Co-SLAM's constant velocity); previous: estimate."""
    if kind == "command":
        return estimate @ geometry.pose_inverse(commanded_from) @ commanded_to
    if kind == "velocity":
        return (estimate @ geometry.pose_inverse(previous)) @ estimate
    if kind == "previous":
        return estimate
    raise ValueError(f"config field tracking.motion_prior must be one of {', '.join(MOTION_PRIORS)}, got {kind!r}")
