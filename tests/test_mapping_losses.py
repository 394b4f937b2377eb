"""Mapping losses vs hand computation (numpy loops) on tiny inputs."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from narutojax.config import MappingConfig
from narutojax.mapping import encoding, losses
from narutojax.mapping.render import Rendered

TR = 0.1


def test_rgb_and_depth_losses():
    rgb_hat = np.array([[0.1, 0.2, 0.3], [0.5, 0.5, 0.5], [0.9, 0.0, 1.0]], np.float32)
    rgb = np.array([[0.0, 0.2, 0.5], [0.4, 0.7, 0.5], [1.0, 0.0, 0.0]], np.float32)
    depth = np.array([2.0, 0.0, np.nan], np.float32)  # ray 1 and 2 have no valid depth
    depth_hat = np.array([2.5, 1.0, 3.0], np.float32)
    got = float(losses.rgb_loss(jnp.asarray(rgb_hat), jnp.asarray(rgb), jnp.asarray(depth), 0.05))
    sq = (rgb_hat - rgb) ** 2
    want = (sq[0].sum() + 0.05 * sq[1].sum() + 0.05 * sq[2].sum()) / 9
    assert abs(got - want) < 1e-7
    assert abs(float(losses.depth_loss(jnp.asarray(depth_hat), jnp.asarray(depth))) - 0.25) < 1e-7


def test_sdf_and_free_space_losses_by_hand():
    z = np.array([[0.5, 1.0, 1.85, 1.95, 2.05, 2.5], [0.2, 0.4, 0.6, 0.8, 1.0, 1.2], [1.0, 2.0, 2.92, 3.0, 3.08, 3.5]], np.float32)
    sdf = np.random.default_rng(0).normal(size=z.shape).astype(np.float32)
    depth = np.array([2.0, 0.0, 3.0], np.float32)
    got_band, got_free = (float(v) for v in losses.sdf_losses(jnp.asarray(z), jnp.asarray(sdf), jnp.asarray(depth), TR))
    n_front = n_band = 0
    front_sum = band_sum = 0.0
    for i in range(3):
        if depth[i] <= 0:
            continue
        for j in range(6):
            if z[i, j] < depth[i] - TR:
                n_front += 1
                front_sum += (sdf[i, j] - 1.0) ** 2
            elif abs(z[i, j] - depth[i]) <= TR:
                n_band += 1
                band_sum += (z[i, j] + sdf[i, j] * TR - depth[i]) ** 2
    assert (n_front, n_band) == (5, 5)
    total = n_front + n_band
    assert abs(got_free - front_sum / 18 * (1 - n_front / total)) < 1e-6
    assert abs(got_band - band_sum / 18 * (1 - n_band / total)) < 1e-7


def test_uncertainty_loss_per_ray_and_sigma_only_gradient():
    depth_hat = jnp.array([2.1, 1.0, 3.3, 0.7])
    sigma2 = jnp.array([0.04, 0.5, 0.2, 1.0])
    depth = jnp.array([2.0, 0.0, 3.0, 1.0])
    got = float(losses.uncertainty_loss(depth_hat, sigma2, depth))
    want = np.mean([(0.1**2) / (2 * 0.04) + 0.5 * np.log(0.04), (0.3**2) / (2 * 0.2) + 0.5 * np.log(0.2), (0.3**2) / (2 * 1.0) + 0.5 * np.log(1.0)])
    assert abs(got - want) < 1e-5
    g_depth, g_sigma = jax.grad(lambda a, b, c: losses.uncertainty_loss(a, b, c, train_geometry=False), argnums=(0, 1))(depth_hat, sigma2, depth)
    assert np.all(np.asarray(g_depth) == 0.0)  # sigma-only form: d_hat under stop_gradient
    # d/dsigma2 of e^2 / (2 s) + log(s) / 2 is (s - e^2) / (2 s^2), over 3 valid rays; ray 1 has none
    e2 = np.array([0.01, 0.0, 0.09, 0.09])
    s = np.asarray(sigma2)
    want_g = (s - e2) / (2 * s * s) / 3 * np.array([1, 0, 1, 1])
    np.testing.assert_allclose(np.asarray(g_sigma), want_g, rtol=1e-4, atol=1e-7)


def test_smoothness_loss_vs_numpy_lattice():
    cfg = MappingConfig(n_levels=3, log2_table_size=8, base_resolution=2, finest_voxel=0.25)
    bound = [[0.0, 1.0], [0.0, 1.0], [0.0, 1.0]]
    spec = encoding.make_hash_spec(cfg, bound)
    table = jax.random.normal(jax.random.PRNGKey(0), (3, 256, 2))
    lattice = losses.smoothness_lattice(jax.random.PRNGKey(1), jnp.asarray(bound), 4, 0.1, 0.05)
    lat = np.asarray(lattice)
    assert lat.shape == (4, 4, 4, 3)
    np.testing.assert_allclose(np.diff(lat, axis=0)[..., 0], 0.1, atol=1e-6)
    assert lat.min() >= 0.05 - 1e-6 and lat.max() <= 0.95 + 1e-6
    feats = np.asarray(jax.jit(jax.vmap(lambda p: encoding.hash_encode(spec, table, p)))(lattice.reshape(-1, 3))).reshape(4, 4, 4, -1)
    want = 0.0
    for i in range(4):
        for j in range(4):
            for k in range(4):
                for di, dj, dk in ((1, 0, 0), (0, 1, 0), (0, 0, 1)):
                    if i + di < 4 and j + dj < 4 and k + dk < 4:
                        want += np.sum((feats[i + di, j + dj, k + dk] - feats[i, j, k]) ** 2)
    got = float(jax.jit(lambda t, pts: losses.smoothness_loss(spec, t, pts))(table, lattice))
    assert abs(got - want / 64) < 1e-4 * max(1.0, want / 64)


def test_smoothness_lattice_larger_than_bound_is_clipped():
    lattice = np.asarray(losses.smoothness_lattice(jax.random.PRNGKey(2), jnp.array([[0.0, 1.0], [0.0, 5.0], [0.0, 0.5]]), 8, 0.1, 0.05))
    assert lattice[..., 2].max() <= 0.5 and lattice[..., 2].min() >= 0.05 - 1e-6


def test_total_loss_weights():
    cfg = MappingConfig()
    terms = {"rgb": 1.0, "depth": 2.0, "sdf": 3.0, "free": 4.0, "smooth": 5.0, "uncertainty": 6.0}
    assert abs(float(losses.total_loss(cfg, terms)) - (5 + 0.2 + 3000 + 40 + 5e-6 + 0.03)) < 1e-3


def test_mapping_losses_uses_rendered_values():
    cfg = MappingConfig()
    rendered = Rendered(
        rgb=jnp.full((2, 3), 0.5), depth=jnp.array([1.0, 2.0]), sigma2=jnp.array([0.1, 0.2]),
        z=jnp.array([[0.5, 0.95, 1.05], [1.0, 1.9, 2.5]]), sdf=jnp.zeros((2, 3)), weights=jnp.full((2, 3), 1 / 3),
        observed=jnp.ones((2, 3), bool), miss_free=jnp.zeros((2, 3), bool),
    )
    from narutojax.mapping.frame import RayBatch

    rays = RayBatch(jnp.zeros((2, 3)), jnp.zeros((2, 3)), jnp.zeros((2, 3)), jnp.array([1.0, 2.2]))
    terms = losses.mapping_losses(cfg, rendered, rays)
    assert abs(float(terms["rgb"]) - 0.25) < 1e-7
    assert abs(float(terms["depth"]) - 0.02) < 1e-6
    want_unc = 0.5 * (0.5 * np.log(0.1) + 0.04 / 0.4 + 0.5 * np.log(0.2))
    assert abs(float(terms["uncertainty"]) - want_unc) < 1e-5


def _eq8_setup(kendall_geometry):
    """A tiny field, three rays (one without depth) and the Eq. 8 term as a function of the geometry MLP's weights."""
    from narutojax.mapping.field import make_field
    from narutojax.mapping.frame import RayBatch
    from narutojax.mapping.render import render_rays

    cfg = MappingConfig(n_levels=4, log2_table_size=10, base_resolution=4, finest_voxel=0.1, n_stratified=8, n_importance=4, kendall_geometry=kendall_geometry)
    bound = [[-1.0, 1.0], [-1.0, 3.0], [-1.0, 1.0]]
    field = make_field(cfg, bound)
    params = field.init(jax.random.PRNGKey(0))
    params = params.replace(table=params.table * 3e3, uncertainty=params.uncertainty - 6.0)  # non-trivial SDF, sigma^2 ~ 0.01 + 0.05
    rays = RayBatch(
        origins=jnp.zeros((3, 3)),
        directions=jnp.array([[0.0, 1.0, 0.0], [0.1, 1.0, 0.2], [-0.3, 1.0, 0.0]]),
        rgb=jnp.full((3, 3), 0.5),
        depth=jnp.array([2.0, 0.0, 1.5]),
    )
    key = jax.random.PRNGKey(1)

    def term(geo):
        p = params.replace(decoders={**params.decoders, "geo": geo})
        out = render_rays(field, p, key, rays, 5.0, geometry_in_sigma2=cfg.kendall_geometry)
        return losses.uncertainty_loss(out.depth, out.sigma2, rays.depth, cfg.kendall_geometry)

    return params.decoders["geo"], term


