"""The map update on a synthetic wall: uncertainty behaviour, finiteness reporting, Uncertainty Net."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from narutojax import geometry
from narutojax.config import CameraConfig, MappingConfig
from narutojax.mapping import mapper as mapper_lib
from narutojax.mapping.field import grid_lookup, make_field
from narutojax.mapping.frame import Frame, random_pixels
from narutojax.mapping.sampling import surface_points

BOUND = ((-1.5, 1.5), (-0.5, 2.5), (-1.0, 1.0))
WALL_Y = 2.0
NOISE = 0.3  # depth noise std (m) on the left half of the wall: well above sqrt(uncertainty_min) = 0.1 m
CAMERA = CameraConfig(width=40, height=30, fx=60.0, fy=60.0, cx=19.5, cy=14.5, far=5.0)  # narrow: +-18 deg
CFG = MappingConfig(
    n_levels=8, log2_table_size=12, finest_voxel=0.05, n_stratified=24, n_importance=8, n_rays=96, min_current_rays=32,
    n_active=32, smooth_lattice=4, keyframe_pixel_ratio=0.5, first_frame_iters=60,
)

pytestmark = pytest.mark.xdist_group("mapper")  # the module fixture is built once, on one worker


def wall_frame(key, mapper, noise=NOISE):
    """The camera at the origin looks along +y at the wall y = 2; left half (x < 0) has noisy depth."""
    k_pix, k_noise = jax.random.split(key)
    c2w = geometry.look_at(jnp.zeros(3), jnp.array([0.0, WALL_Y, 0.0]))
    pix = random_pixels(k_pix, mapper.camera, mapper.n_pixels)
    fx, fy, cx, cy = mapper.camera.intrinsics
    u = (pix % mapper.camera.width).astype(jnp.float32)
    v = (pix // mapper.camera.width).astype(jnp.float32)
    x = (u - cx) / fx * WALL_Y
    z = -(v - cy) / fy * WALL_Y
    depth = WALL_Y + jnp.where(x < 0, noise * jax.random.normal(k_noise, pix.shape), 0.0)
    rgb = jnp.stack([0.5 + 0.4 * jnp.sin(8 * x), 0.5 + 0.4 * jnp.cos(7 * z), jnp.full_like(x, 0.3)], -1)
    return Frame(c2w=c2w, pixel_index=pix, rgb=rgb, depth=depth)


@pytest.fixture(scope="module")
def trained():
    mapper = mapper_lib.make_mapper(CFG, CAMERA, BOUND, capacity=8)
    key = jax.random.PRNGKey(0)
    state0 = mapper.init(key)
    state, metrics = mapper.first_frame(state0, key, wall_frame(key, mapper))
    mapper_lib.check_finite(metrics, 0)
    for step in range(1, 6):
        k = jax.random.fold_in(key, step)
        frame = wall_frame(k, mapper)
        state = mapper.add_keyframe(state, frame)
        state, metrics = mapper.update(state, k, frame, CFG.map_iters)
        mapper_lib.check_finite(metrics, step)
    return mapper, state0, state, metrics


@pytest.mark.slow
def test_update_runs_and_counts(trained):
    mapper, _, state, metrics = trained
    assert int(state.iteration) == 60 + 5 * 10
    assert int(metrics["n_keyframes"]) == 6 and not bool(metrics["keyframe_overflow"])
    assert bool(metrics["finite"]) and bool(metrics["inputs_finite"])
    # the wall is where the SDF changes sign on the clean side
    s = jax.jit(jax.vmap(lambda y: mapper.field.sdf(state.params, jnp.array([0.3, y, 0.1]))))(jnp.array([1.6, WALL_Y + 0.07]))
    assert float(s[0]) > 0.3 and float(s[1]) < 0.0


@pytest.mark.slow
def test_untouched_voxels_keep_their_initial_value_and_observed_ones_drop(trained):
    mapper, state0, state, _ = trained
    spec = mapper.field.grid_spec
    grid0, grid = np.asarray(state0.params.uncertainty), np.asarray(state.params.uncertainty)
    ii, jj, kk = np.meshgrid(*[np.arange(n) for n in spec.shape], indexing="ij")
    x = spec.origin[0] + ii * spec.voxel
    y = spec.origin[1] + jj * spec.voxel
    z = spec.origin[2] + kk * spec.voxel
    # outside every camera ray (|x| <= y / 3 and |z| <= y / 4 inside the frustum) by 2 voxels, in front of the wall
    outside = (y <= 1.5) & ((np.abs(x) >= np.maximum(y, 0) / 3 + 0.25) | (np.abs(z) >= np.maximum(y, 0) / 4 + 0.25))
    assert outside.sum() > 500
    assert np.all(grid[outside] == grid0[outside]) and np.all(grid0 == CFG.uncertainty_init)
    # voxels on the observed clean wall: sigma^2 dropped from softplus(3) + 0.01 = 3.06 to near the floor
    wall = jnp.array([[0.3, WALL_Y, 0.0], [0.5, WALL_Y, 0.2], [0.2, WALL_Y, -0.2]])
    sigma2 = np.asarray(jax.vmap(lambda p: mapper.field.uncertainty(state.params, p))(wall))
    assert np.all(sigma2 < 0.1)
    raw_wall = np.asarray(jax.vmap(lambda p: grid_lookup(spec, state.params.uncertainty, p))(wall))
    assert np.all(raw_wall < CFG.uncertainty_init - 3.0)


def _never_observed(spec, slack: float):
    """Vertices no sample of a clean wall frame can reach: beyond the wall by tr + slack, or farther
    than ``slack`` from the camera's frustum (|x| <= y / 3, |z| <= y / 4, y >= 0). -> (nx, ny, nz) bool."""
    ii, jj, kk = np.meshgrid(*[np.arange(n) for n in spec.shape], indexing="ij")
    x, y, z = (spec.origin[a] + idx * spec.voxel for a, idx in enumerate((ii, jj, kk)))
    behind = y > WALL_Y + CFG.truncation + slack
    outside = (y < -slack) | ((np.abs(x) - y / 3) / np.sqrt(1 + 1 / 9) > slack) | ((np.abs(z) - y / 4) / np.sqrt(1 + 1 / 16) > slack)
    return behind | outside


