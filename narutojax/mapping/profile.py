"""Where one mapping iteration's time goes (``narutojax bench --only map``: the ``map_part_*_ms`` rows).

The iteration (``Mapper.iterate``, as ``bench.bench_map_iter`` times it) is cut into parts, each
jitted and timed alone on the iteration's own inputs (the same rays, sample points and encodings):

- ``ray_sampling``: the batch of rays (active sampling: sigma^2 of a candidate pool, top-k, gather);
- ``encoding``: the hash encoding forward and its table gradient, on the batch's sample points;
- ``mlp``: OneBlob, the geometry and colour decoders and the sigma^2 lookup, forward and backward
  (the gradient to the decoders, to the uncertainty grid or net and to the encodings);
- ``render_losses``: the samples' depths and points, compositing (weights, colour, depth,
  sigma_hat^2) and the losses, forward and backward (to the field's values at the samples);
- ``smoothness``: the smoothness lattice's loss and table gradient;
- ``optimiser``: the three optimiser steps.

``other_ms`` is the iteration less the parts' sum: what the parts share (the sample points are
computed once in the iteration, XLA fuses across the parts' borders) or add (each part's dispatch),
positive or negative. Parts are XLA unless the config picks the native encoding.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from narutojax.timing import median_ms

PARTS = ("ray_sampling", "encoding", "mlp", "render_losses", "smoothness", "optimiser")


def _probe(key, like):
    """A fixed random cotangent shaped like ``like`` (a sum against it stands for the downstream loss)."""
    return jax.random.normal(key, like.shape, jnp.float32)


def decode_features(field, params, feats, points):
    """What the field makes of the hash encodings ``feats`` (N, L F) of ``points`` (N, 3): OneBlob, the
    decoders, sigma^2 (``Field.query_batch`` after its encoding). -> sdf (N,), rgb (N, 3), sigma2 (N,)."""
    blobs = field.blob(points)
    sdf, h, rgb = jax.vmap(field.decode, in_axes=(None, 0, 0))(params, feats, blobs)
    sigma2 = jax.vmap(field.sigma2_from, in_axes=(None, 0, 0, 0))(params, points, blobs, h)
    return sdf, rgb, sigma2


def profile_map_iter(mapper, state, key, frame, repeats: int = 5) -> dict:
    """Median ms of each part of one iteration of ``mapper`` on ``state`` and ``frame`` (as
    ``bench.bench_map_iter`` builds them). -> {"map_part_<part>_ms": ms for each of ``PARTS``}."""
    from narutojax.mapping import encoding, losses
    from narutojax.mapping.mapper import optimiser_step, optimisers, ray_batch
    from narutojax.mapping.render import composite_rays, sample_points

    cfg, field, far = mapper.cfg, mapper.field, mapper.camera_cfg.far
    params, db = state.params, state.keyframes
    k_batch, k_render, k_smooth = jax.random.split(key, 3)
    sample_rays = jax.jit(lambda p, d, f: ray_batch(k_batch, cfg, field, p, d, f))
    rays = sample_rays(params, db, frame)
    z, points = jax.jit(lambda r: sample_points(field, k_render, r, far))(rays)
    n, m = z.shape
    flat = encoding.materialise(points.reshape(n * m, 3))
    spec = field.hash_spec
    feats = jax.jit(lambda t, x: encoding.hash_encode_batch(spec, t, x))(params.table, flat)
    probes = jax.random.split(jax.random.fold_in(key, 7), 4)

    feat_probe = _probe(probes[0], feats)
    encode = jax.jit(jax.value_and_grad(lambda t, x: jnp.sum(encoding.hash_encode_batch(spec, t, x) * feat_probe)))

    decoded = lambda d, u, f, x: decode_features(field, params.replace(decoders=d, uncertainty=u), f, x)

    sdf, rgb, sigma2 = jax.jit(decoded)(params.decoders, params.uncertainty, feats, flat)
    out_probes = (_probe(probes[1], sdf), _probe(probes[2], rgb), _probe(probes[3], sigma2))
    mlp = jax.jit(jax.value_and_grad(lambda d, u, f, x: sum(jnp.sum(o * q) for o, q in zip(decoded(d, u, f, x), out_probes)), argnums=(0, 1, 2)))

    def render_loss(s, c, u):
        zz, pts = sample_points(field, k_render, rays, far)  # the samples' depths are part of rendering
        rendered = composite_rays(field, rays, zz, pts, s.reshape(n, m), c.reshape(n, m, 3), u.reshape(n, m), far, cfg.kendall_geometry)
        terms = losses.mapping_losses(cfg, rendered, rays)
        terms["smooth"] = jnp.zeros((), jnp.float32)
        return losses.total_loss(cfg, terms)

    render = jax.jit(jax.value_and_grad(render_loss, argnums=(0, 1, 2)))
    lattice = losses.smoothness_lattice(k_smooth, mapper.bound, cfg.smooth_lattice, cfg.smooth_spacing, cfg.smooth_margin)
    smooth = jax.jit(jax.value_and_grad(lambda t: losses.smoothness_loss(spec, t, lattice)))
    grid_tx, decoder_tx, uncertainty_tx = optimisers(cfg, field.uses_grid)
    grads = jax.tree.map(jnp.ones_like, params)
    step = jax.jit(lambda s, g: optimiser_step(s, g, grid_tx, decoder_tx, uncertainty_tx))

    calls = {
        "ray_sampling": lambda: sample_rays(params, db, frame),
        "encoding": lambda: encode(params.table, flat),
        "mlp": lambda: mlp(params.decoders, params.uncertainty, feats, flat),
        "render_losses": lambda: render(sdf, rgb, sigma2),
        "smoothness": lambda: smooth(params.table),
        "optimiser": lambda: step(state, grads),
    }
    return {f"map_part_{name}_ms": round(median_ms(lambda c=call: jax.block_until_ready(c()), repeats=repeats), 1) for name, call in calls.items()}


def with_other(figures: dict) -> dict:
    """``other_ms`` (the iteration less the parts' sum) and ``map_parts_share`` (the sum's share
    of ``map_iter_ms``) added to ``figures`` (bench_map_iter's and ``profile_map_iter``'s). -> figures."""
    total = sum(figures[f"map_part_{name}_ms"] for name in PARTS)
    figures["other_ms"] = round(figures["map_iter_ms"] - total, 1)
    figures["map_parts_share"] = round(total / figures["map_iter_ms"], 3)
    return figures


__all__ = ["PARTS", "decode_features", "profile_map_iter", "with_other"]
