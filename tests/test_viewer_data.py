"""The run viewer's data side (narutojax.viz.run_data), without viser: what a run folder gives the
view at each step, and the errors of a folder that is not a run."""

import numpy as np
import pytest

from narutojax.viz import run_data as rd
from tests.viewer_run import SNAPSHOT_STEP, STEPS, write_run


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return write_run(tmp_path_factory.mktemp("viewer_run"))


def test_load_run_reads_the_folder(run_dir):
    data = rd.load_run(run_dir)
    assert data.steps == STEPS and data.poses.shape == (STEPS + 1, 4, 4)
    assert sorted(data.meshes) == [SNAPSHOT_STEP, STEPS] and data.meshes[STEPS].name == "mesh.ply"
    assert data.completion == {"steps": [SNAPSHOT_STEP, STEPS], "ratio": [45.0, 90.0]}
    assert len(data.uncertainty_sum) == STEPS and data.sigma2["sigma2"].ndim == 3
    # debug camera: 160 x 90 pixels at fy 80 (after downsample) or the full-size equivalent: aspect 16:9
    assert data.aspect == pytest.approx(1200 / 680) and 0.5 < data.fov < 2.0


def test_the_mesh_at_a_step_is_the_latest_at_or_before_it(run_dir):
    data = rd.load_run(run_dir)
    assert [data.mesh_step_at(t) for t in (0, SNAPSHOT_STEP - 1, SNAPSHOT_STEP, STEPS - 1, STEPS)] == [None, None, SNAPSHOT_STEP, SNAPSHOT_STEP, STEPS]


def test_stops_match_observe_stops_and_look_along_the_camera(run_dir):
    from narutojax.eval.exploration import observe_stops

    data = rd.load_run(run_dir)
    index, looks = data.stops()
    assert index.tolist() == [2, 7]
    np.testing.assert_allclose(data.poses[index, :3, 3], observe_stops(data.actions, data.poses))
    np.testing.assert_allclose(np.linalg.norm(looks, axis=1), 1.0, atol=1e-5)
    np.testing.assert_allclose(looks, data.poses[index, :3, 2])  # OpenCV: +z forward


def test_uncertainty_points_are_the_observed_vertices(run_dir):
    data = rd.load_run(run_dir)
    grid = data.sigma2["sigma2"]
    points, values = rd.uncertainty_points(data.sigma2)
    assert len(points) == int(np.sum(grid != 1.0)) and np.all(values < 1.0)
    # each point sits on its vertex: origin + index * voxel
    index = np.round((points - data.sigma2["origin"]) / data.sigma2["voxel"]).astype(int)
    np.testing.assert_allclose(grid[tuple(index.T)], values)
    few, _ = rd.uncertainty_points(data.sigma2, max_points=50)
    assert len(few) == 50
    colours = rd.colour_map(values)
    assert colours.shape == (len(values), 3) and colours.dtype == np.uint8


def test_the_goal_at_a_step_is_the_latest_sample(run_dir):
    data = rd.load_run(run_dir)
    assert data.goal_at(SNAPSHOT_STEP - 1) is None
    at5 = data.goal_at(SNAPSHOT_STEP)
    assert at5["goal"] is None and len(at5["targets"]) == 2  # NaN goal: none searched yet
    at10 = data.goal_at(STEPS)
    assert at10["step"] == STEPS and at10["goal"].shape == (3,) and at10["targets"].shape == (2, 3)


def test_the_planners_goal_sample_reads_goal_and_look_at_targets():
    from types import SimpleNamespace

    from narutojax.planning.planner_state import goal_sample

    queue = SimpleNamespace(points=np.arange(12.0).reshape(4, 3), valid=np.array([True, False, True, False]))
    sample = goal_sample(SimpleNamespace(goal=np.ones(3), goal_index=np.int32(2), lookat=queue))
    assert sample["goal"].tolist() == [1.0, 1.0, 1.0] and sample["targets"].shape == (4, 3) and sample["target_valid"].sum() == 2
    assert np.all(np.isnan(goal_sample(SimpleNamespace(goal=np.ones(3), goal_index=np.int32(-1), lookat=queue))["goal"]))
    data = rd.RunData(poses=np.eye(4)[None])
    data.add_goal(3, sample)
    data.add_goal(6, sample)
    assert data.goal_records["step"].tolist() == [3, 6] and data.goal_at(4)["step"] == 3


def test_extend_grows_a_live_run():
    data = rd.RunData(poses=np.eye(4)[None], final=False)
    data.extend(np.repeat(np.eye(4)[None], 3, axis=0), np.array([0, 1, 1]), np.array([3.0, 2.0, 1.0]))
    data.extend(np.repeat(np.eye(4)[None], 2, axis=0), np.array([0, 1]), np.array([0.5, 0.4]))
    assert data.steps == 5 and data.actions.tolist() == [0, 1, 1, 0, 1] and len(data.uncertainty_sum) == 5
    assert data.stops()[0].tolist() == [1, 4]


def test_a_folder_that_is_not_a_run_names_the_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such run folder"):
        rd.load_run(tmp_path / "absent")
    (tmp_path / "config.json").write_text("{}")
    with pytest.raises(FileNotFoundError, match="no trajectory.txt"):
        rd.load_run(tmp_path)


def test_view_without_the_extra_says_how_to_install(monkeypatch, capsys):
    import builtins

    from narutojax import cli

    real_import = builtins.__import__

    def no_viser(name, *args, **kwargs):
        if name == "viser" or name.startswith("viser."):
            raise ImportError("No module named 'viser'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_viser)
    assert cli.main(["view", "."]) == 2
    assert "pip install 'narutojax[viewer]'" in capsys.readouterr().err
