"""The mapper: state, keyframes and the jitted map update (paper sections 3.1-3.2, 3.4; SPEC section 4).

Optimisers (optax), one per parameter group:
- hash grid: Adam lr ``lr``, betas (beta1, beta2), eps ``eps`` (1e-15);
- decoders: AdamW lr ``lr``, same betas, eps ``decoder_eps``, decoupled weight decay
  ``decoder_weight_decay`` (Co-SLAM uses torch Adam's L2 weight decay 1e-6; at this size the two
  are indistinguishable);
- uncertainty: Adam lr ``uncertainty_lr`` (grid) or ``uncertainty_net_lr`` (net), NO weight decay,
  stepped every ``uncertainty_every`` iterations on the mean of the accumulated gradients
  (``optax.MultiSteps``). A voxel that never received gradient has zero Adam moments and so
  never moves from its initial value (exactly).

One iteration: draw a ray batch (active or random, ``sampling``), render it, sum the losses
(``losses``), take one gradient of everything, step the optimisers.

An iteration whose loss or gradient is not finite is skipped (parameters and optimiser states
unchanged) and reported in ``metrics["finite"]``; so is a frame with non-finite values.
``check_finite`` raises on the host.

Bundle adjustment (``bundle_adjust``, Co-SLAM's global BA; off by default): an update also optimises a
tangent-space correction xi = (omega, v) (``geometry.tangent_update``) of every stored keyframe's
pose but the first and of the current frame's, with Adam (``ba_lr_rot`` / ``ba_lr_trans``); the rays
of each batch are cast from the corrected poses, so the gradient reaches them. The corrections start
at 0 in each update and are folded into the keyframe poses at its end; ``update``'s metrics then carry
the refined current pose (``frame_c2w``). When the current frame is also the latest keyframe (the
same pose), the two share one correction.

Traced settings: ``iterate`` and ``update`` take optional ``knobs``, {field: () float32} of the
mapping fields in ``config.TRACED_FIELDS`` (loss weights, learning rates, epsilons, weight decay,
sharpness, truncation, the smoothness lattice's spacing and margin). Given, those values enter the
compiled update as data, so one compilation serves every value; None: the config's values, baked in
as constants.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from narutojax import geometry
from narutojax.config import CameraConfig, MappingConfig, with_traced
from narutojax.mapping import keyframes, losses, sampling
from narutojax.mapping.field import Field, FieldParams, make_field
from narutojax.mapping.frame import CameraModel, Frame, keyframe_pixel_count, make_camera
from narutojax.mapping.keyframes import KeyframeDB
from narutojax.mapping.render import render_rays

METRIC_KEYS = ("loss", "rgb", "depth", "sdf", "free", "smooth", "uncertainty", "sigma2_hat")


@struct.dataclass
class MapperState:
    """Everything the map update changes."""

    params: FieldParams  # field parameters
    grid_opt: Any  # Adam state of the hash table
    decoder_opt: Any  # AdamW state of the decoders
    uncertainty_opt: Any  # MultiSteps(Adam) state of the uncertainty grid / net
    keyframes: KeyframeDB  # keyframe ray database
    iteration: jax.Array  # () int32 mapping iterations done


@dataclass(frozen=True)
class Mapper:
    """Pure mapper functions for one configuration, camera and bound (see ``make_mapper``)."""

    cfg: MappingConfig
    camera_cfg: CameraConfig
    camera: CameraModel
    field: Field
    bound: tuple  # ((xmin, xmax), (ymin, ymax), (zmin, zmax))
    capacity: int  # keyframe slots
    n_pixels: int  # P: pixels stored per keyframe (and expected per Frame)
    grid_tx: Any  # optax transformation of the hash table
    decoder_tx: Any  # optax transformation of the decoders
    uncertainty_tx: Any  # optax transformation of the uncertainty
    init: Callable  # (key) -> MapperState
    add_keyframe: Callable  # (state, frame) -> state  [jitted]
    iterate: Callable  # (state, key, frame, knobs=None, ba=None) -> (state, metrics[, ba]) one iteration  [pure, not jitted]
    update: Callable  # (state, key, frame, n_iters, knobs=None) -> (state, metrics)  [jitted, n_iters and knobs traced]

    def first_frame(self, state: MapperState, key, frame: Frame, knobs=None):
        """Add the first frame as keyframe and run ``first_frame_iters`` iterations.

        knobs: None or {field: () float32} of the traced mapping fields (see the module doc). -> (state, metrics).
        """
        state = self.add_keyframe(state, frame)
        return self.update(state, key, frame, self.cfg.first_frame_iters, knobs)


def _finite_tree(tree) -> jax.Array:
    leaves = [jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(tree) if jnp.issubdtype(x.dtype, jnp.inexact)]
    return jnp.all(jnp.stack(leaves)) if leaves else jnp.ones((), bool)


def frame_finite(frame: Frame) -> jax.Array:
    """() bool: pose, colour and depth of a frame are all finite."""
    return jnp.all(jnp.isfinite(frame.c2w)) & jnp.all(jnp.isfinite(frame.rgb)) & jnp.all(jnp.isfinite(frame.depth))


def optimisers(cfg: MappingConfig, uses_grid: bool) -> tuple[Any, Any, Any]:
    """The three optax transformations of ``cfg`` (its numbers may be tracers): hash table Adam,
    decoder AdamW and the uncertainty's MultiSteps(Adam) (``uncertainty_lr`` for the grid,
    ``uncertainty_net_lr`` for the net). -> (grid_tx, decoder_tx, uncertainty_tx)."""
    grid_tx = optax.adam(cfg.lr, b1=cfg.beta1, b2=cfg.beta2, eps=cfg.eps)
    decoder_tx = optax.adamw(cfg.lr, b1=cfg.beta1, b2=cfg.beta2, eps=cfg.decoder_eps, weight_decay=cfg.decoder_weight_decay)
    unc_lr = cfg.uncertainty_lr if uses_grid else cfg.uncertainty_net_lr
    uncertainty_tx = optax.MultiSteps(optax.adam(unc_lr, b1=cfg.beta1, b2=cfg.beta2, eps=cfg.uncertainty_eps), every_k_schedule=cfg.uncertainty_every)
    return grid_tx, decoder_tx, uncertainty_tx


def map_loss(params: FieldParams, key, rays, lattice, cfg: MappingConfig, field, far: float):
    """The mapping objective of one batch of rays (paper Eq. 8 and Co-SLAM's terms, smoothness on
    ``lattice``). -> (total (), terms {name: ()} with "sigma2_hat", the mean rendered sigma^2 of the
    rays with a valid depth)."""
    rendered = render_rays(field, params, key, rays, far, geometry_in_sigma2=cfg.kendall_geometry)
    terms = losses.mapping_losses(cfg, rendered, rays)
    terms["smooth"] = losses.smoothness_loss(field.hash_spec, params.table, lattice)
    total = losses.total_loss(cfg, terms)
    valid = losses.valid_depth(rays.depth)
    terms["sigma2_hat"] = jnp.sum(jnp.where(valid, rendered.sigma2, 0.0)) / jnp.maximum(jnp.sum(valid), 1)
    return total, terms


def ray_batch(key, cfg: MappingConfig, field, params: FieldParams, db: KeyframeDB, frame: Frame):
    """One iteration's rays from the keyframes and the current frame: the most uncertain of a pool
    (``active_rays``, paper section 3.2) or uniform (``sampling``)."""
    if cfg.active_rays:
        return sampling.active_batch(key, cfg, db, frame, functools.partial(field.uncertainty_batch, params))
    return sampling.random_batch(key, cfg, db, frame)


def corrected_poses(db: KeyframeDB, frame: Frame, xi, capacity: int):
    """The database and frame with poses moved by xi (K + 1, 6), K = ``capacity``: rows 0..K-1 the
    keyframes (row 0, the first keyframe, never moves), row K the current frame, shared with the
    latest keyframe when that is the same pose. -> (db, frame)."""
    last = jnp.maximum(db.count - 1, 0)
    same = jnp.all(db.poses[last] == frame.c2w)  # the current frame is the latest keyframe
    frame_xi = jnp.where(same & (last == 0), 0.0, xi[capacity])  # ... and that is the first: fixed
    rows = jnp.where(((jnp.arange(capacity) == last) & same)[:, None], frame_xi[None], xi[:capacity])
    rows = rows.at[0].set(0.0)
    poses = jax.vmap(geometry.tangent_update)(db.poses, rows)
    return db.replace(poses=poses), frame.replace(c2w=geometry.tangent_update(frame.c2w, frame_xi))


def optimiser_step(state: MapperState, grads: FieldParams, grid_tx, decoder_tx, uncertainty_tx) -> MapperState:
    """One step of the three optimisers (grid table, decoders, uncertainty grid) on ``grads``. -> the stepped state."""
    params = state.params
    g_up, grid_opt = grid_tx.update(grads.table, state.grid_opt, params.table)
    d_up, decoder_opt = decoder_tx.update(grads.decoders, state.decoder_opt, params.decoders)
    u_up, unc_opt = uncertainty_tx.update(grads.uncertainty, state.uncertainty_opt, params.uncertainty)
    new_params = FieldParams(
        table=optax.apply_updates(params.table, g_up),
        decoders=optax.apply_updates(params.decoders, d_up),
        uncertainty=optax.apply_updates(params.uncertainty, u_up),
    )
    return state.replace(params=new_params, grid_opt=grid_opt, decoder_opt=decoder_opt, uncertainty_opt=unc_opt, iteration=state.iteration + 1)


def _map_iteration(iterate, key, frame: Frame, knobs, i, carry):
    """One iteration inside ``update``'s loop: carry (state, metrics, all finite)."""
    state, _, all_finite = carry
    state, metrics = iterate(state, jax.random.fold_in(key, i), frame, knobs)
    return state, {k: metrics[k] for k in METRIC_KEYS}, all_finite & metrics["finite"]


