"""Multi-resolution hash encoding (tiny-cuda-nn rule) and OneBlob encoding (SPEC section 4).

Inputs are world points; both encodings first normalise them to [0, 1]^3 by the bound (per axis,
as Co-SLAM does). The hash grid follows tiny-cuda-nn exactly:

- per-level scale b = (finest / base)^(1 / (L - 1)), finest = int(max_extent / finest_voxel);
- level l: scale_l = base * b^l - 1, res_l = ceil(scale_l) + 1, grid position x * scale_l + 0.5;
- a level with res_l^3 <= T is dense: index x + y res + z res^2, modulo the level size
  (res_l^3 rounded up to a multiple of 8, as tiny-cuda-nn sizes it); otherwise hashed:
  (x * 1) ^ (y * 2654435761) ^ (z * 805459861) in uint32, modulo T (a power of two);
- trilinear interpolation of the 8 corners, features of all levels concatenated level-major.

The table is one (L, T, F) float32 array; level l uses rows [0, size_l). Kernels are written for
one point (``hash_corners``, ``hash_encode``) and vmapped. ``hash_encode_batch`` is the fast path
of a batch of points: the gathered rows and the table gradient are ONE gather of F-float rows and
ONE segment-sum over a flat (L T, F) view (``interpolate_rows``, custom VJP), laid out level-major so
consecutive scatter targets stay inside one level's 512 KB slice (measured 1.6x faster scatter on
the CPU than point-major order).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from narutojax import bounds, platform
from narutojax.config import MappingConfig
from narutojax.mapping import native_encoding

HASH_PRIMES = (1, 2654435761, 805459861)
BACKENDS = ("auto", "native", "xla")
# Corner c = 0..7 has offsets (c & 1, (c >> 1) & 1, (c >> 2) & 1) along (x, y, z).
CORNER_OFFSETS = np.array([[c & 1, (c >> 1) & 1, (c >> 2) & 1] for c in range(8)], np.uint32)


@dataclass(frozen=True)
class HashGridSpec:
    """Static description of a hash grid (hashable: usable as a jit static argument)."""

    bound_min: tuple  # (3,) world minimum corner of the bound
    bound_extent: tuple  # (3,) world extent of the bound per axis
    n_levels: int  # L
    features: int  # F per level
    table_size: int  # T rows per level (power of two)
    scales: tuple  # (L,) scale_l = base b^l - 1
    resolutions: tuple  # (L,) res_l = ceil(scale_l) + 1
    level_sizes: tuple  # (L,) rows used by level l (dense: res^3 rounded up to 8; hashed: T)
    dense: tuple  # (L,) True where the level indexes directly
    backend: str = "xla"  # hash_encode_batch's kernel: "auto", "native" or "xla" (MappingConfig.encoding_backend); "xla_autodiff": the XLA path without its custom VJP, so forward-mode derivatives work (the Gauss-Newton tracker)

    @property
    def out_dim(self) -> int:
        """Encoding width L * F."""
        return self.n_levels * self.features


def check_bound(bound) -> np.ndarray:
    """Validate a mapping bound (``narutojax.bounds.check_bound``) -> float64 (3, 2)."""
    return bounds.check_bound(bound, "mapping bound")


def make_hash_spec(cfg: MappingConfig, bound) -> HashGridSpec:
    """The tiny-cuda-nn level layout for ``cfg`` over ``bound`` (3, 2)."""
    bound = check_bound(bound)
    if cfg.n_levels < 2:
        raise ValueError(f"MappingConfig.n_levels must be >= 2, got {cfg.n_levels}")
    if cfg.encoding_backend not in BACKENDS:
        raise ValueError(f"MappingConfig.encoding_backend must be one of {', '.join(BACKENDS)}, got {cfg.encoding_backend!r}")
    if cfg.encoding_backend == "native":
        native_encoding.require()
    if not 1 <= cfg.log2_table_size <= 24:
        raise ValueError(f"MappingConfig.log2_table_size must be in [1, 24], got {cfg.log2_table_size}")
    extent = bound[:, 1] - bound[:, 0]
    finest = int(float(extent.max()) / cfg.finest_voxel)
    if finest < cfg.base_resolution:
        raise ValueError(
            f"MappingConfig.finest_voxel={cfg.finest_voxel} gives finest resolution {finest} below base_resolution={cfg.base_resolution}"
        )
    per_level = (finest / cfg.base_resolution) ** (1.0 / (cfg.n_levels - 1))
    table = 2**cfg.log2_table_size
    scales, resolutions, sizes, dense = [], [], [], []
    for level in range(cfg.n_levels):
        scale = cfg.base_resolution * per_level**level - 1.0
        res = int(math.ceil(scale)) + 1
        is_dense = res**3 <= table
        scales.append(float(scale))
        resolutions.append(res)
        dense.append(bool(is_dense))
        sizes.append(int((res**3 + 7) // 8 * 8) if is_dense else table)
    return HashGridSpec(
        bound_min=tuple(float(v) for v in bound[:, 0]),
        bound_extent=tuple(float(v) for v in extent),
        n_levels=cfg.n_levels,
        features=cfg.features_per_level,
        table_size=table,
        scales=tuple(scales),
        resolutions=tuple(resolutions),
        level_sizes=tuple(min(s, table) for s in sizes),
        dense=tuple(dense),
        backend=cfg.encoding_backend,
    )


def per_level_scale(spec: HashGridSpec) -> float:
    """The growth factor b between consecutive levels' (scale + 1)."""
    return ((spec.scales[-1] + 1.0) / (spec.scales[0] + 1.0)) ** (1.0 / (spec.n_levels - 1))


