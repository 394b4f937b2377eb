"""The native CPU hash encoding (narutojax/mapping/native_encoding.py) against the XLA path."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from narutojax.config import MappingConfig, debug
from narutojax.mapping import encoding, native_encoding
from narutojax.provenance import kernel_fallback_notice, warn_kernel_fallback

built = pytest.mark.skipif(not native_encoding.available(), reason=f"native hash-grid kernel unavailable: {native_encoding.unavailable_reason()}; {native_encoding.build_hint()}")

TINY = MappingConfig(n_levels=5, log2_table_size=10, base_resolution=4, finest_voxel=0.05)  # dense and hashed levels
TINY_BOUND = [[-0.3, 0.7], [0.1, 1.1], [-1.0, 0.0]]
OFFICE0 = [[-2.2, 2.6], [-3.4, 2.1], [-1.4, 2.0]]
# (config, bound): tiny, the debug preset's grid (T = 2^12) and the replica preset's (T = 2^16, 16 levels)
GRIDS = {"tiny": (TINY, TINY_BOUND), "debug": (debug().mapping, OFFICE0), "replica": (MappingConfig(), OFFICE0)}
# the two ends in make test; the debug preset's grid, between them, in the integration tier
GRID_PARAMS = ["tiny", pytest.param("debug", marks=pytest.mark.integration), "replica"]


def specs(name):
    """(native spec, xla spec) of a named grid."""
    cfg, bound = GRIDS[name]
    return (encoding.make_hash_spec(dataclasses.replace(cfg, encoding_backend=b), bound) for b in ("native", "xla"))


def random_points(key, bound, n, margin=0.3):
    """n points uniform in the bound grown by ``margin`` of its extent per side (some outside). -> (n, 3)."""
    bound = np.asarray(bound, np.float32)
    ext = bound[:, 1] - bound[:, 0]
    return jax.random.uniform(key, (n, 3), jnp.float32, bound[:, 0] - margin * ext, bound[:, 1] + margin * ext)


def random_table(key, spec, scale=1.0):
    return jax.random.uniform(key, (spec.n_levels, spec.table_size, spec.features), jnp.float32, -scale, scale)


def gradient_case(grid, seed, n):
    """(native spec, xla spec, n random points, a random table, a random features cotangent) of a named grid."""
    native, xla = specs(grid)
    k_pts, k_table, k_probe = jax.random.split(jax.random.PRNGKey(seed), 3)
    pts = random_points(k_pts, GRIDS[grid][1], n)
    return native, xla, pts, random_table(k_table, native), jax.random.normal(k_probe, (n, native.out_dim), jnp.float32)


def xla_rows(spec, points):
    """XLA's corner rows and weights, (N, L, 8) each (jitted, as the mapper runs them)."""
    cells = jax.jit(jax.vmap(encoding.hash_corners, in_axes=(None, 0)), static_argnums=0)
    return cells(spec, jax.jit(lambda p: encoding.normalise(spec, p))(points))


@built
@pytest.mark.parametrize("grid", GRID_PARAMS)
def test_corner_rows_are_bit_identical_to_xla(grid):
    native, xla = specs(grid)
    assert any(native.dense) and not all(native.dense)
    pts = random_points(jax.random.PRNGKey(0), GRIDS[grid][1], 20_000)
    table = random_table(jax.random.PRNGKey(1), native)
    rows, weights = jax.jit(lambda t, p: native_encoding.corner_rows(native, t, p))(table, pts)
    want_rows, want_weights = xla_rows(xla, pts)
    np.testing.assert_array_equal(np.asarray(rows), np.asarray(want_rows))
    np.testing.assert_allclose(np.asarray(weights), np.asarray(want_weights), atol=1e-7)
    assert (np.asarray(rows) >= np.arange(native.n_levels)[None, :, None] * native.table_size).all()


@built
@pytest.mark.parametrize("grid", GRID_PARAMS)
@pytest.mark.slow
def test_features_and_table_gradient_match_xla(grid):
    native, xla, pts, table, probe = gradient_case(grid, 2, 30_000)

    def run(spec):
        # points as arguments: closed over, XLA would constant-fold their corners without FMAs
        loss = lambda t, p: jnp.sum(jnp.sin(encoding.hash_encode_batch(spec, t, p)) * probe)
        feats = jax.jit(lambda t, p: encoding.hash_encode_batch(spec, t, p))(table, pts)
        return np.asarray(feats), np.asarray(jax.jit(jax.grad(loss))(table, pts))

    feats, grad = run(native)
    want_feats, want_grad = run(xla)
    assert np.abs(feats - want_feats).max() <= 1e-6
    assert np.abs(want_grad).max() > 1.0
    assert np.abs(grad - want_grad).max() / np.abs(want_grad).max() <= 1e-5
    # rows a level never uses (past a dense level's size) get exactly zero
    for level, size in enumerate(native.level_sizes):
        assert not grad[level, size:].any()


