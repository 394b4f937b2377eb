"""Recorded RGB-D sequences (narutojax.sequences, narutojax map --sequence): tiny TUM and NICE-SLAM
Replica folders written from the project's own Sensor, read back, associated, mapped end to end."""

import json
import re
import shutil

import numpy as np
import pytest
from PIL import Image
from scipy.spatial.transform import Rotation

from narutojax import config as C
from narutojax import geometry, scenes, sequences
from narutojax.config import CameraConfig
from narutojax.passive import passive_poses
from narutojax.sim import Sensor

pytestmark = pytest.mark.xdist_group("sequence")  # the module fixture is built once, on one worker

N_FRAMES = 6


@pytest.fixture(scope="module")
def recording():
    """6 frames of the debug scene along the orbit at the debug camera (120 x 68)."""
    cfg = C.debug()
    scene = scenes.load(cfg.scene.spec, cfg.scene)
    sensor = Sensor(scene, cfg.camera)
    poses = passive_poses(sensor, "orbit", N_FRAMES)
    frames = [sensor.render(pose) for pose in poses]
    sensor.close()
    fx, fy, cx, cy = cfg.camera.intrinsics
    intrinsics = dict(width=cfg.camera.image_width, height=cfg.camera.image_height, fx=fx, fy=fy, cx=cx, cy=cy)
    return dict(poses=poses.astype(np.float64), rgb=[f[0] for f in frames], depth=[f[1] for f in frames], intrinsics=intrinsics)


def _u8(rgb):
    return np.round(np.clip(rgb, 0, 1) * 255).astype(np.uint8)


@pytest.fixture(scope="module")
def tum_dir(recording, tmp_path_factory):
    return _write_tum(tmp_path_factory.mktemp("tum"), recording)


def _write_tum(root, recording):
    """A TUM RGB-D folder of ``recording``'s frames. -> (root, timestamps)."""
    (root / "rgb").mkdir()
    (root / "depth").mkdir()
    stamps = 1305031102.0 + np.arange(N_FRAMES) / 30.0
    rgb_lines, depth_lines, gt_lines = ["# color images", "# timestamp filename"], ["# depth maps"], ["# timestamp tx ty tz qx qy qz qw"]
    for t, stamp in enumerate(stamps):
        Image.fromarray(_u8(recording["rgb"][t])).save(root / "rgb" / f"{stamp:.6f}.png")
        Image.fromarray(np.round(recording["depth"][t] * 5000).astype(np.uint16)).save(root / "depth" / f"{stamp + 0.004:.6f}.png")
        rgb_lines.append(f"{stamp:.6f} rgb/{stamp:.6f}.png")
        depth_lines.append(f"{stamp + 0.004:.6f} depth/{stamp + 0.004:.6f}.png")
        pose = recording["poses"][t]
        q = Rotation.from_matrix(pose[:3, :3]).as_quat()  # x y z w, as TUM
        gt_lines.append(f"{stamp - 0.003:.6f} " + " ".join(f"{v:.9f}" for v in (*pose[:3, 3], *q)))
    for name, lines in (("rgb.txt", rgb_lines), ("depth.txt", depth_lines), ("groundtruth.txt", gt_lines)):
        (root / name).write_text("\n".join(lines) + "\n")
    (root / "camera.yaml").write_text("# the debug camera\n" + "".join(f"{k}: {v}\n" for k, v in recording["intrinsics"].items()))
    return root, stamps


@pytest.fixture(scope="module")
def replica_dir(recording, tmp_path_factory):
    return _write_replica(tmp_path_factory.mktemp("replica"), recording)


def _write_replica(root, recording):
    """A NICE-SLAM Replica frames folder of ``recording``'s frames. -> root."""
    (root / "results").mkdir()
    for t in range(N_FRAMES):
        Image.fromarray(_u8(recording["rgb"][t])).save(root / "results" / f"frame{t:06d}.jpg", quality=95)
        Image.fromarray(np.round(recording["depth"][t] * 6553.5).astype(np.uint16)).save(root / "results" / f"depth{t:06d}.png")
    (root / "traj.txt").write_text("".join(" ".join(repr(float(v)) for v in pose.ravel()) + "\n" for pose in recording["poses"]))
    return root


