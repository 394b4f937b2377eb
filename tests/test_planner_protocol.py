"""The planner protocol (narutojax.planning.protocol): a planner written only from it runs through
``narutojax.run`` to the end, and nothing but the protocol of a planner is read outside it."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

import narutojax
from narutojax import config as C
from narutojax import geometry
from narutojax.planning import protocol
from narutojax.planning.protocol import ACTION_NAMES, OBSERVE

ROOT = Path(__file__).resolve().parent.parent
OUTPUTS = ("config.json", "mesh.ply", "trajectory.txt", "trajectory.png", "curves.png", "slices.png", "metrics.json", "timing.json", "records.npz", "uncertainty.npz")
STEPS = 20

# the test planner: turns in place about the world z axis, +9 degrees for 5 steps, then -4 for 5
TURNS_DEG = (9.0, -4.0)


@struct.dataclass
class TurnState:
    turns: jax.Array  # () int32 steps taken
    refusals: jax.Array  # () int32 moves the simulator refused


class TurningPlanner:
    """A planner from the protocol alone: no goals, no map reading, turn in place, report 'observe'."""

    def __init__(self, planning_cfg, bound):
        assert max(abs(t) for t in TURNS_DEG) <= planning_cfg.max_rotation_deg
        self.bound = np.asarray(bound)

    def init(self, pose):
        return TurnState(turns=jnp.int32(0), refusals=jnp.int32(0))

    def step(self, state, key, volumes, pose):
        angle = jnp.deg2rad(jnp.where(state.turns % 10 < 5, TURNS_DEG[0], TURNS_DEG[1]))
        c, s = jnp.cos(angle), jnp.sin(angle)
        rz = jnp.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], jnp.float32)
        next_pose = pose.at[:3, :3].set(rz @ pose[:3, :3])
        return state.replace(turns=state.turns + 1), next_pose, jnp.int32(OBSERVE)

    def refused(self, state):
        return state.replace(refusals=state.refusals + 1)

    def timing(self, state, volumes, pose):
        from narutojax.timing import median_ms

        step = jax.jit(self.step)
        return {"turn_step_ms": median_ms(lambda: jax.block_until_ready(step(state, jax.random.PRNGKey(0), volumes, pose)[1]), repeats=3)}


def turning_factory(planning_cfg, bound):
    """A planner factory (planning_cfg, bound) -> planner, as ``narutojax.run`` takes it."""
    return TurningPlanner(planning_cfg, bound)


def test_the_test_planner_and_the_naruto_planner_implement_the_protocol():
    cfg = C.debug()
    bound = np.asarray([[0.0, 4.0], [0.0, 3.0], [0.0, 2.5]])
    turning = turning_factory(cfg.planning, bound)
    naruto = narutojax.make_planner(cfg.planning, bound)
    assert isinstance(turning, protocol.TimedPlanner) and isinstance(naruto, protocol.TimedPlanner)
    assert not isinstance(object(), protocol.Planner)
    assert ACTION_NAMES[OBSERVE] == "observe" and protocol.action_name(2) == "stay" and protocol.action_name(7) == "7"


class NoRefusalPlanner(TurningPlanner):
    """A planner that leaves ``refused`` out: the protocol requires it."""

    refused = None


def test_a_planner_without_refused_is_refused_by_name():
    from narutojax import scenes
    from narutojax.loop import make_loop
    from narutojax.sim import Sensor

    cfg = C.debug()
    sensor = Sensor(scenes.load("procedural:room"), cfg.camera)

    def no_refusal_factory(planning_cfg, bound):
        return NoRefusalPlanner(planning_cfg, bound)

    with pytest.raises(TypeError, match=r"no_refusal_factory.*has no refused\(state\) -> state"):
        make_loop(cfg, sensor, no_refusal_factory)


def test_one_action_names_and_no_planner_internals_outside_the_planner():
    """ACTION_NAMES is assigned once in the package; the NARUTO planner's own fields (goal space,
    bans, allowed goals) are read only in its modules: the two planners, their shared parts and the state module."""
    internals = {"goals", "unreachable", "banned_at", "allowed_goals", "goal_index", "plan_required", "stay_countdown"}
    definitions, reads = [], []
    for path in sorted((ROOT / "narutojax").rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "ACTION_NAMES" for t in node.targets):
                definitions.append(rel)
            own = ("narutojax/planning/planner.py", "narutojax/planning/planner_state.py", "narutojax/planning/planner_parts.py", "narutojax/planning/paper_planner.py", "narutojax/planning/efficient_planner.py")
            if rel not in own and isinstance(node, ast.Attribute) and node.attr in internals:
                reads.append(f"{rel}:{node.lineno} .{node.attr}")
    assert definitions == ["narutojax/planning/protocol.py"]
    assert not reads, reads
    from narutojax import runner
    from narutojax.planning import planner

    assert runner.ACTION_NAMES is protocol.ACTION_NAMES and (planner.MOVE, planner.OBSERVE, planner.STAY) == (protocol.MOVE, protocol.OBSERVE, protocol.STAY)


@pytest.mark.integration
def test_a_protocol_planner_runs_through_narutojax_run(tmp_path):
    config = C.assemble(None, "debug", ["loop.eval_points=5000"], steps=STEPS, chunk=10, checkpoint_every=10)
    result = narutojax.run(config, tmp_path, progress=False, planner_factory=turning_factory)

    for name in OUTPUTS:
        assert (tmp_path / name).is_file() and (tmp_path / name).stat().st_size > 0, name
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["steps"] == STEPS and metrics["gt_refused_moves"] == 0 and metrics["gt_collisions"] == 0
    assert metrics["actions"] == {"move": 0, "observe": STEPS, "stay": 0}
    assert np.all(result.records["action"] == OBSERVE) and not np.any(result.records["refused"])

    poses = result.poses
    assert poses.shape == (STEPS + 1, 4, 4)
    np.testing.assert_allclose(poses[1:, :3, 3], poses[:-1, :3, 3], atol=1e-6)  # turns in place
    turned = np.array([np.degrees(geometry.rotation_angle(a[:3, :3], b[:3, :3])) for a, b in zip(poses[:-1], poses[1:])])
    assert np.all(turned <= config.planning.max_rotation_deg + 1e-3), turned
    expected = np.array([abs(TURNS_DEG[0]) if i % 10 < 5 else abs(TURNS_DEG[1]) for i in range(STEPS)])
    np.testing.assert_allclose(turned, expected, atol=1e-2)

    timing = json.loads((tmp_path / "timing.json").read_text())
    assert timing["turn_step_ms"] > 0  # the planner's own timing hook
    assert not {"planning_step_ms", "goal_search_ms", "reachability_ms", "rrt_ms"} & set(timing)  # NARUTO's rows come from its hook only
    assert timing["mapping_update_ms"] > 0 and timing["loop_ms_per_step"] > 0