def init_table(key, spec: HashGridSpec, init_scale: float) -> jax.Array:
    """Hash table parameters, uniform in +- init_scale. -> (L, T, F) float32."""
    return jax.random.uniform(key, (spec.n_levels, spec.table_size, spec.features), jnp.float32, -init_scale, init_scale)


def normalise(spec: HashGridSpec, x) -> jax.Array:
    """World point(s) (..., 3) -> [0, 1]^3 coordinates by the bound (not clipped).

    (x - lo) times the float32 reciprocal of the extent: what XLA makes of a division by a constant
    under jit, written out so that eager, jitted and native (``native_encoding``) values agree bit for bit.
    """
    x = jnp.asarray(x)
    shape = (1,) * (x.ndim - 1) + (3,)
    lo = jnp.asarray(spec.bound_min, jnp.float32).reshape(shape)
    inv_ext = jnp.asarray(inverse_extent(spec)).reshape(shape)
    return (x - lo) * inv_ext


def inverse_extent(spec: HashGridSpec) -> np.ndarray:
    """float32 1 / extent per axis, (3,): the normalisation's scale."""
    return np.float32(1.0) / np.asarray(spec.bound_extent, np.float32)


def corner_weights(frac) -> jax.Array:
    """Trilinear weights of the 8 corners (CORNER_OFFSETS order) from in-cell positions. frac: (..., 3) -> (..., 8)."""
    fx, fy, fz = frac[..., 0], frac[..., 1], frac[..., 2]
    gx, gy, gz = 1.0 - fx, 1.0 - fy, 1.0 - fz
    return jnp.stack([gx * gy * gz, fx * gy * gz, gx * fy * gz, fx * fy * gz, gx * gy * fz, fx * gy * fz, gx * fy * fz, fx * fy * fz], axis=-1)


def hash_cells(spec: HashGridSpec, x01) -> tuple[jax.Array, jax.Array]:
    """Corner rows and in-cell positions of one normalised point.

    x01: (3,) in [0, 1]^3 -> rows (L, 8) int32 into the flat (L * T, F) table view (level l's
    rows start at l * T), frac (L, 3) float32 position inside the level's cell.

    Levels are unrolled so that each dense level's modulo is by a constant (a multiply-shift
    after compilation, not an integer division per corner: 2x faster on the CPU).
    """
    offsets = jnp.asarray(CORNER_OFFSETS)  # (8, 3) uint32
    rows, fracs = [], []
    for level in range(spec.n_levels):
        pos = x01 * np.float32(spec.scales[level]) + np.float32(0.5)  # (3,)
        cell = jnp.floor(pos)
        corner = cell.astype(jnp.int32).astype(jnp.uint32)[None, :] + offsets  # (8, 3)
        cx, cy, cz = corner[:, 0], corner[:, 1], corner[:, 2]
        if spec.dense[level]:
            res = np.uint32(spec.resolutions[level])
            index = (cx + cy * res + cz * np.uint32(res * res)) % np.uint32(spec.level_sizes[level])
        else:
            index = (cx * np.uint32(HASH_PRIMES[0])) ^ (cy * np.uint32(HASH_PRIMES[1])) ^ (cz * np.uint32(HASH_PRIMES[2]))
            index = index & np.uint32(spec.table_size - 1)
        rows.append(index.astype(jnp.int32) + np.int32(level * spec.table_size))
        fracs.append(pos - cell)
    return jnp.stack(rows), jnp.stack(fracs)


def hash_corners(spec: HashGridSpec, x01) -> tuple[jax.Array, jax.Array]:
    """Corner rows and trilinear weights of one normalised point. x01: (3,) -> rows (L, 8) int32, weights (L, 8)."""
    rows, frac = hash_cells(spec, x01)
    return rows, corner_weights(frac)