@pytest.mark.slow
def test_tum_reader_returns_what_was_written(recording, tum_dir):
    root, stamps = tum_dir
    seq = sequences.read_sequence(root, CameraConfig())
    assert seq.layout == "tum" and len(seq) == N_FRAMES and seq.depth_scale == 5000.0
    assert seq.intrinsics_source.endswith("camera.yaml") and (seq.camera.width, seq.camera.fx, seq.camera.cy) == (120, 60.0, 33.5)
    np.testing.assert_allclose(seq.timestamps, stamps)
    np.testing.assert_allclose(seq.gt_poses, recording["poses"], atol=2e-6)
    for t in range(N_FRAMES):
        rgb, depth = seq.frame(t)
        np.testing.assert_array_equal(rgb, _u8(recording["rgb"][t]) / np.float32(255))
        np.testing.assert_allclose(depth, recording["depth"][t], atol=0.5 / 5000 + 1e-6)


@pytest.mark.slow
def test_replica_reader_with_the_config_camera(recording, replica_dir):
    fx, fy, cx, cy = (recording["intrinsics"][k] for k in ("fx", "fy", "cx", "cy"))
    camera = CameraConfig(width=120, height=68, fx=fx, fy=fy, cx=cx, cy=cy)
    seq = sequences.read_sequence(replica_dir, camera)
    assert seq.layout == "replica" and seq.intrinsics_source == "config camera fields" and seq.depth_scale == 6553.5
    np.testing.assert_array_equal(seq.timestamps, np.arange(N_FRAMES))
    np.testing.assert_array_equal(seq.gt_poses, recording["poses"].astype(np.float32))
    for t in range(N_FRAMES):
        rgb, depth = seq.frame(t)
        decoded = np.asarray(Image.open(replica_dir / "results" / f"frame{t:06d}.jpg").convert("RGB")) / np.float32(255)
        np.testing.assert_array_equal(rgb, decoded)
        assert np.mean(np.abs(rgb - recording["rgb"][t])) < 0.03  # JPEG
        np.testing.assert_allclose(depth, recording["depth"][t], atol=0.5 / 6553.5 + 1e-6)
    with pytest.raises(ValueError, match=r"frame000000.jpg is 120 x 68, but the camera is 1200 x 680"):
        sequences.read_sequence(replica_dir, CameraConfig()).frame(0)  # the Replica default camera


def test_downsampling_follows_the_camera(tum_dir):
    root, _ = tum_dir
    full = sequences.read_sequence(root, CameraConfig())
    half = sequences.read_sequence(root, CameraConfig(downsample=2))
    rgb, depth = full.frame(2)
    rgb2, depth2 = half.frame(2)
    assert rgb2.shape == (34, 60, 3) and depth2.shape == (34, 60)
    np.testing.assert_allclose(rgb2, rgb.reshape(34, 2, 60, 2, 3).mean(axis=(1, 3)), atol=1e-6)
    np.testing.assert_array_equal(depth2, depth[0::2, 0::2])


def test_association_against_a_hand_made_case(tmp_path):
    # greedy, one to one, by increasing difference, strictly below max_difference (TUM associate.py)
    pairs = sequences.associate([0.00, 0.03, 0.06, 0.10, 0.20], [0.005, 0.035, 0.045, 0.101, 0.5], 0.02)
    np.testing.assert_array_equal(pairs, [[0, 0], [1, 1], [2, 2], [3, 3]])
    np.testing.assert_array_equal(sequences.associate([0.0, 0.01], [0.008]), [[1, 0]])  # the closer one wins
    assert sequences.associate([0.0], [0.5]).shape == (0, 2)
    rng = np.random.default_rng(0)  # and the sorted search equals the all-pairs greedy of associate.py
    for _ in range(20):
        a, b = rng.uniform(0, 1, rng.integers(1, 25)), rng.uniform(0, 1, rng.integers(1, 25))
        diff = np.abs(a[:, None] - b[None])
        used_a, used_b, ref = set(), set(), []
        for _d, i, j in sorted((diff[i, j], i, j) for i, j in zip(*np.nonzero(diff < 0.05))):
            if i not in used_a and j not in used_b:
                used_a.add(i), used_b.add(j), ref.append((i, j))
        np.testing.assert_array_equal(sequences.associate(a, b, 0.05), np.asarray(sorted(ref)).reshape(-1, 2))
    # a folder: rgb 3 has no depth within 0.02 s, rgb 1 no GT pose -> frames 0 and 2 remain
    (tmp_path / "rgb.txt").write_text("# c\n0.000 a0.png\n0.100 a1.png\n0.200 a2.png\n0.300 a3.png\n")
    (tmp_path / "depth.txt").write_text("0.010 d0.png\n0.095 d1.png\n0.205 d2.png\n0.350 d3.png\n")
    (tmp_path / "groundtruth.txt").write_text("0.001 1 0 0 0 0 0 1\n0.140 9 9 9 0 0 0 1\n0.199 2 0 0 0 0 0 1\n")
    for name in ("a0", "a1", "a2", "a3", "d0", "d1", "d2", "d3"):
        (tmp_path / f"{name}.png").write_bytes(b"")
    seq = sequences.read_sequence(tmp_path, CameraConfig())
    assert [p.name for p in seq.rgb_paths] == ["a0.png", "a2.png"] and [p.name for p in seq.depth_paths] == ["d0.png", "d2.png"]
    np.testing.assert_allclose(seq.timestamps, [0.0, 0.2])
    np.testing.assert_allclose(seq.gt_poses[:, 0, 3], [1.0, 2.0])


