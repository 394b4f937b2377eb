"""Ray samples, weights and compositing vs numpy per-ray loops."""

import jax
import jax.numpy as jnp
import numpy as np

from narutojax.config import MappingConfig
from narutojax.mapping import render
from narutojax.mapping.field import make_field
from narutojax.mapping.frame import RayBatch


def test_unjittered_band_samples_sit_evenly_from_d_minus_tr_to_d_plus_tr():
    """mapping.jitter_band=False (Co-SLAM): the band group is linspace(D - tr, D + tr, n) (no depth:
    linspace(0, far, n)), the same on every key; the stratified group still moves with the key."""
    for depth, want in ((2.0, np.linspace(1.9, 2.1, 11)), (0.0, np.linspace(0.0, 5.0, 11))):
        draws = [np.asarray(render.sample_depths(jax.random.PRNGKey(s), jnp.float32(depth), 5.0, 32, 11, 0.1, jitter_band=False)) for s in (1, 2)]
        for z in draws:
            matched = [np.min(np.abs(z - w)) for w in want]  # every linspace depth is among the samples
            assert max(matched) < 1e-6, (depth, matched)
        assert not np.allclose(draws[0], draws[1])  # the stratified samples differ
    jittered = np.asarray(render.sample_depths(jax.random.PRNGKey(1), jnp.float32(2.0), 5.0, 32, 11, 0.1))
    assert max(np.min(np.abs(jittered - w)) for w in np.linspace(1.9, 2.1, 11)) > 1e-4  # the default jitters the band


def test_sample_depths_valid_and_invalid():
    keys = jax.random.split(jax.random.PRNGKey(0), 64)
    depth = jnp.where(jnp.arange(64) % 4 == 0, 0.0, jnp.linspace(0.05, 7.0, 64))
    z = np.asarray(jax.jit(jax.vmap(lambda k, d: render.sample_depths(k, d, 5.0, 32, 11, 0.1)))(keys, depth))
    assert z.shape == (64, 43)
    assert np.all(np.diff(z, axis=1) >= 0) and np.all(z >= 0)
    for zi, d in zip(z, np.asarray(depth)):
        band = np.abs(zi - d) <= 0.1 + 1e-6
        if d > 0:
            assert band.sum() >= 11  # 11 band samples (stratified ones may fall in the band too)
            in_far = zi[~band]
            assert np.all(in_far <= 5.0 + 1e-6)
        else:
            assert np.all(zi <= 5.0 + 1e-6)
            # 32 + 11 stratified: every bin of [0, 5] of width 5/32 holds at least one sample
            counts = np.histogram(zi, bins=32, range=(0, 5))[0]
            assert np.all(counts >= 1)


def test_stratified_one_per_bin():
    z = np.asarray(render.stratified(jax.random.PRNGKey(1), 10, 1.0, 3.0))
    bins = np.floor((z - 1.0) / 0.2).astype(int)
    assert bins.tolist() == list(range(10))


def reference_weights(sdf, z, k, tr):
    w = [1 / (1 + np.exp(-k * s)) * 1 / (1 + np.exp(k * s)) for s in sdf]
    first = 0
    for i in range(len(sdf) - 1):
        if sdf[i] * sdf[i + 1] < 0:
            first = i
            break
    w = [wi if zi < z[first] + tr else 0.0 for wi, zi in zip(w, z)]
    total = sum(w) + 1e-8
    return np.array([wi / total for wi in w])


def reference_sigma2_hat(w, sigma2, z, depth, points, lo, hi, tr, far=5.0):
    """Loop form of Eq. 8's sigma_hat^2 over the observed samples (valid D, z <= min(D + tr, far), inside the bound)."""
    obs = [depth > 0 and zi <= depth + tr and zi <= far and all(lo[a] <= p[a] <= hi[a] for a in range(3)) for zi, p in zip(z, points)]
    total = sum(wi for wi, o in zip(w, obs) if o)
    if total > 1e-6:
        return sum(wi * si for wi, si, o in zip(w, sigma2, obs) if o) / total
    chosen = [si for si, o in zip(sigma2, obs) if o]
    return sum(chosen) / len(chosen) if chosen else 1.0