@built
@pytest.mark.slow
def test_one_and_two_threads_and_reruns_are_bit_identical():
    native, _ = specs("replica")
    pts = random_points(jax.random.PRNGKey(3), OFFICE0, 50_000)
    table = random_table(jax.random.PRNGKey(4), native)
    cot = jax.random.normal(jax.random.PRNGKey(5), (pts.shape[0], native.out_dim), jnp.float32)
    outs = []
    for threads in (1, 2, 3, 2):
        feats = jax.jit(lambda t, p, k=threads: native_encoding.encode(native, t, p, n_threads=k))(table, pts)
        grad = jax.jit(lambda t, p, c, k=threads: native_encoding.table_grad(native, t, p, c, n_threads=k))(table, pts, cot)
        point_grad = jax.jit(jax.grad(lambda p, k=threads: jnp.sum(native_encoding.encode(native, table, p, n_threads=k) * cot)))(pts)
        outs.append((np.asarray(feats), np.asarray(grad), np.asarray(point_grad)))
    for feats, grad, point_grad in outs[1:]:
        np.testing.assert_array_equal(feats, outs[0][0])
        np.testing.assert_array_equal(grad, outs[0][1])
        np.testing.assert_array_equal(point_grad, outs[0][2])


@built
@pytest.mark.slow
def test_composes_with_jit_grad_scan_cond_and_vmap():
    native, xla = specs("tiny")
    pts = random_points(jax.random.PRNGKey(6), TINY_BOUND, 3 * 500).reshape(3, 500, 3)
    table = random_table(jax.random.PRNGKey(7), native)

    def scanned(spec, t, points):
        # scan over point batches; a cond whose branches both encode (one doubled)
        def body(acc, p):
            f = jax.lax.cond(acc > 0.0, lambda: 2.0 * encoding.hash_encode_batch(spec, t, p), lambda: encoding.hash_encode_batch(spec, t, p))
            return acc + jnp.sum(f**2), jnp.sum(f, axis=0)
        return jax.lax.scan(body, jnp.zeros(()), points)

    for fn in (lambda s, t, p: scanned(s, t, p)[0], lambda s, t, p: jnp.sum(scanned(s, t, p)[1] ** 2)):
        got_val, got_grad = jax.jit(jax.value_and_grad(functools.partial(fn, native)))(table, pts)
        want_val, want_grad = jax.jit(jax.value_and_grad(functools.partial(fn, xla)))(table, pts)
        np.testing.assert_allclose(float(got_val), float(want_val), rtol=1e-5)
        assert np.abs(np.asarray(got_grad - want_grad)).max() <= 1e-5 * np.abs(np.asarray(want_grad)).max()

    # vmap over point batches (one native call per batch) and over tables
    got = jax.jit(jax.vmap(lambda p: encoding.hash_encode_batch(native, table, p)))(pts)
    want = jax.jit(jax.vmap(lambda p: encoding.hash_encode_batch(xla, table, p)))(pts)
    assert np.abs(np.asarray(got - want)).max() <= 1e-6
    np.testing.assert_array_equal(np.asarray(got[1]), np.asarray(jax.jit(lambda p: encoding.hash_encode_batch(native, table, p))(pts[1])))
    tables = jnp.stack([table, -table])
    cube = lambda spec: jax.vmap(jax.grad(lambda t, p: jnp.sum(encoding.hash_encode_batch(spec, t, p) ** 3)), in_axes=(0, None))
    got, want = jax.jit(cube(native))(tables, pts[0]), jax.jit(cube(xla))(tables, pts[0])
    assert np.abs(np.asarray(got - want)).max() <= 1e-5 * np.abs(np.asarray(want)).max()


@built
@pytest.mark.parametrize("grid", ["tiny", "replica"])
@pytest.mark.slow
def test_point_gradient_matches_xla(grid):
    # reverse mode through the points (bundle adjustment, tracking): the native pass against XLA's
    # autodiff of the same interpolation, on points inside and outside the bound
    native, xla, pts, table, probe = gradient_case(grid, 9, 20_000)

    def grads(spec):
        loss = lambda t, p: jnp.sum(jnp.sin(encoding.hash_encode_batch(spec, t, p)) * probe)
        return [np.asarray(g) for g in jax.jit(jax.grad(loss, argnums=(0, 1)))(table, pts)]

    (g_table, g_pts), (want_table, want_pts) = grads(native), grads(xla)
    assert np.abs(want_pts).max() > 1.0
    assert np.abs(g_pts - want_pts).max() / np.abs(want_pts).max() <= 1e-5
    assert np.abs(g_table - want_table).max() / np.abs(want_table).max() <= 1e-5
    # forward mode is refused by JAX (a custom VJP), with its own message
    with pytest.raises(TypeError, match="custom_vjp"):
        jax.jvp(lambda p: encoding.hash_encode_batch(native, table, p), (pts[:4],), (jnp.ones_like(pts[:4]),))