def test_pose_conversion_against_a_hand_computed_case():
    # a camera at (1, 2, 3) looking along world +y, upright (image down = world -z): in narutojax's
    # convention the columns of R are right (1, 0, 0), down (0, 0, -1), forward (0, 1, 0)
    expected = np.array([[1, 0, 0, 1], [0, 0, 1, 2], [0, -1, 0, 3], [0, 0, 0, 1]], np.float64)
    np.testing.assert_allclose(np.asarray(geometry.look_at((1, 2, 3), (1, 3, 3))), expected, atol=1e-6)
    # TUM: R is a -90 deg turn about x, quaternion (qx, qy, qz, qw) = (-sin 45, 0, 0, cos 45)
    s = np.sqrt(0.5)
    np.testing.assert_allclose(sequences.tum_pose([1, 2, 3, -s, 0, 0, s]), expected, atol=1e-12)
    np.testing.assert_allclose(sequences.tum_pose([1, 2, 3, -2, 0, 0, 2]), expected, atol=1e-12)  # normalised
    np.testing.assert_allclose(sequences.tum_pose([0, 0, 0, 0, 0, s, s])[:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    # NICE-SLAM traj.txt: the same pose, row-major
    np.testing.assert_array_equal(sequences.replica_pose("1 0 0 1 0 0 1 2 0 -1 0 3 0 0 0 1".split()), expected)
    with pytest.raises(ValueError, match="last row"):
        sequences.replica_pose([1] * 16)


@pytest.mark.integration
def test_map_a_tum_sequence_end_to_end(recording, tum_dir, tmp_path, capsys):
    from narutojax import cli, trajectories

    root, stamps = tum_dir
    out = tmp_path / "out"
    assert cli.main(["map", "--sequence", str(root), "--out", str(out), "--preset", "debug", "--set", "camera.downsample=1"]) == 0
    assert (out / "mesh.ply").stat().st_size > 0 and (out / "uncertainty.npz").is_file()
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["ate_rmse_cm"] == pytest.approx(0.0, abs=1e-6) and metrics["rpe_trans_cm"] == pytest.approx(0.0, abs=1e-6)
    assert "accuracy_cm" not in metrics and "completion_ratio" not in metrics and metrics["mesh_metrics"].startswith("absent")
    assert metrics["mode"] == "sequence" and metrics["steps"] == N_FRAMES and metrics["mesh_faces"] > 0
    record = metrics["sequence"]
    assert record["layout"] == "tum" and record["bound_source"] == "back-projected depth at the GT poses"
    bound = np.asarray(record["bound"])
    points = np.concatenate([(np.asarray(geometry.pixel_directions(geometry.image_pixels(120, 68), (60, 60, 59.5, 33.5))) * d.reshape(-1, 1)) @ p[:3, :3].T + p[:3, 3] for d, p in zip(recording["depth"], recording["poses"])])
    assert np.all(points >= bound[:, 0]) and np.all(points <= bound[:, 1])
    np.testing.assert_allclose(trajectories.read_poses(out / "trajectory_gt.txt"), recording["poses"], atol=1e-5)
    stamps_written = np.loadtxt(out / "trajectory_est.txt")[:, 0]
    np.testing.assert_allclose(stamps_written, stamps, atol=1e-6)
    saved = json.loads((out / "config.json").read_text())
    assert saved["camera"]["width"] == 120 and saved["camera"]["depth_scale"] == 5000.0 and saved["scene"]["spec"] == f"sequence:{root}"


def test_missing_files_and_fields_get_clear_errors(tum_dir, replica_dir, tmp_path, capsys):
    from narutojax import cli

    root, _ = tum_dir
    broken = tmp_path / "broken"
    shutil.copytree(root, broken)
    gone = sorted((broken / "depth").iterdir())[3]
    gone.unlink()
    with pytest.raises(FileNotFoundError, match=re.escape(str(gone))):
        sequences.read_sequence(broken, CameraConfig())
    assert cli.main(["map", "--sequence", str(broken), "--out", str(tmp_path / "o"), "--preset", "debug"]) == 2
    assert str(gone) in capsys.readouterr().err
    (broken / "camera.yaml").write_text("width: 120\nheight: 68\nfx: 60\ncx: 59.5\ncy: 33.5\n")
    with pytest.raises(ValueError, match=r"camera.yaml has no field fy"):
        sequences.read_intrinsics(broken, CameraConfig())
    no_gt = tmp_path / "no_gt"
    shutil.copytree(replica_dir, no_gt)
    (no_gt / "traj.txt").unlink()
    assert sequences.read_sequence(no_gt, CameraConfig()).gt_poses is None
    with pytest.raises(ValueError, match="no GT poses.*--tracking"):
        from narutojax.passive import run_sequence

        run_sequence(C.debug(), no_gt, tmp_path / "o2")
    with pytest.raises(FileNotFoundError, match="neither a TUM RGB-D folder"):
        sequences.read_sequence(tmp_path, CameraConfig())


def _walk(recording):
    """6 frames of the debug scene, 3 cm and 2 deg apart, from the bound's centre toward a floor corner
    (a view with walls and floor: every direction of the pose is fixed by depth)."""
    cfg = C.debug()
    scene = scenes.load(cfg.scene.spec, cfg.scene)
    sensor = Sensor(scene, cfg.camera)
    bound = np.asarray(scene.bound)
    start = np.asarray(geometry.look_at(bound.mean(axis=1), bound[:, 0] + 0.2), np.float64)
    step = np.eye(4)
    step[:3, :3] = Rotation.from_rotvec([0.0, np.radians(2.0), 0.0]).as_matrix()
    step[:3, 3] = [0.02, 0.0, 0.02]
    poses = [start]
    for _ in range(N_FRAMES - 1):
        poses.append(poses[-1] @ step)
    frames = [sensor.render(pose) for pose in poses]
    sensor.close()
    return dict(recording, poses=np.stack(poses), rgb=[f[0] for f in frames], depth=[f[1] for f in frames])


@pytest.mark.integration
def test_tracking_without_gt_starts_at_identity_and_follows_the_walk(recording, tmp_path):
    # the default tracker: ICP of each frame's depth grid to the previous one, from Co-SLAM's constant-velocity prior
    from narutojax import cli, trajectories

    walk = _walk(recording)
    no_gt = _write_replica(tmp_path / "no_gt", walk) if (tmp_path / "no_gt").mkdir() is None else None
    (no_gt / "traj.txt").unlink()
    out = tmp_path / "out"
    fx, fy, cx, cy = (recording["intrinsics"][k] for k in ("fx", "fy", "cx", "cy"))
    sets = ["camera.width=120", "camera.height=68", f"camera.fx={fx}", f"camera.fy={fy}", f"camera.cx={cx}", f"camera.cy={cy}", "camera.downsample=1"]
    args = ["map", "--sequence", str(no_gt), "--tracking", "--out", str(out), "--preset", "debug"]
    assert cli.main(args + [a for s in sets for a in ("--set", s)]) == 0
    est = trajectories.read_poses(out / "trajectory_est.txt")
    assert est.shape == (N_FRAMES, 4, 4) and np.all(np.isfinite(est))
    np.testing.assert_allclose(est[0], np.eye(4), atol=1e-6)
    # the walk as seen from its first frame; the first velocity prior is 3 cm off, ICP takes it back
    truth = np.linalg.inv(walk["poses"][0]) @ walk["poses"]
    assert np.max(np.linalg.norm(est[:, :3, 3] - truth[:, :3, 3], axis=1)) < 0.003
    assert not (out / "trajectory_gt.txt").exists() and (out / "mesh.ply").is_file()
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["tracking"] is True and "ate_rmse_cm" not in metrics and metrics["pose_metrics"].startswith("absent")
    assert metrics["tracking_untracked_frames"] == 0
    assert metrics["sequence"]["bound_source"] == "back-projected depth at the first pose"