@pytest.mark.slow
def test_eq8_trains_the_geometry_and_matches_finite_differences():
    geo, term = _eq8_setup(True)
    grads = jax.jit(jax.grad(term))(geo)
    f = jax.jit(term)
    rng = np.random.default_rng(0)
    for layer in range(2):
        g = np.asarray(grads[layer])
        assert np.abs(g).max() > 0
        for _ in range(3):  # directional central differences over the 20 largest entries (float32 signal)
            top = np.abs(g) >= np.sort(np.abs(g).ravel())[-20]
            direction = rng.standard_normal(g.shape).astype(np.float32) * top
            direction /= np.linalg.norm(direction)
            h = 1e-3
            plus = [w + h * direction if i == layer else w for i, w in enumerate(geo)]
            minus = [w - h * direction if i == layer else w for i, w in enumerate(geo)]
            fd = (float(f(plus)) - float(f(minus))) / (2 * h)
            analytic = float(np.sum(g * direction))
            assert abs(analytic) > 1e-3 and abs(fd - analytic) <= 0.03 * abs(analytic), (layer, fd, analytic)


def test_sigma_only_form_leaves_the_geometry_alone():
    geo, term = _eq8_setup(False)
    assert all(float(jnp.abs(g).max()) == 0.0 for g in jax.jit(jax.grad(term))(geo))