def hash_encode(spec: HashGridSpec, table, x) -> jax.Array:
    """Hash features of one world point (plain autodiff; vmappable). table: (L, T, F), x: (3,) -> (L * F,)."""
    rows, weights = hash_corners(spec, normalise(spec, x))
    flat = table.reshape(spec.n_levels * spec.table_size, spec.features)
    feats = jnp.sum(flat[rows] * weights[..., None], axis=1)  # (L, F)
    return feats.reshape(spec.out_dim)


def materialise(x):
    """x, computed into its own buffer before its consumers run (value unchanged).

    Left fusible, XLA fuses cheap-looking producers into every consumer element: the ray points
    o + z d were recomputed for each of 16 x 8 hash corners and 48 OneBlob bins, and the
    smoothness cotangent once per corner inside the scatter operand (each 2-6x slower). XLA's CPU
    pipeline drops optimisation barriers, but a conditional's operand is always a real buffer.
    """
    leaf = jax.tree_util.tree_leaves(x)[0]
    first = leaf.reshape(-1)[0].astype(jnp.float32)
    # Distinct branches (a NaN-only multiply by one): identical ones are simplified away.
    scaled = lambda v: jax.tree_util.tree_map(lambda a: a * jnp.ones((), a.dtype), v)
    return jax.lax.cond(jnp.isnan(first), scaled, lambda v: v, x)


@jax.custom_vjp
def materialised(x):
    """Identity whose value and cotangent are both materialised (see ``materialise``)."""
    return materialise(x)


def _materialised_fwd(x):
    return materialise(x), None


def _materialised_bwd(_, cotangent):
    return (materialise(cotangent),)


materialised.defvjp(_materialised_fwd, _materialised_bwd)


@jax.custom_vjp
def interpolate_rows(flat, rows, frac):
    """Trilinear sum of gathered table rows: out[..., f] = sum_c w_c(frac) flat[rows[..., c], f].

    flat: (M, F), rows: (..., 8) int32, frac: (..., 3) -> (..., F). One gather; the table
    gradient is one segment-sum over ``flat`` (custom VJP). The weights are recomputed from
    ``frac`` where needed instead of being stored (the CPU is memory-bound here). The gradient
    of ``frac`` re-gathers (dead code, removed by XLA, when nothing needs it).
    """
    weights = corner_weights(frac)
    corner_values = flat[rows]  # (..., 8, F)
    return sum(corner_values[..., c, :] * weights[..., c, None] for c in range(rows.shape[-1]))


def _interpolate_plain(flat, rows, frac):
    """``interpolate_rows`` with JAX's own derivatives (forward and reverse mode; slower backward)."""
    weights = corner_weights(frac)
    corner_values = flat[rows]
    return sum(corner_values[..., c, :] * weights[..., c, None] for c in range(rows.shape[-1]))


def _interpolate_fwd(flat, rows, frac):
    return interpolate_rows(flat, rows, frac), (flat, rows, frac)


def _interpolate_bwd(saved, cotangent):
    flat, rows, frac = saved
    width = flat.shape[-1]
    weights, weights_vjp = jax.vjp(corner_weights, frac)
    per_corner = weights[..., None] * cotangent[..., None, :]  # (..., 8, F)
    grad_flat = jax.ops.segment_sum(per_corner.reshape(-1, width), rows.reshape(-1), num_segments=flat.shape[0])
    (grad_frac,) = weights_vjp(jnp.sum(flat[rows] * cotangent[..., None, :], axis=-1))
    return grad_flat, None, grad_frac


interpolate_rows.defvjp(_interpolate_fwd, _interpolate_bwd)


def uses_native(spec: HashGridSpec) -> bool:
    """Whether ``hash_encode_batch`` runs the native kernel for ``spec.backend`` (decided at trace time).

    "auto": native when the extension is built and JAX's default backend is the CPU (GPU/TPU keep
    XLA); "native": always (a clear error when unbuilt or off the CPU); "xla": never.
    """
    return encoding_kernel(spec.backend) == "native"


def encoding_kernel(backend: str) -> str:
    """The kernel an ``encoding_backend`` ("auto", "native", "xla", "xla_autodiff") runs on this
    machine: "native" or "xla" (``uses_native``'s rule). Runs record it in metrics.json: the two agree
    up to float rounding, and over a run that is enough to change the trajectory. -> str."""
    if backend in ("xla", "xla_autodiff"):
        return "xla"
    on_cpu = platform.native_ok()
    if backend == "native":
        native_encoding.require()
        if not on_cpu:
            raise RuntimeError(f"MappingConfig.encoding_backend='native' runs on the CPU only, the programs compile for {platform.compile_platform()!r}; use 'auto' or 'xla'")
        return "native"
    return "native" if on_cpu and native_encoding.available() else "xla"


