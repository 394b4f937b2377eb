"""The active loop end to end on a tiny scene: outputs, determinism, resume, seeds."""

import dataclasses
import json

import numpy as np
import pytest

from narutojax import config as C
from narutojax.mapping import native_encoding
from narutojax.provenance import code_fingerprint
from narutojax.runner import run, start_pose

# the module fixture's run is shared by these tests: keep them on one xdist worker
pytestmark = pytest.mark.xdist_group("loop")


def tiny(steps: int = 20) -> C.Config:
    cfg = C.debug()
    return dataclasses.replace(cfg, loop=dataclasses.replace(cfg.loop, steps=steps, chunk=10, checkpoint_every=10, eval_points=5000))


class HookRecorder:
    """A stand-in for the live viewer (viz.viewer.LiveViewer): notes the runner's calls."""

    def __init__(self):
        self.calls = []

    def begin(self, out_dir, first_pose, config):
        self.calls.append(("begin", np.asarray(first_pose).shape))

    def update(self, done, records, state, goals):
        self.calls.append(("update", done, len(records["pose"])))
        assert goals is None or set(goals) == {"goal", "targets", "target_valid"}  # the planner's goal_sample hook

    def end(self, out_dir):
        self.calls.append(("end",))


HOOK = HookRecorder()


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("full")
    return out, run(tiny(), out, progress=False, viewer=HOOK)