def test_weights_composite_vs_numpy_loop():
    rng = np.random.default_rng(0)
    n, m = 12, 20
    z = np.sort(rng.uniform(0, 5, (n, m)), axis=1).astype(np.float32)
    surface = rng.uniform(1, 4, (n, 1))
    sdf = ((surface - z) / 0.1).astype(np.float32)  # one crossing per ray
    sdf[0] = 0.3 + 0.01 * np.arange(m)  # no crossing: first change = sample 0
    sdf[1, 5] = -0.2  # an early spurious crossing
    rgb = rng.uniform(0, 1, (n, m, 3)).astype(np.float32)
    sigma2 = rng.uniform(0.01, 3, (n, m)).astype(np.float32)
    w = np.asarray(jax.vmap(lambda s, zz: render.ray_weights(s, zz, 10.0, 0.1))(jnp.asarray(sdf), jnp.asarray(z)))
    c, d = (np.asarray(a) for a in jax.vmap(render.composite)(jnp.asarray(w), jnp.asarray(z), jnp.asarray(rgb)))
    # observed depths: some before the rendered surface (weight beyond D + tr is not observed), one invalid
    depth = (surface[:, 0] + rng.uniform(-0.4, 0.1, n)).astype(np.float32)
    depth[2] = 0.0
    points = np.stack([np.zeros_like(z), z, np.zeros_like(z)], -1)
    lo, hi = np.array([-1.0, 0.0, -1.0]), np.array([1.0, 4.2, 1.0])  # samples beyond y = 4.2 are outside
    obs = jax.vmap(lambda zz, dd, pp: render.observed_samples(zz, dd, pp, 0.1, 4.0, jnp.asarray(lo), jnp.asarray(hi)))(
        jnp.asarray(z), jnp.asarray(depth), jnp.asarray(points)
    )
    s2 = np.asarray(jax.vmap(render.composite_sigma2)(jnp.asarray(w), jnp.asarray(sigma2), obs))
    for i in range(n):
        wr = reference_weights(sdf[i].astype(np.float64), z[i].astype(np.float64), 10.0, 0.1)
        np.testing.assert_allclose(w[i], wr, atol=1e-6)
        np.testing.assert_allclose(c[i], (wr[:, None] * rgb[i]).sum(0), atol=1e-5)
        np.testing.assert_allclose(d[i], (wr * z[i]).sum(), atol=1e-5)
        want_s2 = reference_sigma2_hat(wr, sigma2[i], z[i], depth[i], points[i], lo, hi, 0.1, far=4.0)
        np.testing.assert_allclose(s2[i], want_s2, rtol=1e-5)
    assert s2[2] == 1.0  # no valid depth: nothing observed
    # weights vanish on ray 1 beyond its early crossing at sample 5 (+ tr)
    assert np.all(w[1][z[1] >= z[1][4] + 0.1] == 0.0)


def test_sigma2_hat_falls_back_to_mean_of_observed_when_weights_vanish():
    z = jnp.linspace(0.5, 4.5, 20)
    w = render.ray_weights(jnp.full((20,), 30.0), z, 10.0, 0.1)  # sigmoid(-300) underflows
    s2 = jnp.linspace(0.1, 2.0, 20)
    observed = z <= 2.0
    s2_hat = render.composite_sigma2(w, s2, observed)
    assert float(jnp.sum(w)) == 0.0
    np.testing.assert_allclose(float(s2_hat), float(jnp.mean(s2[observed])), rtol=1e-6)


def test_sigma2_hat_gradient_is_zero_on_unobserved_and_weightless_samples():
    z = jnp.linspace(0.5, 4.5, 20)
    sdf = (2.2 - z) / 0.1  # the map's surface at 2.2 m, the sensor saw 2.0 m
    w = render.ray_weights(sdf, z, 10.0, 0.1)
    observed = render.observed_samples(z, jnp.float32(2.0), jnp.stack([jnp.zeros(20), z, jnp.zeros(20)], -1), 0.1, 5.0, jnp.full(3, -9.0), jnp.full(3, 9.0))
    grad = np.asarray(jax.grad(lambda s2: render.composite_sigma2(w, s2, observed))(jnp.ones(20)))
    assert np.any(np.asarray(w)[~np.asarray(observed)] > 1e-3)  # rendering weight lies beyond D + tr
    assert np.all(grad[~np.asarray(observed)] == 0.0)
    assert np.any(grad > 0)


def test_render_rays_matches_pointwise_field():
    cfg = MappingConfig(n_levels=4, log2_table_size=10, base_resolution=4, finest_voxel=0.1, n_stratified=8, n_importance=3)
    bound = [[-1.0, 1.0], [-1.0, 3.0], [-1.0, 1.0]]
    field = make_field(cfg, bound)
    params = field.init(jax.random.PRNGKey(0))
    params = params.replace(table=params.table * 1e3)  # non-trivial SDF
    rays = RayBatch(
        origins=jnp.zeros((3, 3)),
        directions=jnp.array([[0.0, 1.0, 0.0], [0.1, 1.0, 0.2], [-0.3, 1.0, 0.0]]),
        rgb=jnp.full((3, 3), 0.5),
        depth=jnp.array([2.0, 0.0, 1.5]),
    )
    key = jax.random.PRNGKey(1)
    out = jax.jit(lambda p, k, r: render.render_rays(field, p, k, r, 5.0))(params, key, rays)
    keys = jax.random.split(key, 3)
    query = jax.jit(jax.vmap(lambda p: field.query(params, p)))
    for i in range(3):
        z = render.sample_depths(keys[i], rays.depth[i], 5.0, 8, 3, 0.1)
        np.testing.assert_allclose(out.z[i], z, atol=1e-6)
        pts = rays.origins[i][None, :] + z[:, None] * rays.directions[i][None, :]
        sdf, rgb, s2 = query(pts)
        np.testing.assert_allclose(out.sdf[i], sdf, atol=1e-5)
        w = reference_weights(np.asarray(sdf, np.float64), np.asarray(z, np.float64), cfg.sharpness, cfg.truncation)
        np.testing.assert_allclose(out.depth[i], (w * np.asarray(z)).sum(), atol=1e-4)
        np.testing.assert_allclose(out.rgb[i], (w[:, None] * np.asarray(rgb)).sum(0), atol=1e-5)
        lo, hi = np.array(bound)[:, 0], np.array(bound)[:, 1]
        want_s2 = reference_sigma2_hat(w, np.asarray(s2), np.asarray(z), float(rays.depth[i]), np.asarray(pts), lo, hi, cfg.truncation)
        np.testing.assert_allclose(out.sigma2[i], want_s2, rtol=1e-4)
