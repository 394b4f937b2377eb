"""The replay planner, and passive scans run through the active loop's one step."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from narutojax import config as C
from narutojax.planning.protocol import MOVE, STAY, Planner
from narutojax.planning.replay import make_replay_planner, replay_factory


def _poses(n: int) -> np.ndarray:
    poses = np.repeat(np.eye(4, dtype=np.float32)[None], n, axis=0)
    poses[:, 0, 3] = np.arange(n) * 0.05
    return poses


def test_replay_commands_each_pose_in_turn_then_stays():
    poses = _poses(4)
    planner = make_replay_planner(poses)
    assert isinstance(planner, Planner)
    state = planner.init(jnp.asarray(poses[0]))
    step = jax.jit(planner.step)
    seen, actions = [], []
    for _ in range(6):
        state, pose, action = step(state, jax.random.PRNGKey(0), None, jnp.eye(4))
        seen.append(float(pose[0, 3]))
        actions.append(int(action))
    # the reference: pose 1, 2, 3, then the last pose held
    np.testing.assert_allclose(seen, [0.05, 0.10, 0.15, 0.15, 0.15, 0.15], atol=1e-7)
    assert actions == [MOVE, MOVE, MOVE, STAY, STAY, STAY]
    assert planner.refused(state) is state and planner.summary(state) == {"replay_poses": 4, "replay_index": 3}


def test_replay_states_of_one_length_share_a_program():
    a, b = make_replay_planner(_poses(5)), make_replay_planner(_poses(5) + 1.0)
    lowered = [jax.jit(p.step).lower(p.init(jnp.eye(4)), jax.random.PRNGKey(0), None, jnp.eye(4)).as_text() for p in (a, b)]
    assert lowered[0] == lowered[1]  # the poses are state, not constants


def test_bad_poses_are_refused_by_name():
    with pytest.raises(ValueError, match=r"\(T, 4, 4\)"):
        make_replay_planner(np.zeros((3, 3, 3)))
    bad = _poses(3)
    bad[1, 0, 0] = np.nan
    with pytest.raises(ValueError, match="pose 1 is not finite"):
        make_replay_planner(bad)
    assert replay_factory(_poses(2))(C.PlanningConfig(), np.zeros((3, 2))).poses.shape == (2, 4, 4)


@pytest.mark.integration  # a second whole run: make test keeps one
def test_a_passive_scan_runs_the_loop_step_and_its_folder(tmp_path):
    from narutojax import loop, scenes, trajectories
    from narutojax.passive import passive_poses, run_passive
    from narutojax.sim import Sensor

    cfg = C.assemble("procedural:room:1", "debug", ["loop.eval_points=3000", "loop.chunk=5"])
    metrics = run_passive(cfg, "orbit", 10, tmp_path)
    sensor = Sensor(scenes.load(cfg.scene.spec, cfg.scene), cfg.camera)
    orbit = passive_poses(sensor, "orbit", 10)
    sensor.close()
    # the loop's records, one per step, and the scan's poses: start, then each commanded one, the last held
    with np.load(tmp_path / "records.npz") as records:
        assert set(records.files) == {f.name for f in dataclasses.fields(loop.StepRecord)} and len(records["pose"]) == 10
        assert int(records["mapped"].sum()) == 2 and not records["refused"].any()
    written = trajectories.read_poses(tmp_path / "trajectory_gt.txt")
    np.testing.assert_allclose(written, np.concatenate([orbit, orbit[-1:]]), atol=1e-5)
    assert metrics["mode"] == "passive" and metrics["trajectory"] == "orbit" and metrics["steps"] == 10
    assert metrics["actions"] == {"move": 9, "observe": 0, "stay": 1} and metrics["gt_refused_moves"] == 0
    assert metrics["keyframes"] == 3 and np.isfinite(metrics["completion_ratio"]) and metrics["final_loss"] > 0
    assert json.loads((tmp_path / "metrics.json").read_text())["planner"] == {"replay_poses": 10, "replay_index": 9}