def test_missed_rays_are_free_space_samples():
    z = jnp.array([[0.5, 1.0, 1.5], [0.5, 1.0, 1.5]])
    sdf = jnp.array([[0.2, -0.5, 0.9], [1.0, 0.0, 1.0]])
    depth = jnp.array([-1.0, 0.0])  # a miss and an invalid return
    miss_free = jnp.array([[True, True, False], [False, False, False]])  # sample 2 of the miss is outside the bound
    band, free = losses.sdf_losses(z, sdf, depth, 0.1, miss_free)
    assert float(band) == 0.0 and float(free) == 0.0  # only front samples: the Co-SLAM balance 1 - N_front / N_all is 0
    # with a valid ray beside them the balance is non-trivial
    z2 = jnp.concatenate([z, jnp.array([[0.5, 1.95, 2.05]])])
    sdf2 = jnp.concatenate([sdf, jnp.array([[0.7, 0.3, -0.4]])])
    depth2 = jnp.concatenate([depth, jnp.array([2.0])])
    mf2 = jnp.concatenate([miss_free, jnp.zeros((1, 3), bool)])
    band, free = losses.sdf_losses(z2, sdf2, depth2, 0.1, mf2)
    n_front, n_band = 3, 2  # miss samples 0, 1 and the valid ray's 0.5; band: 1.95, 2.05
    want_free = ((0.2 - 1) ** 2 + (-0.5 - 1) ** 2 + (0.7 - 1) ** 2) / 9 * (1 - n_front / 5)
    want_band = ((1.95 + 0.3 * 0.1 - 2.0) ** 2 + (2.05 - 0.4 * 0.1 - 2.0) ** 2) / 9 * (1 - n_band / 5)
    assert abs(float(free) - want_free) < 1e-6 and abs(float(band) - want_band) < 1e-7
    _, free_off = losses.sdf_losses(z2, sdf2, depth2, 0.1, None)
    assert abs(float(free_off) - (0.7 - 1) ** 2 / 9 * (1 - 1 / 3)) < 1e-6  # the paper: misses are no evidence