@pytest.mark.slow
def test_uncertainty_changes_only_where_a_ray_observed_from_the_first_iteration_on():
    """Paper section 3.2: a clean wall, first frame, 1 then 200 iterations: every vertex that no sample in
    [0, D + tr] can touch (one voxel diagonal of trilinear support) holds exactly its initial value."""
    cfg = dataclasses.replace(CFG, first_frame_iters=200)
    mapper = mapper_lib.make_mapper(cfg, CAMERA, BOUND, capacity=2)
    key = jax.random.PRNGKey(3)
    frame = wall_frame(key, mapper, noise=0.0)
    state = mapper.add_keyframe(mapper.init(key), frame)
    spec = mapper.field.grid_spec
    untouchable = _never_observed(spec, np.sqrt(3) * spec.voxel)
    behind = untouchable & (np.arange(spec.shape[1])[None, :, None] * spec.voxel + spec.origin[1] > WALL_Y)
    assert behind.sum() > 300 and untouchable.sum() > 1000
    done = 0
    for n_iters in (1, cfg.uncertainty_every - 1, 200 - cfg.uncertainty_every):  # the first uncertainty step, then the rest
        state, metrics = mapper.update(state, jax.random.fold_in(key, done), frame, n_iters)
        mapper_lib.check_finite(metrics, done)
        done += n_iters
        grid = np.asarray(state.params.uncertainty)
        assert np.all(grid[untouchable] == cfg.uncertainty_init), (done, int((grid[untouchable] != cfg.uncertainty_init).sum()))
    assert done == 200
    wall = jnp.array([[0.3, WALL_Y, 0.0], [-0.3, WALL_Y, 0.2], [0.1, WALL_Y, -0.2]])
    sigma2 = np.asarray(jax.vmap(lambda p: mapper.field.uncertainty(state.params, p))(wall))
    assert np.all(sigma2 < 0.2)  # observed: down from softplus(3) + 0.01 = 3.06