def hash_encode_batch(spec: HashGridSpec, table, points) -> jax.Array:
    """Hash features of many world points (fast path, same values as vmapped ``hash_encode``).

    table: (L, T, F), points: (N, 3) -> (N, L * F). The native CPU kernel where ``uses_native(spec)``
    (differentiable in the table only), else ``hash_encode_batch_xla``.
    """
    if uses_native(spec):
        return native_encoding.encode(spec, table, points)
    return hash_encode_batch_xla(spec, table, points)


def hash_encode_batch_xla(spec: HashGridSpec, table, points) -> jax.Array:
    """``hash_encode_batch`` in pure JAX (the reference). table: (L, T, F), points: (N, 3) -> (N, L * F).

    Corners are laid out level-major (L, N, 8).
    """
    x01 = materialise(normalise(spec, points))
    rows, frac = jax.vmap(hash_cells, in_axes=(None, 0), out_axes=1)(spec, x01)  # (L, N, 8), (L, N, 3)
    flat = table.reshape(spec.n_levels * spec.table_size, spec.features)
    interpolate = _interpolate_plain if spec.backend == "xla_autodiff" else interpolate_rows
    # materialised before the transpose: fused into it, the gathers run 4x slower (strided writes)
    feats = materialise(interpolate(flat, rows, frac))  # (L, N, F)
    return jnp.transpose(feats, (1, 0, 2)).reshape(points.shape[0], spec.out_dim)


# ----------------------------------------------------------------------------- OneBlob


def _quartic_cdf(x, inv_radius):
    """CDF of the quartic kernel 15/16 (1 - u^2)^2 of radius 1 / inv_radius (tiny-cuda-nn)."""
    u = x * inv_radius
    u2 = u * u
    return jnp.clip((15.0 / 16.0) * u * (1.0 - u2 * (2.0 / 3.0) + u2 * u2 * (1.0 / 5.0)) + 0.5, 0.0, 1.0)


def oneblob(x01, n_bins: int) -> jax.Array:
    """OneBlob encoding (Mueller et al. 2019, tiny-cuda-nn's periodic quartic kernel) of one point.

    Each coordinate's bins k = 0..n_bins-1 hold the mass of a quartic kernel of radius 1 / n_bins
    centred on the coordinate, wrapped with period 1, over [k / n_bins, (k + 1) / n_bins]. The
    kernel is one bin wide, so only the two bin edges around the coordinate have a CDF strictly
    between 0 and 1: bins j - 1, j, j + 1 (mod n_bins) get c_lo, c_hi - c_lo, 1 - c_hi. Equal to
    tiny-cuda-nn's sum over all edges and three periods for coordinates in (-1, 2) (up to float
    rounding); outside it this stays periodic where tiny-cuda-nn decays to zeros.
    x01: (..., 3) -> (..., 3 * n_bins), coordinate-major. Batched (N, 3) it is one fused pass,
    about 2.5x faster on the CPU than vmapping the single-point form (same bits).
    """
    t = x01 - jnp.floor(x01)  # (..., 3) in [0, 1)
    j = jnp.minimum(jnp.floor(t * n_bins), n_bins - 1).astype(jnp.int32)
    c_lo = _quartic_cdf(j.astype(jnp.float32) / n_bins - t, float(n_bins))
    c_hi = _quartic_cdf((j + 1).astype(jnp.float32) / n_bins - t, float(n_bins))
    if x01.ndim == 1:
        j, c_lo, c_hi = materialise((j, c_lo, c_hi))  # per coordinate, not once per bin (see materialise)
    k = jnp.arange(n_bins, dtype=jnp.int32).reshape((1,) * j.ndim + (n_bins,))  # (1, ..., n_bins)
    jj = j[..., None]
    out = jnp.where(k == (jj - 1) % n_bins, c_lo[..., None], 0.0)
    out = out + jnp.where(k == jj, (c_hi - c_lo)[..., None], 0.0)
    out = out + jnp.where(k == (jj + 1) % n_bins, (1.0 - c_hi)[..., None], 0.0)
    return out.reshape(*x01.shape[:-1], 3 * n_bins)


def oneblob_reference(x01, n_bins: int) -> jax.Array:
    """tiny-cuda-nn's OneBlob formula (CDF at all edges, three periods). x01: (3,) -> (3 * n_bins,)."""
    edges = jnp.arange(n_bins + 1, dtype=jnp.float32) / n_bins
    delta = edges[None, :] - x01[:, None]  # (3, n_bins + 1)
    r = float(n_bins)
    cdf = _quartic_cdf(delta, r) + _quartic_cdf(delta - 1.0, r) + _quartic_cdf(delta + 1.0, r)
    return (cdf[:, 1:] - cdf[:, :-1]).reshape(3 * n_bins)