@pytest.mark.slow
def test_run_writes_every_output(uninterrupted):
    out, result = uninterrupted
    for name in ("config.json", "mesh.ply", "trajectory.txt", "trajectory.png", "curves.png", "slices.png", "metrics.json", "timing.json", "records.npz", "uncertainty.npz"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["steps"] == 20 and metrics["gt_collisions"] == 0 and metrics["outside_poses"] == 0
    assert metrics["code_fingerprint"] == code_fingerprint() and len(metrics["code_fingerprint"]) == 12  # which sources ran
    assert metrics["encoding_kernel"] == ("native" if native_encoding.available() else "xla")  # and which kernel
    derived = C.load_derived(out / "config.json")  # what the run applied to the scene, beside the config
    np.testing.assert_allclose(derived["scene_to_world"], np.eye(4)) and C.load(out / "config.json")
    assert np.asarray(derived["scene_bound"]).shape == (3, 2)
    planner = metrics["planner"]  # the NARUTO planner's summary hook
    assert planner["plans"] >= 1 and planner["plans"] >= planner["failed_plans"] + planner["no_goal_plans"]
    assert set(planner) >= {"escapes", "look_arounds", "map_collisions", "banned_goals"}
    assert 0.0 <= metrics["completion_ratio"] <= 100.0 and metrics["accuracy_cm"] > 0
    assert result.poses.shape == (21, 4, 4)
    steps = np.linalg.norm(np.diff(result.poses[:, :3, 3], axis=0), axis=1)
    assert steps.max() <= 0.1 + 1e-5  # SPEC: at most 10 cm per step
    assert len(open(out / "trajectory.txt").read().splitlines()) == 21
    timing = json.loads((out / "timing.json").read_text())
    assert timing["sim_ms_per_frame"] > 0 and timing["mapping_update_ms"] > 0
    assert timing["sim_frames"] == 1 + 20 // 5  # the first frame and the 4 keyframe / map-update steps, nothing else
    assert timing["planning_step_ms"] > 0 and timing["goal_search_ms"] > 0 and timing["reachability_ms"] > 0
    # the chunk's compile is timed apart from its steps: 0 where the loop (and its compiled chunk) was reused
    assert timing["loop_compile_s"] >= 0.0 and timing["loop_s"] > 0 and timing["loop_ms_per_step"] == pytest.approx(1e3 * timing["loop_s"] / 20)
    ex = metrics["exploration"]
    assert ex["observe_share"] == pytest.approx(metrics["actions"]["observe"] / 20) and ex["stops"] >= 0


@pytest.mark.slow
def test_the_viewer_hook_runs_after_each_chunk_and_is_timed(uninterrupted):
    out, result = uninterrupted
    assert HOOK.calls == [("begin", (4, 4)), ("update", 10, 10), ("update", 20, 10), ("end",)]
    timing = json.loads((out / "timing.json").read_text())
    assert timing["viewer_s"] >= 0 and 0 <= timing["viewer_share"] < 0.05 and timing == pytest.approx(result.timing)
    goals = np.load(out / "goals.npz")  # the planner's goal and look-at targets after each chunk
    assert goals["step"].tolist() == [10, 20] and goals["goal"].shape == (2, 3) and goals["targets"].shape[:2] == goals["target_valid"].shape
    from narutojax.viz.run_data import load_run

    data = load_run(out)  # what `narutojax view` reads, from a real run folder
    assert data.steps == 20 and 20 in data.meshes and data.sigma2 is not None and len(data.uncertainty_sum) == 20
    assert data.goal_at(20)["step"] == 20


@pytest.mark.slow
def test_uncertainty_file_holds_the_grid(uninterrupted):
    from narutojax.mapping import uncertainty_file

    out, _ = uninterrupted
    data = uncertainty_file.load(out / "uncertainty.npz")
    cfg = C.load(out / "config.json")
    sigma2, origin, voxel = data["sigma2"], data["origin"], float(data["voxel"])
    assert sigma2.dtype == np.float32 and sigma2.ndim == 3
    assert float(data["initial_sigma2"]) == pytest.approx(np.log1p(np.exp(cfg.mapping.uncertainty_init)) + cfg.mapping.uncertainty_min, rel=1e-6)
    assert voxel == pytest.approx(cfg.mapping.uncertainty_voxel)
    # vertex (0, 0, 0) at the bound's minimum, the last vertex at or just past its maximum
    from narutojax import scenes

    bound = np.asarray(scenes.load(cfg.scene.spec, cfg.scene).bound)
    np.testing.assert_allclose(origin, bound[:, 0], atol=1e-6)
    far_corner = origin + (np.array(sigma2.shape) - 1) * voxel
    assert np.all(far_corner >= bound[:, 1] - 1e-5) and np.all(far_corner < bound[:, 1] + voxel)
    # observed vertices dropped, most of the grid (never seen in 20 steps) holds its start value
    assert sigma2.min() < 0.5 * float(data["initial_sigma2"])
    assert np.mean(sigma2 == data["initial_sigma2"]) > 0.3
    with pytest.raises(FileNotFoundError, match="nowhere.npz"):
        uncertainty_file.load(out / "nowhere.npz")


@pytest.mark.integration
@pytest.mark.slow
def test_resume_gives_the_same_run(uninterrupted, tmp_path):
    _, full = uninterrupted
    first = run(tiny(), tmp_path, progress=False, stop_after=10)
    assert first.metrics["interrupted"] and first.metrics["steps_done"] == 10
    resumed = run(tiny(), tmp_path, resume=True, progress=False)
    np.testing.assert_array_equal(resumed.poses, full.poses)
    for key in ("accuracy_cm", "completion_cm", "completion_ratio", "trajectory_length_m"):
        assert resumed.metrics[key] == pytest.approx(full.metrics[key], rel=1e-6), key
    # the reused loop's timers count this run's casts only: steps 11-20 cast the frames of steps 15 and 20
    assert resumed.timing["sim_frames"] == 20 // 5 - 10 // 5


@pytest.mark.slow
def test_resume_refuses_a_different_config(uninterrupted):
    out, _ = uninterrupted
    other = dataclasses.replace(tiny(), loop=dataclasses.replace(tiny().loop, seed=5))
    with pytest.raises(ValueError, match="differs from the one given"):
        run(other, out, resume=True, progress=False)


@pytest.mark.slow
def test_seeds_change_the_start_pose():
    from narutojax import scenes
    from narutojax.sim import Sensor

    sensor = Sensor(scenes.load(tiny().scene.spec), tiny().camera)
    a, b, a2 = start_pose(sensor, 0), start_pose(sensor, 1), start_pose(sensor, 0)
    np.testing.assert_array_equal(a, a2)
    assert np.linalg.norm(a[:3, 3] - b[:3, 3]) > 1e-3 or np.abs(a[:3, :3] - b[:3, :3]).max() > 1e-3
    assert sensor.distance_to_surface(a[None, :3, 3], 0.3)[0] > 0.3


@pytest.mark.slow
def test_a_given_start_is_used_and_checked():
    from narutojax import scenes
    from narutojax.runner import given_start_pose
    from narutojax.sim import Sensor

    cfg = tiny()
    scene = scenes.load(cfg.scene.spec, cfg.scene)
    sensor = Sensor(scene, cfg.camera)
    sampled = start_pose(sensor, 0)
    x, y, z = (float(v) for v in sampled[:3, 3])
    pose = start_pose(sensor, 0, dataclasses.replace(cfg.loop, start=(x, y, z, 90.0)))
    np.testing.assert_allclose(pose[:3, 3], [x, y, z], atol=1e-6)
    np.testing.assert_allclose(pose[:3, 2], [0.0, 1.0, 0.0], atol=1e-6)  # yaw 90 deg: looking along +y, level
    bound = np.asarray(scene.bound)
    with pytest.raises(ValueError, match=r"loop.start / --start \[.*outside the scene bound"):
        given_start_pose(sensor, (bound[0, 1] + 1.0, y, z), 0.05)
    with pytest.raises(ValueError, match="inside the agent radius"):
        given_start_pose(sensor, (x, y, float(bound[2, 0]) + 0.1 + 0.02), 0.05)  # 2 cm above the floor (the bound has a 10 cm margin)
    with pytest.raises(ValueError, match="x,y,z or x,y,z,yaw_deg"):
        given_start_pose(sensor, (1.0, 2.0), 0.05)
    sensor.close()


def test_a_given_start_inside_furniture_is_refused(tmp_path):
    from narutojax import scenes
    from narutojax.runner import given_start_pose
    from narutojax.sim import Sensor
    from tests.test_sensor import room_with_table

    scene = scenes.load(str(room_with_table(tmp_path / "room.ply")))
    sensor = Sensor(scene, C.CameraConfig(downsample=8))
    given_start_pose(sensor, (-1.0, -0.5, 0.0), 0.05)  # free
    with pytest.raises(ValueError, match="inside geometry"):
        given_start_pose(sensor, (0.5, 0.2, -0.9), 0.05)  # the table's centre, 0.3 m from its faces
    sensor.close()


def test_export_in_the_input_frame_inverts_the_scene_transform(tmp_path):
    import trimesh

    from narutojax.commands import export_input_frame
    from narutojax.scenes import orient
    from narutojax.trajectories import read_poses

    to_world = np.eye(4)
    to_world[:3, :3] = 0.5 * orient.rotation_matrix((10.0, -20.0, 35.0))  # half scale (cm -> m style), rotated
    to_world[:3, 3] = [1.0, -2.0, 0.5]
    input_vertices = np.random.default_rng(0).uniform(-3, 3, (30, 3))
    world = orient.apply_transform(input_vertices, to_world)
    recon = trimesh.Trimesh(world, np.arange(30).reshape(10, 3), process=False)
    poses = np.repeat(np.eye(4)[None], 3, axis=0)
    poses[:, :3, 3] = world[:3]
    export_input_frame(tmp_path, recon, poses, to_world)
    back = trimesh.load(tmp_path / "mesh_input.ply", process=False)
    np.testing.assert_allclose(back.vertices, input_vertices, atol=1e-5)
    np.testing.assert_allclose(read_poses(tmp_path / "trajectory_input.txt")[:, :3, 3], input_vertices[:3], atol=1e-5)


@pytest.mark.integration
def test_a_run_with_nothing_left_stops_early_and_says_so(tmp_path, capsys):
    cfg = tiny()  # host-side loop settings only: the module's compiled loop is reused
    cfg = dataclasses.replace(cfg, loop=dataclasses.replace(cfg.loop, stop_when_done=True, done_sigma2=1e6))  # every target counts as done
    result = run(cfg, tmp_path, progress=True)
    assert result.metrics["steps"] == 10 and result.metrics["stopped_early"]["step"] == 10
    assert result.metrics["stopped_early"]["max_target_sigma2"] < 1e6 and len(result.poses) == 11
    said = capsys.readouterr()
    assert "stopping at step 10 of 20: no target left" in said.out + said.err
    assert json.loads((tmp_path / "metrics.json").read_text())["stopped_early"]["step"] == 10


@pytest.mark.parametrize("spec", ["procedural:room:0:open_side", "procedural:room:0:open_ceiling,holes", "procedural:apartment:0:open_ceiling"])
@pytest.mark.slow
def test_open_variants_get_a_sampled_start_inside_the_scene(spec):
    """The horizontal-band enclosure rule finds starts in open scans (the whole-sphere 95 % rule found none)."""
    from narutojax import scenes
    from narutojax.runner import backface_share
    from narutojax.sim import Sensor
    from narutojax.sim.free_space import escape_share

    sensor = Sensor(scenes.load(spec), C.CameraConfig(downsample=8))
    point = start_pose(sensor, 0)[:3, 3]
    bound = np.asarray(sensor.scene.bound)
    assert np.all(point > bound[:, 0]) and np.all(point < bound[:, 1])
    assert escape_share(sensor, point) <= 0.1 and backface_share(sensor, point) == 0.0
    assert float(sensor.distance_to_surface(point[None], 0.31)[0]) > 0.3
    sensor.close()
