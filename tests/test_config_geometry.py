"""Config presets, JSON round trips and overrides; pose and rotation helpers."""

import jax.numpy as jnp
import numpy as np
import pytest

from narutojax import config as C
from narutojax import geometry as G


def test_presets_follow_spec():
    rep = C.replica("office0")
    assert rep.scene.spec == "replica:office0" and rep.loop.steps == 2000
    assert (rep.camera.width, rep.camera.height, rep.camera.fx, rep.camera.cx) == (1200, 680, 600.0, 599.5)
    assert C.mp3d("x").loop.steps == 5000
    cam = C.CameraConfig(downsample=4)
    assert (cam.image_width, cam.image_height) == (300, 170)
    fx, fy, cx, cy = cam.intrinsics
    assert fx == 150.0 and cx == pytest.approx((599.5 + 0.5) / 4 - 0.5)


def test_json_round_trip_and_overrides(tmp_path):
    cfg = C.override(C.demo(), ["camera.downsample=8", "loop.seed=3", "mapping.active_rays=false", "scene.bound=[[0,1],[0,2],[0,3]]"])
    assert cfg.camera.downsample == 8 and cfg.loop.seed == 3 and cfg.mapping.active_rays is False
    assert cfg.scene.bound == ((0, 1), (0, 2), (0, 3))
    C.save(cfg, tmp_path / "c.json")
    assert C.load(tmp_path / "c.json") == cfg
    assert hash(cfg) == hash(C.load(tmp_path / "c.json"))


def test_bad_config_values_name_the_field(tmp_path):
    with pytest.raises(ValueError, match=r"unknown config field 'camera.zoom'"):
        C.override(C.demo(), ["camera.zoom=2"])
    with pytest.raises(ValueError, match=r"camera.downsample: cannot use 'two' as int"):
        C.override(C.demo(), ["camera.downsample=two"])
    with pytest.raises(ValueError, match=r"goal_z_offsets: cannot use '0.6,1.0' as tuple \(a JSON list"):
        C.override(C.demo(), ["planning.goal_z_offsets=0.6,1.0"])
    with pytest.raises(ValueError, match=r"must look like section.field=value"):
        C.override(C.demo(), ["camera.downsample"])
    (tmp_path / "bad.json").write_text('{"loop": {"steps": 1.5}}')
    with pytest.raises(ValueError, match=r"bad.json: config field loop.steps"):
        C.load(tmp_path / "bad.json")
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(ValueError, match=r"broken.json is not valid JSON"):
        C.load(tmp_path / "broken.json")


def test_look_at_is_opencv_convention():
    c2w = np.asarray(G.look_at([1.0, 2.0, 0.5], [3.0, 2.0, 0.5]))
    np.testing.assert_allclose(c2w[:3, 2], [1, 0, 0], atol=1e-6)  # z forward
    np.testing.assert_allclose(c2w[:3, 1], [0, 0, -1], atol=1e-6)  # y down
    np.testing.assert_allclose(c2w[:3, 0], [0, -1, 0], atol=1e-6)  # x right
    np.testing.assert_allclose(c2w[:3, :3] @ c2w[:3, :3].T, np.eye(3), atol=1e-6)
    straight_down = np.asarray(G.look_at([0.0, 0.0, 1.0], [0.0, 0.0, 0.0]))
    assert np.isfinite(straight_down).all() and abs(np.linalg.det(straight_down[:3, :3]) - 1) < 1e-5


def test_pixel_directions_and_world_rays():
    dirs = np.asarray(G.pixel_directions(np.array([[599.5, 339.5], [1199.5, 339.5]]), (600.0, 600.0, 599.5, 339.5)))
    np.testing.assert_allclose(dirs, [[0, 0, 1], [1, 0, 1]])  # right edge: 45 degrees, 90 deg horizontal FOV
    pix = G.image_pixels(3, 2)
    np.testing.assert_array_equal(pix[4], [1, 1])  # row-major: index = v * width + u


def test_quaternions_slerp_and_rotate_toward():
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q *= np.sign(q[0])
        r = G.quat_to_rotmat(jnp.asarray(q))
        np.testing.assert_allclose(np.asarray(G.rotmat_to_quat(r)), q, atol=1e-5)
    r0 = np.eye(3, dtype=np.float32)
    r1 = np.asarray(G.look_at([0, 0, 0], [0, 1, 0]))[:3, :3]
    total = float(G.rotation_angle(jnp.asarray(r0), jnp.asarray(r1)))
    step = G.rotate_toward(jnp.asarray(r0), jnp.asarray(r1), np.deg2rad(10.0))
    assert float(G.rotation_angle(jnp.asarray(r0), step)) == pytest.approx(np.deg2rad(10.0), abs=1e-4)
    assert float(G.rotation_angle(step, jnp.asarray(r1))) == pytest.approx(total - np.deg2rad(10.0), abs=1e-4)
    q0, q1 = G.rotmat_to_quat(jnp.asarray(r0)), G.rotmat_to_quat(jnp.asarray(r1))
    mid = G.slerp(q0, q1, 0.5)
    assert float(G.quat_angle(q0, mid)) == pytest.approx(total / 2, abs=1e-4)
