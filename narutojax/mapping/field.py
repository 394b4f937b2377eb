"""The neural field: hash grid + OneBlob -> geometry MLP (SDF, features) -> colour MLP, and the
uncertainty representation (paper sections 3.1-3.2, SPEC section 4).

- Geometry MLP (L F + 3 bins) -> geo_hidden -> 1 + geo_feat_dim, ReLU, no bias. Its first output
  is the SDF in truncation units (s = 1 means ``truncation`` metres), the rest the features h.
- Colour MLP (3 bins + geo_feat_dim) -> color_hidden -> 3, ReLU, no bias, sigmoid.
- Uncertainty "grid" (the paper's): raw values u on the vertices of a lattice of
  ``uncertainty_voxel`` spacing over the bound, initialised to ``uncertainty_init``;
  sigma^2(x) = softplus(trilinear(u, x)) + uncertainty_min.
- Uncertainty "net" (the paper's ablation): sigma^2 = softplus(MLP(OneBlob(x), h)) + min, with the
  geometry features h passed through ``stop_gradient`` (uncertainty never trains the geometry).
  The MLP is (3 bins + geo_feat_dim) -> color_hidden -> 1 with an output bias initialised to
  ``uncertainty_init`` so that it starts as high as the grid does.

All functions are pure over ``FieldParams``; point kernels take one world point x: (3,) and are
vmapped; ``query_batch`` is the fast batched path used by the mapper.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from narutojax.config import MappingConfig
from narutojax.mapping import encoding


@struct.dataclass
class FieldParams:
    """Trainable parameters, grouped by optimiser."""

    table: jax.Array  # (L, T, F) hash table
    decoders: dict  # {"geo": [(80, 32), (32, 16)], "color": [(63, 32), (32, 3)]} weight matrices
    uncertainty: Any  # grid: (nx, ny, nz) raw u; net: {"w1": (63, H), "w2": (H, 1), "b2": (1,)}


@dataclass(frozen=True)
class UncertaintyGridSpec:
    """Vertex lattice of the uncertainty grid: vertex (i, j, k) sits at origin + (i, j, k) * voxel."""

    origin: tuple  # (3,) world position of vertex (0, 0, 0) (the bound's minimum corner)
    voxel: float  # vertex spacing in metres
    shape: tuple  # (nx, ny, nz) vertices per axis, covering the bound


def make_uncertainty_grid_spec(bound, voxel: float) -> UncertaintyGridSpec:
    """Lattice of ``voxel`` spacing whose vertices cover ``bound`` (3, 2)."""
    bound = encoding.check_bound(bound)
    if not voxel > 0:
        raise ValueError(f"MappingConfig.uncertainty_voxel must be > 0, got {voxel}")
    shape = tuple(int(math.ceil(float(e) / voxel - 1e-6)) + 1 for e in bound[:, 1] - bound[:, 0])
    return UncertaintyGridSpec(origin=tuple(float(v) for v in bound[:, 0]), voxel=float(voxel), shape=shape)


def grid_corners(spec: UncertaintyGridSpec, x) -> tuple[jax.Array, jax.Array]:
    """Trilinear corners of one world point on the grid (clamped to the lattice).

    x: (3,) -> flat vertex indices (8,) int32 (C order, CORNER_OFFSETS order), weights (8,) float32.
    """
    shape = jnp.asarray(spec.shape, jnp.float32)
    g = (x - jnp.asarray(spec.origin, jnp.float32)) / spec.voxel
    g = jnp.clip(g, 0.0, shape - 1.0)
    cell = jnp.minimum(jnp.floor(g), shape - 2.0)
    frac = g - cell
    i, j, k = (cell[a].astype(jnp.int32) for a in range(3))
    _, ny, nz = spec.shape
    base = (i * ny + j) * nz + k
    steps = np.array([((c & 1) * ny + ((c >> 1) & 1)) * nz + ((c >> 2) & 1) for c in range(8)], np.int32)
    return base + jnp.asarray(steps), encoding.corner_weights(frac)


def grid_lookup(spec: UncertaintyGridSpec, grid, x) -> jax.Array:
    """Trilinear value of a (nx, ny, nz) grid at one world point x: (3,) -> ()."""
    flat, weights = grid_corners(spec, x)
    return jnp.sum(grid.reshape(-1)[flat] * weights)


def _mlp(weights: list, x, bias=None):
    """ReLU MLP without biases (optional output bias). weights: [(I, H), ..., (H, O)], x: (I,) -> (O,)."""
    for w in weights[:-1]:
        x = jax.nn.relu(x @ w)
    out = x @ weights[-1]
    return out if bias is None else out + bias


def _torch_linear_init(key, fan_in: int, fan_out: int) -> jax.Array:
    """PyTorch nn.Linear default init: U(-1/sqrt(fan_in), 1/sqrt(fan_in)). -> (fan_in, fan_out)."""
    bound = 1.0 / math.sqrt(fan_in)
    return jax.random.uniform(key, (fan_in, fan_out), jnp.float32, -bound, bound)


@dataclass(frozen=True)
class Field:
    """Pure functions of ``FieldParams`` for one configuration and bound (hashable, static)."""

    cfg: MappingConfig
    hash_spec: encoding.HashGridSpec
    grid_spec: UncertaintyGridSpec

    @property
    def blob_dim(self) -> int:
        """OneBlob width: 3 * bins."""
        return 3 * self.cfg.oneblob_bins

    @property
    def uses_grid(self) -> bool:
        """True for the uncertainty grid, False for the Uncertainty Net ablation."""
        return self.cfg.uncertainty == "grid"

    def init(self, key) -> FieldParams:
        """Fresh parameters (hash uniform +- hash_init_scale, torch-default MLPs, high uncertainty)."""
        cfg = self.cfg
        k_table, k_g1, k_g2, k_c1, k_c2, k_u1, k_u2 = jax.random.split(key, 7)
        geo_in = self.hash_spec.out_dim + self.blob_dim
        color_in = self.blob_dim + cfg.geo_feat_dim
        decoders = {
            "geo": [_torch_linear_init(k_g1, geo_in, cfg.geo_hidden), _torch_linear_init(k_g2, cfg.geo_hidden, 1 + cfg.geo_feat_dim)],
            "color": [_torch_linear_init(k_c1, color_in, cfg.color_hidden), _torch_linear_init(k_c2, cfg.color_hidden, 3)],
        }
        if self.uses_grid:
            unc = jnp.full(self.grid_spec.shape, cfg.uncertainty_init, jnp.float32)
        else:
            unc = {
                "w1": _torch_linear_init(k_u1, color_in, cfg.color_hidden),
                "w2": _torch_linear_init(k_u2, cfg.color_hidden, 1),
                "b2": jnp.full((1,), cfg.uncertainty_init, jnp.float32),
            }
        return FieldParams(table=encoding.init_table(k_table, self.hash_spec, cfg.hash_init_scale), decoders=decoders, uncertainty=unc)

    # ------------------------------------------------------------------ point kernels (x: (3,))

    def blob(self, x) -> jax.Array:
        """OneBlob of world point(s). x: (..., 3) -> (..., 3 * bins)."""
        return encoding.oneblob(encoding.normalise(self.hash_spec, x), self.cfg.oneblob_bins)

    def decode(self, params: FieldParams, feats, blob) -> tuple[jax.Array, jax.Array, jax.Array]:
        """Decoders on one point's encodings. feats: (L F,), blob: (3 bins,) -> sdf (), h (geo_feat,), rgb (3,)."""
        # First layers as split products (feats W[:n] + blob W[n:]): no concatenated input is built.
        geo1, geo2 = params.decoders["geo"]
        n_feat = feats.shape[0]
        out = jax.nn.relu(feats @ geo1[:n_feat] + blob @ geo1[n_feat:]) @ geo2
        sdf, h = out[0], out[1:]
        col1, col2 = params.decoders["color"]
        n_blob = blob.shape[0]
        rgb = jax.nn.sigmoid(jax.nn.relu(blob @ col1[:n_blob] + h @ col1[n_blob:]) @ col2)
        return sdf, h, rgb

    def sdf(self, params: FieldParams, x) -> jax.Array:
        """SDF in truncation units at one world point. x: (3,) -> ()."""
        return self.sdf_and_color(params, x)[0]

    def sdf_and_color(self, params: FieldParams, x) -> tuple[jax.Array, jax.Array]:
        """SDF (truncation units) and colour in [0, 1] at one world point. x: (3,) -> ((), (3,))."""
        sdf, _, rgb = self.decode(params, encoding.hash_encode(self.hash_spec, params.table, x), self.blob(x))
        return sdf, rgb

    def sigma2_from(self, params: FieldParams, x, blob, h) -> jax.Array:
        """sigma^2 at one point given its OneBlob and geometry features (h unused by the grid). -> ()."""
        cfg = self.cfg
        if self.uses_grid:
            raw = grid_lookup(self.grid_spec, params.uncertainty, x)
        else:
            net = params.uncertainty
            raw = _mlp([net["w1"], net["w2"]], jnp.concatenate([blob, jax.lax.stop_gradient(h)]), net["b2"])[0]
        return jax.nn.softplus(raw) + cfg.uncertainty_min

    def uncertainty(self, params: FieldParams, x) -> jax.Array:
        """sigma^2 (m^2) at one world point. x: (3,) -> ()."""
        if self.uses_grid:
            return self.sigma2_from(params, x, None, None)
        blob = self.blob(x)
        _, h, _ = self.decode(params, encoding.hash_encode(self.hash_spec, params.table, x), blob)
        return self.sigma2_from(params, x, blob, h)

    def query(self, params: FieldParams, x) -> tuple[jax.Array, jax.Array, jax.Array]:
        """SDF, colour and sigma^2 at one world point. x: (3,) -> ((), (3,), ())."""
        blob = self.blob(x)
        sdf, h, rgb = self.decode(params, encoding.hash_encode(self.hash_spec, params.table, x), blob)
        return sdf, rgb, self.sigma2_from(params, x, blob, h)

    # ------------------------------------------------------------------ batched fast path

    def query_batch(self, params: FieldParams, points) -> tuple[jax.Array, jax.Array, jax.Array]:
        """``query`` over many points with the batched hash encoding. points: (N, 3) -> (N,), (N, 3), (N,)."""
        points = encoding.materialise(points)  # computed once, not once per corner / bin (see materialise)
        feats = encoding.hash_encode_batch(self.hash_spec, params.table, points)
        blobs = self.blob(points)
        sdf, h, rgb = jax.vmap(self.decode, in_axes=(None, 0, 0))(params, feats, blobs)
        sigma2 = jax.vmap(self.sigma2_from, in_axes=(None, 0, 0, 0))(params, points, blobs, h)
        return sdf, rgb, sigma2

    def sdf_and_color_batch(self, params: FieldParams, points) -> tuple[jax.Array, jax.Array]:
        """SDF and colour over many points (mesh extraction). points: (N, 3) -> (N,), (N, 3)."""
        feats = encoding.hash_encode_batch(self.hash_spec, params.table, points)
        blobs = self.blob(points)
        sdf, _, rgb = jax.vmap(self.decode, in_axes=(None, 0, 0))(params, feats, blobs)
        return sdf, rgb

    def uncertainty_batch(self, params: FieldParams, points) -> jax.Array:
        """sigma^2 over many points. points: (N, 3) -> (N,)."""
        if self.uses_grid:
            return jax.vmap(self.uncertainty, in_axes=(None, 0))(params, points)
        return self.query_batch(params, points)[2]


def make_field(cfg: MappingConfig, bound) -> Field:
    """The field for ``cfg`` over ``bound`` [[xmin,xmax],[ymin,ymax],[zmin,zmax]]."""
    if cfg.uncertainty not in ("grid", "net"):
        raise ValueError(f"MappingConfig.uncertainty must be 'grid' or 'net', got {cfg.uncertainty!r}")
    bound = np.asarray(encoding.check_bound(bound))
    return Field(cfg=cfg, hash_spec=encoding.make_hash_spec(cfg, bound), grid_spec=make_uncertainty_grid_spec(bound, cfg.uncertainty_voxel))
