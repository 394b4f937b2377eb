"""Hash grid and OneBlob encodings vs slow per-point Python references."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from narutojax.config import MappingConfig
from narutojax.mapping import encoding

# Tiny grid with both kinds of level: base 4 .. finest 20 over a 1 m cube, T = 2^10 (dense iff res <= 10).
TINY = MappingConfig(n_levels=5, log2_table_size=10, base_resolution=4, finest_voxel=0.05)
TINY_BOUND = [[-0.3, 0.7], [0.1, 1.1], [-1.0, 0.0]]
OFFICE0 = [[-2.2, 2.6], [-3.4, 2.1], [-1.4, 2.0]]


def reference_levels(cfg, bound):
    """(scale, res, dense, size) per level, straight from the tiny-cuda-nn rule."""
    extent = np.asarray(bound, float)[:, 1] - np.asarray(bound, float)[:, 0]
    finest = int(extent.max() / cfg.finest_voxel)
    b = (finest / cfg.base_resolution) ** (1.0 / (cfg.n_levels - 1))
    table = 2**cfg.log2_table_size
    out = []
    for level in range(cfg.n_levels):
        scale = cfg.base_resolution * b**level - 1.0
        res = math.ceil(scale) + 1
        dense = res**3 <= table
        size = min(((res**3 + 7) // 8) * 8, table) if dense else table
        out.append((scale, res, dense, size))
    return out


def reference_encode(cfg, bound, table, x):
    """Python-loop trilinear hash encoding of one world point. table: (L, T, F) numpy -> (L * F,)."""
    bound = np.asarray(bound, float)
    # float32 normalisation as the kernel does it (one ulp of x01 is scale ulps of the cell position)
    lo, ext = bound[:, 0].astype(np.float32), (bound[:, 1] - bound[:, 0]).astype(np.float32)
    x01 = (np.asarray(x, np.float32) - lo) / ext
    feats = []
    for level, (scale, res, dense, size) in enumerate(reference_levels(cfg, bound)):
        pos = [float(np.float32(np.float32(x01[a]) * np.float32(scale) + np.float32(0.5))) for a in range(3)]
        cell = [math.floor(p) for p in pos]
        frac = [p - c for p, c in zip(pos, cell)]
        acc = np.zeros(cfg.features_per_level)
        for dx in (0, 1):
            for dy in (0, 1):
                for dz in (0, 1):
                    c = [(cell[0] + dx) % 2**32, (cell[1] + dy) % 2**32, (cell[2] + dz) % 2**32]
                    if dense:
                        index = ((c[0] + c[1] * res + c[2] * res * res) % 2**32) % size
                    else:
                        h = (c[0] * 1) % 2**32 ^ (c[1] * 2654435761) % 2**32 ^ (c[2] * 805459861) % 2**32
                        index = h % table.shape[1]
                    w = (frac[0] if dx else 1 - frac[0]) * (frac[1] if dy else 1 - frac[1]) * (frac[2] if dz else 1 - frac[2])
                    acc += w * table[level, index]
        feats.append(acc)
    return np.concatenate(feats)


def test_tiny_config_has_dense_and_hashed_levels():
    spec = encoding.make_hash_spec(TINY, TINY_BOUND)
    ref = reference_levels(TINY, TINY_BOUND)
    assert spec.resolutions == tuple(r[1] for r in ref)
    assert spec.dense == tuple(r[2] for r in ref)
    assert any(spec.dense) and not all(spec.dense)


def test_office0_levels_follow_the_tcnn_rule():
    spec = encoding.make_hash_spec(MappingConfig(), OFFICE0)
    assert int(5.5 / 0.02) == 275
    b = encoding.per_level_scale(spec)
    assert abs(b - (275 / 16) ** (1 / 15)) < 1e-9
    assert round(b, 3) == 1.209
    ref = reference_levels(MappingConfig(), OFFICE0)
    assert spec.resolutions == tuple(r[1] for r in ref)
    assert spec.resolutions[0] == 16 and spec.resolutions[-1] == 275
    np.testing.assert_allclose(spec.scales, [r[0] for r in ref], rtol=1e-12)
    assert spec.dense == tuple(r[1] ** 3 <= 2**16 for r in ref)
    assert spec.level_sizes[0] == 16**3 and spec.level_sizes[-1] == 2**16


@pytest.mark.parametrize("batched", [False, True])
def test_hash_encoding_matches_python_reference(batched):
    spec = encoding.make_hash_spec(TINY, TINY_BOUND)
    key = jax.random.PRNGKey(3)
    # +-0.1: 1000x the init scale; float32 rounding of the cell position stays well below 1e-6
    table = jax.random.uniform(key, (spec.n_levels, spec.table_size, spec.features), jnp.float32, -0.1, 0.1)
    lo = np.asarray(TINY_BOUND)[:, 0]
    pts = lo + np.asarray(jax.random.uniform(jax.random.PRNGKey(4), (40, 3)), np.float32)
    pts = np.concatenate([pts, lo[None] + 0.0, lo[None] + 1.0]).astype(np.float32)  # both bound corners too
    if batched:
        got = np.asarray(jax.jit(lambda t, p: encoding.hash_encode_batch(spec, t, p))(table, jnp.asarray(pts)))
    else:
        got = np.asarray(jax.jit(jax.vmap(lambda p: encoding.hash_encode(spec, table, p)))(jnp.asarray(pts)))
    want = np.stack([reference_encode(TINY, TINY_BOUND, np.asarray(table, np.float64), p) for p in pts])
    np.testing.assert_allclose(got, want, atol=1e-6)


def test_hash_table_init_range():
    spec = encoding.make_hash_spec(TINY, TINY_BOUND)
    table = encoding.init_table(jax.random.PRNGKey(0), spec, 1e-4)
    assert table.shape == (5, 1024, 2)
    assert float(jnp.max(jnp.abs(table))) <= 1e-4 and float(jnp.std(table)) > 3e-5


def test_encoding_gradients_match_finite_differences():
    # the XLA path: the native kernel (tests/test_native_encoding.py) has no gradient w.r.t. the points
    spec = encoding.make_hash_spec(dataclasses.replace(TINY, encoding_backend="xla"), TINY_BOUND)
    table = jax.random.uniform(jax.random.PRNGKey(5), (spec.n_levels, spec.table_size, spec.features), jnp.float32, -1.0, 1.0)
    pts = jnp.asarray(np.asarray(TINY_BOUND)[:, 0] + np.array([[0.31, 0.52, 0.77], [0.63, 0.18, 0.45]]), jnp.float32)
    probe = jax.random.normal(jax.random.PRNGKey(6), (2, spec.out_dim))

    def loss_batch(t, p):
        return jnp.sum(jnp.sin(encoding.hash_encode_batch(spec, t, p)) * probe)

    def loss_point(t, p):
        return jnp.sum(jnp.sin(jax.vmap(lambda q: encoding.hash_encode(spec, t, q))(p)) * probe)

    for loss in (jax.jit(loss_batch), jax.jit(loss_point)):
        g_table, g_pts = jax.jit(jax.grad(loss, argnums=(0, 1)))(table, pts)
        # table: central differences on entries that a point uses (and one it does not)
        rows, _ = jax.jit(jax.vmap(encoding.hash_corners, in_axes=(None, 0)), static_argnums=0)(spec, encoding.normalise(spec, pts))
        flat_rows = np.unique(np.asarray(rows).reshape(-1))[:12].tolist() + [int(np.setdiff1d(np.arange(5 * 1024), np.asarray(rows))[0])]
        eps = 1e-2
        for r in flat_rows:
            level, row = divmod(r, spec.table_size)
            bump = jnp.zeros_like(table).at[level, row, 1].set(eps)
            fd = (loss(table + bump, pts) - loss(table - bump, pts)) / (2 * eps)
            assert abs(float(fd) - float(g_table[level, row, 1])) < 2e-3
        # points: central differences (trilinear is smooth inside a cell; eps keeps the cells)
        eps = 1e-4
        for i in range(2):
            for a in range(3):
                bump = jnp.zeros_like(pts).at[i, a].set(eps)
                fd = (loss(table, pts + bump) - loss(table, pts - bump)) / (2 * eps)
                assert abs(float(fd) - float(g_pts[i, a])) < 0.05 * max(1.0, abs(float(fd)))


def reference_oneblob(x, n_bins):
    """tiny-cuda-nn OneBlob: quartic CDF at every bin edge, summed over three periods (numpy, float64)."""

    def cdf(d):
        u = d * n_bins
        return float(np.clip(15 / 16 * u * (1 - u * u * 2 / 3 + u**4 / 5) + 0.5, 0, 1))

    out = []
    for coord in x:
        left = cdf(-coord) + cdf(-coord - 1) + cdf(-coord + 1)
        for k in range(n_bins):
            e = (k + 1) / n_bins
            right = cdf(e - coord) + cdf(e - coord - 1) + cdf(e - coord + 1)
            out.append(right - left)
            left = right
    return np.array(out)


def test_oneblob_matches_tcnn_formula():
    pts = np.concatenate([np.random.default_rng(0).uniform(-0.5, 1.5, (50, 3)), [[0.0, 0.5, 1.0], [1 / 16, 0.999, 0.03125]]]).astype(np.float32)
    got = np.asarray(jax.vmap(lambda p: encoding.oneblob(p, 16))(jnp.asarray(pts)))
    want = np.stack([reference_oneblob(p.astype(np.float64), 16) for p in pts])
    assert got.shape == (52, 48)
    np.testing.assert_allclose(got, want, atol=1e-6)
    np.testing.assert_allclose(got.reshape(-1, 3, 16).sum(-1), 1.0, atol=1e-6)
    np.testing.assert_allclose(np.asarray(jax.vmap(lambda p: encoding.oneblob_reference(p, 16))(jnp.asarray(pts))), want, atol=1e-6)
    batched = np.asarray(jax.jit(lambda p: encoding.oneblob(p, 16))(jnp.asarray(pts)))  # the mapper's batched form
    np.testing.assert_array_equal(batched, np.asarray(jax.jit(jax.vmap(lambda p: encoding.oneblob(p, 16)))(jnp.asarray(pts))))


def test_bad_bound_and_config_errors():
    with pytest.raises(ValueError, match="bound"):
        encoding.make_hash_spec(TINY, [[0, 1], [1, 0], [0, 1]])
    with pytest.raises(ValueError, match="finest"):
        encoding.make_hash_spec(MappingConfig(finest_voxel=1.0), OFFICE0)