@pytest.mark.integration
@built
def test_the_mapper_iteration_compiles_without_the_point_gradient():
    # nothing in a map iteration depends on the points' gradient: XLA removes its native call
    from narutojax.mapping.bench import synthetic_frame
    from narutojax.mapping.mapper import make_mapper

    cfg = debug()
    mapper = make_mapper(dataclasses.replace(cfg.mapping, encoding_backend="native"), cfg.camera, OFFICE0, capacity=2)
    key = jax.random.PRNGKey(0)
    state = mapper.add_keyframe(mapper.init(key), synthetic_frame(key, mapper))
    text = jax.jit(mapper.iterate).lower(state, key, synthetic_frame(key, mapper)).compile().as_text()
    assert native_encoding.TARGETS["table_grad"] in text and native_encoding.TARGETS["point_grad"] not in text


@built
def test_auto_picks_the_native_kernel_on_the_cpu():
    assert jax.default_backend() == "cpu"
    cfg, bound = GRIDS["tiny"]
    auto = encoding.make_hash_spec(cfg, bound)
    assert cfg.encoding_backend == "auto" and auto.backend == "auto" and encoding.uses_native(auto)
    assert (encoding.encoding_kernel("auto"), encoding.encoding_kernel("native"), encoding.encoding_kernel("xla")) == ("native", "native", "xla")
    assert kernel_fallback_notice("auto") == "" and kernel_fallback_notice("xla") == ""  # nothing to say where native runs or XLA was asked for
    xla = encoding.make_hash_spec(dataclasses.replace(cfg, encoding_backend="xla"), bound)
    assert not encoding.uses_native(xla)
    table = random_table(jax.random.PRNGKey(10), auto)
    pts = random_points(jax.random.PRNGKey(11), bound, 64)

    def hlo(spec):
        return jax.jit(jax.value_and_grad(lambda t: jnp.sum(encoding.hash_encode_batch(spec, t, pts) ** 2))).lower(table).as_text()

    text = hlo(auto)
    assert native_encoding.TARGETS["encode"] in text and native_encoding.TARGETS["table_grad"] in text
    assert native_encoding.TARGETS["encode"] not in hlo(xla)


@pytest.mark.integration
@built
def test_mapper_iteration_native_matches_xla():
    from narutojax.config import CameraConfig
    from narutojax.mapping.bench import synthetic_frame
    from narutojax.mapping.mapper import make_mapper

    cfg = debug().mapping
    results = []
    for backend in ("native", "xla"):
        mapper = make_mapper(dataclasses.replace(cfg, encoding_backend=backend), CameraConfig(downsample=10), OFFICE0, capacity=2)
        key = jax.random.PRNGKey(12)
        state = mapper.add_keyframe(mapper.init(key), synthetic_frame(key, mapper))
        state, metrics = jax.jit(mapper.iterate)(state, key, synthetic_frame(jax.random.fold_in(key, 1), mapper))
        results.append((state.params.table, metrics["loss"]))
    (table, loss), (want_table, want_loss) = results
    np.testing.assert_allclose(float(loss), float(want_loss), rtol=1e-5)
    np.testing.assert_allclose(np.asarray(table), np.asarray(want_table), atol=1e-6)


def test_backend_field_is_validated_and_an_unbuilt_kernel_is_explained(monkeypatch, capsys):
    with pytest.raises(ValueError, match="config field mapping.encoding_backend must be one of 'auto', 'native', 'xla', got 'gpu'"):
        encoding.make_hash_spec(dataclasses.replace(TINY, encoding_backend="gpu"), TINY_BOUND)
    monkeypatch.setattr(native_encoding, "_state", {"ok": False, "reason": "the native hash-grid extension x is not built"})
    with pytest.raises(RuntimeError, match=r"encoding_backend='native'.*not built.*make install"):
        encoding.make_hash_spec(dataclasses.replace(TINY, encoding_backend="native"), TINY_BOUND)
    auto = encoding.make_hash_spec(TINY, TINY_BOUND)
    assert not encoding.uses_native(auto)  # auto falls back to XLA
    assert encoding.encoding_kernel("auto") == "xla" and encoding.encoding_kernel("xla_autodiff") == "xla"  # what metrics.json records
    notice = kernel_fallback_notice("auto")  # what a run prints at its start
    assert "encoding_backend='auto' runs the XLA" in notice and "x is not built" in notice and "make install" in notice
    assert kernel_fallback_notice("xla") == ""
    warn_kernel_fallback("auto")
    assert capsys.readouterr().err == notice + "\n"
    table = random_table(jax.random.PRNGKey(13), auto)
    assert encoding.hash_encode_batch(auto, table, random_points(jax.random.PRNGKey(14), TINY_BOUND, 8)).shape == (8, auto.out_dim)