def _ba_iteration(iterate, key, frame: Frame, knobs, i, carry):
    """One bundle-adjusting iteration inside ``update``'s loop: carry (state, metrics, all finite, ba)."""
    state, _, all_finite, ba = carry
    state, metrics, ba = iterate(state, jax.random.fold_in(key, i), frame, knobs, ba)
    return state, {k: metrics[k] for k in METRIC_KEYS}, all_finite & metrics["finite"], ba


def update_metrics(state: MapperState, frame: Frame, last: dict, all_finite) -> dict:
    """A map update's metrics: the last iteration's terms (and ``frame_c2w`` after bundle adjustment),
    "finite" (every iteration and the frame's inputs), the keyframe count and overflow, the iteration."""
    inputs_ok = frame_finite(frame)
    return {
        **last,
        "finite": all_finite & inputs_ok,
        "inputs_finite": inputs_ok,
        "n_keyframes": state.keyframes.count,
        "keyframe_overflow": state.keyframes.overflow,
        "iteration": state.iteration,
    }


def make_mapper(mapping_cfg: MappingConfig, camera_cfg: CameraConfig, bound, capacity: int | None = None) -> Mapper:
    """Build the mapper.

    bound: [[xmin,xmax],[ymin,ymax],[zmin,zmax]] (the mapping bound); capacity: keyframe slots
    (None: ``mapping_cfg.keyframe_capacity``, which must then be > 0).
    """
    cfg = mapping_cfg
    if capacity is None:
        capacity = cfg.keyframe_capacity
    if capacity is None or capacity < 1:
        raise ValueError(f"make_mapper: keyframe capacity must be >= 1 (pass capacity or set MappingConfig.keyframe_capacity), got {capacity}")
    field = make_field(cfg, bound)
    bound = tuple(tuple(float(v) for v in row) for row in np.asarray(bound, np.float64))
    camera = make_camera(camera_cfg)
    n_pixels = keyframe_pixel_count(cfg, camera)
    far = float(camera_cfg.far)

    grid_tx, decoder_tx, uncertainty_tx = optimisers(cfg, field.uses_grid)  # the config's values (init; optimiser states do not depend on them)

    def configured(knobs):
        """The config, field and optimisers an iteration uses: ``cfg``'s, or with ``knobs``' values."""
        if knobs is None:
            return cfg, field, (grid_tx, decoder_tx, uncertainty_tx)
        c = with_traced(cfg, knobs)
        return c, dataclasses.replace(field, cfg=c), optimisers(c, field.uses_grid)

    def init(key) -> MapperState:
        params = field.init(key)
        return MapperState(
            params=params,
            grid_opt=grid_tx.init(params.table),
            decoder_opt=decoder_tx.init(params.decoders),
            uncertainty_opt=uncertainty_tx.init(params.uncertainty),
            keyframes=keyframes.init_keyframes(capacity, n_pixels, camera),
            iteration=jnp.zeros((), jnp.int32),
        )

    def add_keyframe(state: MapperState, frame: Frame) -> MapperState:
        return state.replace(keyframes=keyframes.add(state.keyframes, frame))

    loss_fn = functools.partial(map_loss, far=far)
    batch = ray_batch

    rot_tx, trans_tx = optax.adam(cfg.ba_lr_rot), optax.adam(cfg.ba_lr_trans)

    corrected = functools.partial(corrected_poses, capacity=capacity)

    def ba_loss_fn(params, xi, k_batch, k_render, db, frame, lattice, cfg, field):
        db, frame = corrected(db, frame, xi)
        rays = batch(k_batch, cfg, field, jax.lax.stop_gradient(params), db, frame)
        return loss_fn(params, k_render, rays, lattice, cfg, field)

    def iterate(state: MapperState, key, frame: Frame, knobs=None, ba=None):
        """One iteration; ba: None, or (xi (K + 1, 6), rotation Adam state, translation Adam state) of
        bundle adjustment, then returned stepped as a third output."""
        cfg, field, (grid_tx, decoder_tx, uncertainty_tx) = configured(knobs)
        k_batch, k_render, k_smooth = jax.random.split(key, 3)
        params = state.params
        db = state.keyframes
        lattice = losses.smoothness_lattice(k_smooth, bound, cfg.smooth_lattice, cfg.smooth_spacing, cfg.smooth_margin)
        if ba is None:
            rays = batch(k_batch, cfg, field, params, db, frame)
            (total, terms), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, k_render, rays, lattice, cfg, field)
            finite = jnp.isfinite(total) & _finite_tree(grads)
        else:
            xi, rot_opt, trans_opt = ba
            (total, terms), (grads, g_xi) = jax.value_and_grad(ba_loss_fn, argnums=(0, 1), has_aux=True)(params, xi, k_batch, k_render, db, frame, lattice, cfg, field)
            finite = jnp.isfinite(total) & _finite_tree(grads) & jnp.all(jnp.isfinite(g_xi))
            r_up, new_rot = rot_tx.update(g_xi[:, :3], rot_opt)
            t_up, new_trans = trans_tx.update(g_xi[:, 3:], trans_opt)
            stepped_ba = (xi + jnp.concatenate([r_up, t_up], axis=1), new_rot, new_trans)
            ba = jax.tree_util.tree_map(lambda new, old: jnp.where(finite, new, old), stepped_ba, ba)

        stepped = optimiser_step(state, grads, grid_tx, decoder_tx, uncertainty_tx)
        kept = jax.tree_util.tree_map(lambda new, old: jnp.where(finite, new, old), stepped, state)
        metrics = {"loss": total, **terms, "finite": finite}
        return (kept, metrics) if ba is None else (kept, metrics, ba)

    def update(state: MapperState, key, frame: Frame, n_iters, knobs=None):
        zero = {k: jnp.zeros((), jnp.float32) for k in METRIC_KEYS}
        refined = {}
        if not cfg.bundle_adjust:

            body = lambda i, carry: _map_iteration(iterate, key, frame, knobs, i, carry)
            state, last, all_finite = jax.lax.fori_loop(0, n_iters, body, (state, zero, jnp.ones((), bool)))
        else:  # bundle adjustment: the keyframe and frame poses (xi) stepped with the map
            xi0 = jnp.zeros((capacity + 1, 6), jnp.float32)
            body = lambda i, carry: _ba_iteration(iterate, key, frame, knobs, i, carry)
            init = (state, zero, jnp.ones((), bool), (xi0, rot_tx.init(xi0[:, :3]), trans_tx.init(xi0[:, 3:])))
            state, last, all_finite, (xi, _, _) = jax.lax.fori_loop(0, n_iters, body, init)
            db, moved = corrected(state.keyframes, frame, xi)
            state = state.replace(keyframes=db)
            refined = {"frame_c2w": moved.c2w}
        return state, update_metrics(state, frame, {**refined, **last}, all_finite)

    return Mapper(
        cfg=cfg, camera_cfg=camera_cfg, camera=camera, field=field, bound=bound, capacity=int(capacity), n_pixels=n_pixels,
        grid_tx=grid_tx, decoder_tx=decoder_tx, uncertainty_tx=uncertainty_tx, init=init, add_keyframe=jax.jit(add_keyframe),
        iterate=iterate, update=jax.jit(update),
    )


def check_finite(metrics: dict, step: int) -> None:
    """Host-side: raise FloatingPointError naming the step if an update reported non-finite values."""
    finite = bool(np.asarray(metrics["finite"]))
    if finite:
        return
    inputs = bool(np.asarray(metrics.get("inputs_finite", True)))
    where = "the frame (pose, colour or depth) holds NaN/inf" if not inputs else "a loss or gradient became NaN/inf (iteration skipped)"
    loss = float(np.asarray(metrics.get("loss", np.nan)))
    raise FloatingPointError(f"mapping update at step {step} is not finite: {where}; last loss {loss}")