@pytest.mark.slow
def test_noisy_region_is_more_uncertain(trained):
    mapper, _, state, _ = trained
    frame = wall_frame(jax.random.PRNGKey(123), mapper, noise=0.0)
    from narutojax.mapping.frame import frame_rays

    rays = frame_rays(mapper.camera, frame)
    sigma2 = np.asarray(jax.jit(mapper.field.uncertainty_batch)(state.params, surface_points(rays)))
    fx, _, cx, _ = mapper.camera.intrinsics
    noisy = (np.asarray(frame.pixel_index) % mapper.camera.width) < cx - 1  # x < 0 with a one-column margin
    clean = (np.asarray(frame.pixel_index) % mapper.camera.width) > cx + 1
    assert sigma2[noisy].mean() > 2.0 * sigma2[clean].mean()
    assert sigma2[clean].mean() < 0.2  # from softplus(3) + 0.01 = 3.06


@pytest.mark.slow
def test_nan_depth_is_reported(trained):
    mapper, _, state, _ = trained
    frame = wall_frame(jax.random.PRNGKey(7), mapper)
    bad = frame.replace(depth=frame.depth.at[3].set(jnp.nan))
    _, metrics = mapper.update(state, jax.random.PRNGKey(8), bad, 2)
    assert not bool(metrics["finite"]) and not bool(metrics["inputs_finite"])
    with pytest.raises(FloatingPointError, match="step 42"):
        mapper_lib.check_finite(metrics, 42)


@pytest.mark.slow
def test_nan_loss_skips_the_iteration(trained):
    mapper, _, state, _ = trained
    frame = wall_frame(jax.random.PRNGKey(9), mapper)
    bad = frame.replace(rgb=jnp.full_like(frame.rgb, jnp.nan))  # every current-frame ray: NaN colour loss
    new_state, metrics = mapper.update(state, jax.random.PRNGKey(10), bad, 2)
    assert not bool(metrics["finite"])
    assert int(new_state.iteration) == int(state.iteration)
    for a, b in zip(jax.tree_util.tree_leaves(new_state.params), jax.tree_util.tree_leaves(state.params)):
        np.testing.assert_array_equal(a, b)


def test_bad_capacity_is_an_error():
    with pytest.raises(ValueError, match="capacity"):
        mapper_lib.make_mapper(CFG, CAMERA, BOUND, capacity=None)


def test_uncertainty_net_variant():
    cfg = MappingConfig(n_levels=4, log2_table_size=10, finest_voxel=0.1, uncertainty="net")
    field = make_field(cfg, BOUND)
    params = field.init(jax.random.PRNGKey(0))
    pts = jnp.array([[0.0, 1.0, 0.0], [0.5, 2.0, -0.5]])
    sigma2 = jax.jit(jax.vmap(lambda p: field.uncertainty(params, p)))(pts)
    assert np.all(np.asarray(sigma2) > 0.5)  # starts high, like the grid
    grads = jax.jit(jax.grad(lambda p: jnp.sum(jax.vmap(lambda q: field.query(p, q)[2])(pts))))(params)
    assert all(float(jnp.abs(g).max()) == 0.0 for g in jax.tree_util.tree_leaves((grads.table, grads.decoders)))
    assert float(jnp.abs(grads.uncertainty["w1"]).max()) > 0.0
    with pytest.raises(ValueError, match="uncertainty"):
        make_field(MappingConfig(uncertainty="voxels"), BOUND)


def test_the_profiles_parts_compute_what_the_iteration_does():
    from narutojax.mapping import encoding
    from narutojax.mapping.profile import PARTS, decode_features, with_other

    field = make_field(MappingConfig(), ((-1.0, 1.0), (-1.0, 1.0), (-1.0, 1.0)))
    params = field.init(jax.random.PRNGKey(0))
    points = jax.random.uniform(jax.random.PRNGKey(1), (64, 3), jnp.float32, -0.9, 0.9)
    feats = encoding.hash_encode_batch(field.hash_spec, params.table, points)
    for part, whole in zip(decode_features(field, params, feats, points), field.query_batch(params, points)):
        np.testing.assert_allclose(np.asarray(part), np.asarray(whole), rtol=1e-6, atol=1e-7)
    figures = {"map_iter_ms": 100.0, **{f"map_part_{name}_ms": 10.0 for name in PARTS}}
    assert with_other(figures)["other_ms"] == 40.0 and figures["map_parts_share"] == 0.6
